"""Fixtures for the interoperability tests: a C host compiled once, fresh extractions, virtual environments of
other CPythons, and a way to hide the build Python (the FMUs: tests/conftest.py)."""

from __future__ import annotations

import functools
import subprocess
from collections.abc import Callable, Sequence
from pathlib import Path

import pytest
from fmpy import extract
from hosts import PYENV, interpreter

from orchestrator.export.native_loader import compiler, fmi2_headers, unavailable

C_HOST_SOURCE = Path(__file__).parent / "c_host" / "host.c"


@pytest.fixture
def fresh_extract(tmp_path: Path):
    """Extract an FMU into a folder of its own (never re-extract over a loaded binary)."""
    count = iter(range(1000))

    def unpack(fmu: Path) -> Path:
        return Path(extract(str(fmu), unzipdir=str(tmp_path / f"{fmu.stem}_{next(count)}")))

    return unpack


@pytest.fixture(scope="session")
def c_host(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """tests/interop/c_host/host.c compiled against fmpy's FMI 2.0 headers (links libc and libdl only)."""
    why = unavailable()
    if why is not None:
        pytest.skip(f"no native loader on this machine: {why}")
    exe = tmp_path_factory.mktemp("c_host") / "host"
    done = subprocess.run([compiler() or "cc", "-O2", "-Wall", "-Werror", "-o", str(exe), str(C_HOST_SOURCE),
                           f"-I{fmi2_headers()}", "-ldl"], capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stderr
    return exe


@pytest.fixture(scope="session")
def bare_env() -> dict[str, str]:
    """The environment of a host that knows nothing about Python: no PYTHON*, no LD_PRELOAD, no venv on PATH."""
    dirs = [d for d in ("/usr/bin", "/bin") if Path(d).is_dir()]
    return {"PATH": ":".join(dirs), "LANG": "C"}


@pytest.fixture(scope="session")
def make_venv(tmp_path_factory: pytest.TempPathFactory) -> Callable[[str, Sequence[str]], Path]:
    """A factory (version, packages) -> the ``python`` of a fresh venv of that CPython with only ``packages``
    (made once per session for each pair). Skips where pyenv has no such CPython on this machine."""
    @functools.cache
    def make(version: str, packages: tuple[str, ...]) -> Path:
        base = interpreter(version)
        if base is None:
            pytest.skip(f"no CPython {version} under {PYENV} (pyenv) on this machine")
        venv = tmp_path_factory.mktemp(f"py{version}-{'-'.join(p.split('>')[0] for p in packages) or 'bare'}")
        subprocess.run([str(base), "-m", "venv", str(venv)], check=True, timeout=300)
        python = venv / "bin" / "python"
        if packages:
            done = subprocess.run([str(python), "-m", "pip", "install", "-q", *packages], capture_output=True,
                                  text=True, timeout=900, check=False)
            assert done.returncode == 0, done.stderr[-2000:]
        return python

    return lambda version, packages: make(version, tuple(packages))
