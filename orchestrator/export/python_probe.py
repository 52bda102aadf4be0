"""What the native loader asks of a Python: can it run this FMU, and where are its library and packages?

The loader (``loader.c``) carries this file's source and uses it two ways:

- **A C/C++ host** (no Python in the process): for each candidate interpreter (``NMTF_FMU_PYTHON``, the build
  Python, ``python3`` on ``PATH``) it runs ``<python> -c <this source> <resources>/requirements.txt`` and reads
  the ``key=value`` lines :func:`report` prints: the version, the executable, the shared libpython, the home
  (``PYTHONHOME``), every ``sys.path`` entry and the :func:`problem` (empty if none). It then starts that
  libpython and calls :func:`adopt` in it with the reported paths, so the FMU sees exactly that interpreter's
  packages (a virtual environment's too) and nothing else.
- **A Python host** (fmpy, libcosimpy, ...): it runs this source in the host's interpreter and refuses the
  instance with :func:`problem`'s text if there is one.

It runs under whatever interpreter it is asked (possibly an old one, so that it can say it is too old): standard
library only, no syntax newer than Python 3.6 (f-strings, no walrus).
"""

import importlib.util
import os
import re
import sys
import sysconfig

MIN_VERSION = (3, 10)
_SPEC = re.compile(r"\s*(==|!=|<=|>=|<|>)\s*([0-9][0-9A-Za-z.]*)\s*$")
_OPS = {"==": lambda a, b: a == b, "!=": lambda a, b: a != b, "<=": lambda a, b: a <= b,
        ">=": lambda a, b: a >= b, "<": lambda a, b: a < b, ">": lambda a, b: a > b}


def version_tuple(text):
    """(3, 12, 1) for "3.12.1", (0, 7) for "0.7rc1": the leading integer of each dotted part, at most three."""
    parts = []
    for piece in text.split(".")[:3]:
        digits = re.match(r"\d+", piece)
        if digits is None:
            break
        parts.append(int(digits.group()))
    return tuple(parts)


def requirements(path):
    """The requirements in ``path`` (one per line, ``name`` or ``name>=a,<b``; ``#`` starts a comment) as
    (line, name, [(operator, version), ...])."""
    out = []
    with open(path, encoding="utf-8") as f:
        for raw in f:
            line = raw.split("#", 1)[0].strip()
            if not line:
                continue
            name = re.match(r"[A-Za-z0-9][A-Za-z0-9._-]*", line)
            if name is None:
                raise ValueError(f"cannot read requirement {line!r} in {path}")
            rest = line[name.end():].strip()
            specs = []
            for spec in filter(None, (s.strip() for s in rest.split(","))):
                found = _SPEC.match(spec)
                if found is None:
                    raise ValueError(f"cannot read version {spec!r} of requirement {line!r} in {path}")
                specs.append((found.group(1), version_tuple(found.group(2))))
            out.append((line, name.group(), specs))
    return out


def _dotted(numbers):
    return ".".join(str(n) for n in numbers)


def _installed_version(name):
    try:
        from importlib import metadata  # here: Python >= 3.8 has it, and this runs in older ones too
    except ImportError:  # Python < 3.8: only presence can be checked
        return None
    try:
        return metadata.version(name)
    except Exception:
        return None


def problem(path):
    """The empty string if this interpreter can run the FMU whose requirements are in ``path``, else one line
    saying what is missing and the command that installs it."""
    here = f"Python {_dotted(sys.version_info[:3])} ({sys.executable or 'embedded'})"
    if sys.version_info[:2] < MIN_VERSION:
        return f"{here} is too old: the FMU needs CPython >= {_dotted(MIN_VERSION)}"

    wanted = requirements(path)
    missing = []
    for line, name, specs in wanted:
        module = name.lower().replace("-", "_")
        if importlib.util.find_spec(module) is None:
            missing.append(line)
            continue
        have = _installed_version(name)
        if have is not None and not all(_OPS[op](version_tuple(have), want) for op, want in specs):
            missing.append(f"{line} (it has {have})")
    if not missing:
        return ""
    install = " ".join(f"'{line}'" for line, _, _ in wanted)
    python = sys.executable or "python"
    if externally_managed():  # PEP 668: this Python's pip refuses ("externally-managed-environment")
        return (f"{here} lacks {', '.join(missing)}; its packages are the system's (PEP 668), so install them from "
                f"the distribution (Debian: apt install python3-numpy), or make a venv and point the FMU at it: "
                f"{python} -m venv ENV && ENV/bin/pip install {install}, then NMTF_FMU_PYTHON=ENV/bin/python")
    return f"{here} lacks {', '.join(missing)}; install with: {python} -m pip install {install}"


def externally_managed():
    """This interpreter's packages are managed by the system (PEP 668's EXTERNALLY-MANAGED marker, outside a venv):
    its pip refuses to install into it."""

    if sys.prefix != getattr(sys, "base_prefix", sys.prefix):
        return False
    return os.path.isfile(os.path.join(sysconfig.get_path("stdlib"), "EXTERNALLY-MANAGED"))


def libpython():
    """The interpreter's shared libpython, or "" (a static build cannot be loaded by a C host)."""

    if not sysconfig.get_config_var("Py_ENABLE_SHARED"):
        return ""
    name = sysconfig.get_config_var("INSTSONAME") or sysconfig.get_config_var("LDLIBRARY") or ""
    path = os.path.join(sysconfig.get_config_var("LIBDIR") or "", name)
    return path if name and os.path.isfile(path) else ""


def report(path):
    """Print what the loader needs to start this interpreter in a C host, one ``key=value`` per line."""
    home = sys.base_prefix if sys.base_exec_prefix == sys.base_prefix else sys.base_prefix + ":" + sys.base_exec_prefix
    try:
        why = problem(path)
    except Exception as exc:  # an unreadable requirements file, say: the loader reports it
        why = f"cannot check the requirements: {type(exc).__name__}: {exc}"
    lines = ["version=" + _dotted(sys.version_info[:3]), "executable=" + (sys.executable or ""),
             "libpython=" + libpython(), "home=" + home]
    lines += ["path=" + p for p in sys.path if p and "\n" not in p]
    lines += ["problem=" + why.replace("\n", " "), "end=1"]
    out = getattr(sys.stdout, "buffer", None)
    for line in lines:
        if out is not None:
            out.write(os.fsencode(line) + b"\n")
        else:
            print(line)


def adopt(paths, executable):
    """Make the interpreter the loader started look exactly like the one it asked: its ``sys.path`` and
    executable."""
    sys.path[:] = list(paths)
    sys.executable = executable


if __name__ == "__main__":
    report(sys.argv[1])
