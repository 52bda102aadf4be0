"""The ``nmtf`` command line: one ``add_<name>`` (parser) and one ``cmd_<name>`` (action) per subcommand.

To add a subcommand, write both functions and list the pair in :data:`SUBCOMMANDS`.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable, Sequence
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import NoReturn

PROG = "nmtf"
EXAMPLES = """\
examples:
  nmtf build-fmus --out build/fmus            build every FMU whose script exists
  nmtf build-fmus --out build/fmus --fmu plant build the PUMA 600 plant FMU only
  nmtf --version
"""


class _Parser(argparse.ArgumentParser):
    """argparse that reports a usage error as one line (``nmtf: error: ...``) and exit status 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


def _version() -> str:
    try:
        return version("puma-nmtf")
    except PackageNotFoundError:  # running from a source tree that is not installed
        return "unknown"


# ---- build-fmus --------------------------------------------------------------------------------------------

def add_build_fmus(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Parser of ``nmtf build-fmus``."""
    from .build import FMUS

    p = sub.add_parser("build-fmus", help="build the FMI 2.0 co-simulation FMUs with pythonfmu",
                       description="Build the FMUs (one .fmu per model) into a folder.")
    p.add_argument("--out", required=True, type=Path, metavar="DIR", help="folder for the .fmu files")
    p.add_argument("--fmu", action="append", choices=list(FMUS), metavar="NAME",
                   help=f"FMU to build, repeatable ({', '.join(FMUS)}); default: every FMU whose script exists")
    return p


def cmd_build_fmus(args: argparse.Namespace) -> int:
    """Build the FMUs and print one path per line."""
    from .build import available_fmus, build_fmus

    which = args.fmu or available_fmus()
    for path in build_fmus(args.out, which):
        print(path)
    return 0


SUBCOMMANDS: tuple[tuple[Callable[[argparse._SubParsersAction], argparse.ArgumentParser],
                         Callable[[argparse.Namespace], int]], ...] = (
    (add_build_fmus, cmd_build_fmus),
)


def make_parser() -> argparse.ArgumentParser:
    """The ``nmtf`` parser with every subcommand."""
    parser = _Parser(prog=PROG, description="Co-simulate a PUMA 600 arm under Kim & Shin's near-minimum "
                     "time-fuel controller (FMI 2.0).", epilog=EXAMPLES,
                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"{PROG} {_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for add, cmd in SUBCOMMANDS:
        add(sub).set_defaults(func=cmd)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``nmtf`` with ``argv`` (default ``sys.argv[1:]``); return the exit status."""
    parser = make_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, usage errors
        return exc.code if isinstance(exc.code, int) else 0
    if args.command is None:
        parser.print_help()
        return 2
    try:
        return args.func(args)
    except Exception as exc:
        if os.environ.get("NMTF_TRACEBACK"):
            raise
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        print(f"{PROG} {args.command}: error: {first} (NMTF_TRACEBACK=1 shows the traceback)", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
