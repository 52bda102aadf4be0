"""A native loader for pythonfmu FMUs, so that hosts without Python of their own (C/C++ importers) can load them.

pythonfmu's ``binaries/linux64/<id>.so`` does not link libpython: it needs the Python C API to be in the
process already (as in fmpy or libcosimpy), and when it starts an interpreter itself that interpreter looks
for its packages relative to the host program. :func:`add_native_loader` therefore puts a small C library in
its place (``loader.c`` beside this module, compiled at build time) and keeps pythonfmu's binary beside it as
``<id>.pythonfmu.so``. The loader exports the symbol ``nmtf_native_loader``: a master may keep such a library
loaded between runs (``orchestrator.cosim.fmu_cache``).
On the first ``fmi2Instantiate`` the loader

1. uses the Python already in the process if there is one (any Python host: nothing changes there);
2. otherwise loads the building interpreter's ``libpython`` by absolute path with ``RTLD_GLOBAL`` and
   initialises it as if it were the building ``python`` (``PyConfig.executable``: the same ``sys.path``,
   virtual environment and packages), without installing signal handlers, then releases the GIL;
3. loads pythonfmu's binary and forwards every ``fmi2*`` call to it.

A failure is reported through the host's logger callback and ``fmi2Instantiate`` returns NULL. The FMU so
built runs in a non-Python host only on a machine that has the building Python at the same path with the
same packages (numpy, scipy); Python hosts are unaffected. Nothing is done (the pythonfmu binary is kept as
is) when there is no C compiler, no ``Python.h``, no shared libpython, or the platform is not linux64.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import zipfile
from importlib import resources
from pathlib import Path

PLATFORM = "linux64"
REAL_SUFFIX = ".pythonfmu.so"  # pythonfmu's binary, renamed, next to the loader

def fmi2_headers() -> Path:
    """The FMI 2.0 headers fmpy ships (``fmpy/c-code``)."""
    import fmpy

    return Path(fmpy.__file__).parent / "c-code"


def libpython() -> Path | None:
    """The shared libpython of this interpreter, or None (a static build has none)."""
    if not sysconfig.get_config_var("Py_ENABLE_SHARED"):
        return None
    name = sysconfig.get_config_var("INSTSONAME") or sysconfig.get_config_var("LDLIBRARY")
    path = Path(sysconfig.get_config_var("LIBDIR") or "") / str(name)
    return path if path.is_file() else None


def compiler() -> str | None:
    """A C compiler on PATH (``$CC``, ``cc`` or ``gcc``), or None."""
    for name in (os.environ.get("CC"), "cc", "gcc"):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


def unavailable() -> str | None:
    """Why no native loader can be built here, or None."""
    if not (sys.platform.startswith("linux") and sys.maxsize > 2**32):
        return f"the native loader is built for linux64 only (this is {sys.platform})"
    if compiler() is None:
        return "no C compiler (cc or gcc) on PATH"
    if not (Path(sysconfig.get_paths()["include"]) / "Python.h").is_file():
        return f"no Python.h in {sysconfig.get_paths()['include']} (install the Python development headers)"
    if libpython() is None:
        return "this Python has no shared libpython (it was not built with --enable-shared)"
    if not (fmi2_headers() / "fmi2Functions.h").is_file():
        return f"fmpy's FMI 2.0 headers are missing from {fmi2_headers()}"
    return None


def compile_loader(model_identifier: str, out: Path) -> Path:
    """Compile the loader for ``model_identifier`` into ``out`` (a ``.so`` path); raises on failure."""
    def quoted(text: str) -> str:
        return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'

    with tempfile.TemporaryDirectory(prefix="nmtf_loader_") as tmp:
        source = Path(tmp) / "loader.c"
        source.write_bytes(resources.files(__package__).joinpath("loader.c").read_bytes())
        cmd = [compiler() or "cc", "-shared", "-fPIC", "-O2", "-Wall", "-o", str(out), str(source),
               f"-I{fmi2_headers()}", f"-I{sysconfig.get_paths()['include']}",
               f"-DNMTF_LIBPYTHON={quoted(str(libpython()))}",
               f"-DNMTF_EXECUTABLE={quoted(sys.executable)}",
               f"-DNMTF_REAL_BINARY={quoted(model_identifier + REAL_SUFFIX)}",
               "-Wl,--no-undefined", "-ldl", "-lpthread"]
        done = subprocess.run(cmd, capture_output=True, text=True, check=False)
        if done.returncode != 0:
            raise RuntimeError(f"compiling the native loader failed: {done.stderr.strip()[-2000:]}")
    return out


def add_native_loader(fmu: Path, model_identifier: str) -> str | None:
    """Put the native loader into ``fmu`` (rewritten in place); return None, or why it was not added."""
    why = unavailable()
    if why is not None:
        return why
    binary = f"binaries/{PLATFORM}/{model_identifier}.so"
    with zipfile.ZipFile(fmu) as zf:
        names = zf.namelist()
        if binary not in names:
            return f"{fmu.name} has no {binary}"
        if f"binaries/{PLATFORM}/{model_identifier}{REAL_SUFFIX}" in names:
            return None  # already there
        entries = [(info, zf.read(info)) for info in zf.infolist()]
    with tempfile.TemporaryDirectory(prefix="nmtf_loader_") as tmp:
        loader = compile_loader(model_identifier, Path(tmp) / "loader.so").read_bytes()
        rebuilt = Path(tmp) / fmu.name
        with zipfile.ZipFile(rebuilt, "w", zipfile.ZIP_DEFLATED) as out:
            for info, data in entries:
                if info.filename == binary:
                    real = zipfile.ZipInfo(f"binaries/{PLATFORM}/{model_identifier}{REAL_SUFFIX}", info.date_time)
                    real.external_attr, real.compress_type = info.external_attr, zipfile.ZIP_DEFLATED
                    out.writestr(real, data)
                    ours = zipfile.ZipInfo(binary, info.date_time)
                    ours.external_attr, ours.compress_type = info.external_attr, zipfile.ZIP_DEFLATED
                    out.writestr(ours, loader)
                else:
                    out.writestr(info, data)
        shutil.move(str(rebuilt), fmu)
    return None
