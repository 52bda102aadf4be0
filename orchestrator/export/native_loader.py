"""A native loader for pythonfmu FMUs: any host (C/C++ or Python) on a machine that has a suitable Python.

pythonfmu's ``binaries/linux64/<id>.so`` does not link libpython: it needs the Python C API to be in the process
already (as in fmpy or libcosimpy), and it reports nothing useful when the host's Python lacks a package.
:func:`add_native_loader` therefore puts a small C library in its place (``loader.c`` beside this module,
compiled at build time; it includes no Python header and links no libpython) and keeps pythonfmu's binary beside
it as ``<id>.pythonfmu.so``. The loader exports the symbol ``nmtf_native_loader``: a master may keep such a library
loaded between runs (``orchestrator.cosim.fmu_cache``). On the first ``fmi2Instantiate`` it

1. refuses a Model Exchange request and a GUID that is not the FMU's;
2. in a Python host, checks the FMU's ``resources/requirements.txt`` in that Python (:mod:`.python_probe`);
3. in a C/C++ host, finds a Python: ``$NMTF_FMU_PYTHON`` (the path of a ``python``; if set, the only candidate),
   else the build Python if it still exists, else ``python3`` on ``PATH``. It runs each candidate with the probe,
   which reports the version, the shared libpython, the home and ``sys.path`` and checks the requirements; the
   first that passes is loaded (``RTLD_GLOBAL``), started without signal handlers and given exactly that
   ``sys.path``. No other site-packages is ever used;
4. loads pythonfmu's binary and forwards every ``fmi2*`` call to it.

A failure is one line through the host's logger, naming what was tried and how to fix it, and ``fmi2Instantiate``
returns NULL. The loader also owns the instance's logger: pythonfmu's instance always logs to it, and it passes
messages on as the host asked (``loggingOn``, ``fmi2SetDebugLogging`` categories; errors always, verbatim even
when they contain ``%``). A call during which the FMU logged an error returns fmi2Error (pythonfmu would return
OK, or Discard from doStep): a refused value, a configuration error, an unknown value reference. A doStep that
asks for more work than one step allows is still fmi2Discard (a shorter step would be accepted).

pythonfmu 0.7's ``fmi2Instantiate`` leaks about 1 kB of Python objects every time. Where a host comes back to a
folder and instance name it freed before (fmpy's FMU2Slave per run unloads and loads the library each time), the
loader keeps pythonfmu's instance at ``fmi2FreeInstance`` and hands it out again through pythonfmu's ``fmi2Reset``,
which makes the slave instance afresh (``Core`` in ``loader.c`` says what else that takes); the library then stays
loaded until the process exits, as pythonfmu's binary and the Python in it always did. Nothing is done
(pythonfmu's binary is kept as is) when there is no C compiler or the platform is not linux64.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import zipfile
from importlib import resources
from pathlib import Path
from xml.etree import ElementTree

import fmpy

PLATFORM = "linux64"
REAL_SUFFIX = ".pythonfmu.so"  # pythonfmu's binary, renamed, next to the loader

def fmi2_headers() -> Path:
    """The FMI 2.0 headers fmpy ships (``fmpy/c-code``)."""

    return Path(fmpy.__file__).parent / "c-code"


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
    if not (fmi2_headers() / "fmi2Functions.h").is_file():
        return f"fmpy's FMI 2.0 headers are missing from {fmi2_headers()}"
    return None


def c_string(text: str) -> str:
    """``text`` as a C string literal (one literal per line, each line continued
    with a backslash, so that it can be a macro's body)."""
    def escaped(line: str) -> str:
        return line.replace("\\", "\\\\").replace('"', '\\"').replace("\t", "\\t")

    return " \\\n".join(f'"{escaped(line)}\\n"' for line in text.split("\n")) or '""'


def compile_loader(model_identifier: str, guid: str, out: Path) -> Path:
    """Compile the loader for the FMU ``model_identifier`` with ``guid`` into ``out`` (a ``.so``); raises on
    failure."""
    with tempfile.TemporaryDirectory(prefix="nmtf_loader_") as tmp:
        source = Path(tmp) / "loader.c"
        source.write_bytes(resources.files(__package__).joinpath("loader.c").read_bytes())
        probe = resources.files(__package__).joinpath("python_probe.py").read_text(encoding="utf-8")
        (Path(tmp) / "probe.h").write_text(f"#define NMTF_PROBE \\\n{c_string(probe)}\n", encoding="utf-8")
        defines = {"NMTF_MODEL": model_identifier, "NMTF_GUID": guid, "NMTF_BUILD_PYTHON": sys.executable,
                   "NMTF_REAL_BINARY": model_identifier + REAL_SUFFIX}
        cmd = [compiler() or "cc", "-shared", "-fPIC", "-O2", "-Wall", "-o", str(out), str(source),
               f"-I{fmi2_headers()}", f"-I{tmp}", *(f"-D{k}={_quoted(v)}" for k, v in defines.items()),
               "-Wl,--no-undefined", "-ldl", "-lpthread"]
        done = subprocess.run(cmd, capture_output=True, text=True, check=False)
        if done.returncode != 0:
            raise RuntimeError(f"compiling the native loader failed: {done.stderr.strip()[-2000:]}")
    return out


def _quoted(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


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
        guid = ElementTree.fromstring(zf.read("modelDescription.xml")).get("guid", "")
    with tempfile.TemporaryDirectory(prefix="nmtf_loader_") as tmp:
        loader = compile_loader(model_identifier, guid, Path(tmp) / "loader.so").read_bytes()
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
