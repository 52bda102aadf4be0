"""Other machines and other Pythons, for the interoperability tests: pyenv's CPythons, a way to run a command as
on a machine that never had the build Python, and what an SSP archive binds to each FMU."""

from __future__ import annotations

import functools
import os
import shlex
import shutil
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

PYENV = Path(os.environ.get("PYENV_ROOT", Path.home() / ".pyenv")) / "versions"


def interpreter(version: str) -> Path | None:
    """The newest CPython ``version`` (e.g. "3.12") under pyenv on this machine, or None."""
    found = sorted(PYENV.glob(f"{version}.*/bin/python"))
    return found[-1] if found else None


def build_python_paths() -> list[str]:
    """What another machine would not have: this venv and the CPython it was made from."""
    return sorted({sys.prefix, sys.base_prefix, sys.exec_prefix, sys.base_exec_prefix})


@functools.cache
def can_hide() -> str | None:
    """None if commands can run with the build Python hidden (root and ``unshare -m``), else why not."""
    if os.geteuid() != 0:
        return "hiding the build Python needs root (a private mount namespace; CI runs as root)"
    if shutil.which("unshare") is None:
        return "hiding the build Python needs unshare (util-linux)"
    done = subprocess.run(["unshare", "-m", "sh", "-c", "mount -t tmpfs tmpfs /mnt"], capture_output=True,
                          check=False)
    return None if done.returncode == 0 else f"unshare -m cannot mount here: {done.stderr.decode()[-300:]}"


def without_build_python(cmd: Sequence[str]) -> list[str]:
    """``cmd`` in a private mount namespace where the build venv and the build CPython are empty folders (a
    tmpfs over each): as on a machine that never had them. The caller checks :func:`can_hide` first."""
    mount = shutil.which("mount") or "/bin/mount"  # absolute: the command's own PATH may have nothing
    mounts = " && ".join(f"{mount} -t tmpfs tmpfs {shlex.quote(p)}" for p in build_python_paths())
    return [shutil.which("unshare") or "unshare", "-m", "/bin/sh", "-c", f'{mounts} && exec "$@"', "sh",
            *map(str, cmd)]


def ssp_bindings(ssd, component: str) -> dict[str, float | int | bool]:
    """The parameter values an SSP system description (fmpy's ``read_ssd``) binds to ``component``, typed."""
    comp = next(e for e in ssd.system.elements if e.name == component)
    (binding,) = comp.parameterBindings
    (pset,) = binding.parameterValues
    convert = {"Real": float, "Integer": int, "Boolean": lambda v: v == "true"}
    return {p.name: convert[p.type](p.value) for p in pset.parameters}
