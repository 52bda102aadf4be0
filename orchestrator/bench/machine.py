"""The machine and software a benchmark ran on, for its report."""

from __future__ import annotations

import importlib.metadata
import os
import platform
import subprocess
from pathlib import Path


def _version(dist: str) -> str:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return "not installed"


def _ipopt_version() -> str:
    spec = importlib.util.find_spec("casadi")
    if spec is None or not spec.submodule_search_locations:
        return "not installed"
    libs = sorted(Path(next(iter(spec.submodule_search_locations))).glob("libipopt.so.*.*.*"))
    return libs[-1].name.removeprefix("libipopt.so.") if libs else "bundled with casadi"


def _cpu() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _git() -> str:
    try:
        root = Path(__file__).resolve().parents[2]
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True,
                             timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                               capture_output=True, text=True, timeout=10, check=True).stdout.strip()
        return rev + (" (with uncommitted changes)" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def environment() -> dict[str, str]:
    return {
        "machine": f"{_cpu()}, {os.cpu_count()} logical CPUs, {platform.system()} {platform.release()}",
        "python": platform.python_version(),
        "commit": _git(),
        **{name: _version(name) for name in ("puma-nmtf", "numpy", "scipy", "casadi", "toppra", "ruckig", "fmpy",
                                              "pythonfmu")},
        "ipopt": _ipopt_version() + " (MUMPS), from casadi",
    }


# ---- Markdown ------------------------------------------------------------------------------------------------
