"""Fixtures for the interoperability tests: a C host compiled once, fresh extractions, virtual environments of
other CPythons, a way to hide the build Python, and Ecos (the FMUs: tests/conftest.py)."""

from __future__ import annotations

import functools
import os
import stat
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


@pytest.fixture(scope="module")
def ecospy():
    """The ``ecospy`` module, its proxy binary runnable; the tests that use it skip only where it is not installed."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("PATH", os.environ.get("PATH", ""))  # ecospy prepends its binaries to PATH at import: undone after
        broken = None
        try:
            ecos = pytest.importorskip("ecospy", reason="Ecos is in the test extra: pip install -e '.[test]'")
        except OSError as exc:  # ecospy loads its engine (libecosc.so) at import
            broken = exc
        if broken is not None:
            pytest.fail(f"ecospy is installed but its engine does not load ({broken}); on Debian it needs libtbb12: "
                        "apt-get install libtbb12", pytrace=False)
        binaries = Path(ecos.__file__).parent / "binaries"
        # ecospy 0.7.2's wheel stores binaries/proxyfmu with mode 0644, so pip installs it without the execute bit
        # and every proxyfmu:// model fails with "Unable to create/bind proxyfmu process!". Ecos has no setting for
        # the binary's path (it tries ./proxyfmu, then proxyfmu beside the process's executable, then PATH, to which
        # ecospy prepends this folder), so the honest fix is the installed file's own mode: add the execute bits
        # wherever it is readable, as the wheel should have installed it.
        proxyfmu = binaries / "proxyfmu"
        if not os.access(proxyfmu, os.X_OK):
            mode = proxyfmu.stat().st_mode
            try:
                proxyfmu.chmod(mode | (mode & 0o444) >> 2 | stat.S_IXUSR)
            except OSError as exc:
                pytest.fail(f"{proxyfmu} is not executable and cannot be made so ({exc}): chmod +x it", pytrace=False)
        mp.setenv("PATH", str(binaries), prepend=os.pathsep)  # where Ecos finds proxyfmu, also on a second import
        mp.delenv("NMTF_FMU_PYTHON", raising=False)  # the proxies' loader starts the build Python, this one
        ecos.EcosLib.set_log_level("warn")
        yield ecos
