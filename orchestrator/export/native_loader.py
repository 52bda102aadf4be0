"""A native loader for pythonfmu FMUs, so that hosts without Python of their own (C/C++ importers) can load them.

pythonfmu's ``binaries/linux64/<id>.so`` does not link libpython: it needs the Python C API to be in the
process already (as in fmpy or libcosimpy), and when it starts an interpreter itself that interpreter looks
for its packages relative to the host program. :func:`add_native_loader` therefore puts a small C library in
its place (compiled here, at build time) and keeps pythonfmu's binary beside it as ``<id>.pythonfmu.so``.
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
from pathlib import Path

PLATFORM = "linux64"
REAL_SUFFIX = ".pythonfmu.so"  # pythonfmu's binary, renamed, next to the loader

_SOURCE = r"""
/* nmtf native loader: see orchestrator/export/native_loader.py. */
#include <Python.h> /* first, as Python asks; it also defines _GNU_SOURCE (dladdr, RTLD_DEFAULT) */
#include <dlfcn.h>
#include <limits.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "fmi2Functions.h"

static void *real;
static char failure[4096];
static pthread_once_t once = PTHREAD_ONCE_INIT;
static void (*release_state)(void);

static void release_python_state(void) {
    if (release_state) release_state();
    release_state = NULL;
}

#define POINTERS(X) X(fmi2SetDebugLogging) X(fmi2Instantiate) X(fmi2FreeInstance) X(fmi2SetupExperiment) \
    X(fmi2EnterInitializationMode) X(fmi2ExitInitializationMode) X(fmi2Terminate) X(fmi2Reset) \
    X(fmi2GetReal) X(fmi2GetInteger) X(fmi2GetBoolean) X(fmi2GetString) X(fmi2SetReal) X(fmi2SetInteger) \
    X(fmi2SetBoolean) X(fmi2SetString) X(fmi2GetFMUstate) X(fmi2SetFMUstate) X(fmi2FreeFMUstate) \
    X(fmi2SerializedFMUstateSize) X(fmi2SerializeFMUstate) X(fmi2DeSerializeFMUstate) \
    X(fmi2GetDirectionalDerivative) X(fmi2SetRealInputDerivatives) X(fmi2GetRealOutputDerivatives) \
    X(fmi2DoStep) X(fmi2CancelStep) X(fmi2GetStatus) X(fmi2GetRealStatus) X(fmi2GetIntegerStatus) \
    X(fmi2GetBooleanStatus) X(fmi2GetStringStatus)
#define DECLARE(f) static f##TYPE *p_##f;
POINTERS(DECLARE)

static void fail(const char *format, ...) {
    va_list args;
    va_start(args, format);
    vsnprintf(failure, sizeof failure, format, args);
    va_end(args);
}

static int start_python(void) {
    void *py = NULL;
    if (!dlsym(RTLD_DEFAULT, "Py_IsInitialized")) {
        py = dlopen(NMTF_LIBPYTHON, RTLD_NOW | RTLD_GLOBAL);
        if (!py) {
            fail("cannot load the Python library this FMU was built with (%s): %s", NMTF_LIBPYTHON, dlerror());
            return 0;
        }
    }
#define SYM(name) ((__typeof__(&name))dlsym(py ? py : RTLD_DEFAULT, #name))
    __typeof__(&Py_IsInitialized) is_initialized = SYM(Py_IsInitialized);
    __typeof__(&PyConfig_InitPythonConfig) init_config = SYM(PyConfig_InitPythonConfig);
    __typeof__(&PyConfig_SetBytesString) set_string = SYM(PyConfig_SetBytesString);
    __typeof__(&PyConfig_Clear) clear_config = SYM(PyConfig_Clear);
    __typeof__(&Py_InitializeFromConfig) initialize = SYM(Py_InitializeFromConfig);
    __typeof__(&PyStatus_Exception) is_error = SYM(PyStatus_Exception);
    __typeof__(&PyEval_SaveThread) release_gil = SYM(PyEval_SaveThread);
    if (!is_initialized || !init_config || !set_string || !clear_config || !initialize || !is_error
        || !release_gil) {
        fail("the Python library in this process lacks the PyConfig API (Python >= 3.8 is needed)");
        return 0;
    }
    if (is_initialized()) return 1;
    PyConfig config;
    init_config(&config);
    config.install_signal_handlers = 0;
    config.parse_argv = 0;
    PyStatus status = set_string(&config, &config.executable, NMTF_EXECUTABLE);
    if (!is_error(status)) status = initialize(&config);
    clear_config(&config);
    if (is_error(status)) {
        fail("cannot start Python as %s: %s", NMTF_EXECUTABLE, status.err_msg ? status.err_msg : "unknown error");
        return 0;
    }
    release_gil();
    return 1;
}

static void load(void) {
    Dl_info self;
    char path[PATH_MAX];
    if (!dladdr((void *)&load, &self) || !self.dli_fname) {
        fail("cannot find the folder of this FMU's binary");
        return;
    }
    snprintf(path, sizeof path, "%s", self.dli_fname);
    char *slash = strrchr(path, '/');
    size_t dir = slash ? (size_t)(slash - path + 1) : 0;
    snprintf(path + dir, sizeof path - dir, "%s", NMTF_REAL_BINARY);
    if (!start_python()) return;
    void *handle = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!handle) {
        fail("cannot load pythonfmu's binary %s: %s", path, dlerror());
        return;
    }
#define RESOLVE(f) p_##f = (f##TYPE *)dlsym(handle, #f);
    POINTERS(RESOLVE)
    if (!p_fmi2Instantiate || !p_fmi2FreeInstance || !p_fmi2DoStep) {
        fail("%s does not export the FMI 2.0 functions", path);
        return;
    }
    /* pythonfmu 0.7 resets a static shared_ptr in its ELF destructor, which at process exit runs after that
       static was destroyed (use after free; the heap is then corrupted, and e.g. scipy's libgfortran aborts
       in its own destructor). Reset it from an exit handler registered now, which runs before the static's
       destructor (and at dlclose of this loader, if that comes first): both later resets are then no-ops. */
    release_state = (void (*)(void))dlsym(handle, "finalizePythonInterpreter");
    if (release_state) atexit(release_python_state);
    real = handle;
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String resources,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible, fmi2Boolean loggingOn) {
    pthread_once(&once, load);
    if (!real) {
        if (functions && functions->logger)
            functions->logger(functions->componentEnvironment, name, fmi2Error, "logStatusError", "%s", failure);
        return NULL;
    }
    return p_fmi2Instantiate(name, type, guid, resources, functions, visible, loggingOn);
}

#define CALL(f, ...) return p_##f ? p_##f(__VA_ARGS__) : fmi2Error
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cats[]) {
    CALL(fmi2SetDebugLogging, c, on, n, cats); }
void fmi2FreeInstance(fmi2Component c) { if (p_fmi2FreeInstance) p_fmi2FreeInstance(c); }
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDefined, fmi2Real tol, fmi2Real start,
                               fmi2Boolean stopDefined, fmi2Real stop) {
    CALL(fmi2SetupExperiment, c, tolDefined, tol, start, stopDefined, stop); }
fmi2Status fmi2EnterInitializationMode(fmi2Component c) { CALL(fmi2EnterInitializationMode, c); }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) { CALL(fmi2ExitInitializationMode, c); }
fmi2Status fmi2Terminate(fmi2Component c) { CALL(fmi2Terminate, c); }
fmi2Status fmi2Reset(fmi2Component c) { CALL(fmi2Reset, c); }
fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    CALL(fmi2GetReal, c, vr, n, v); }
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]) {
    CALL(fmi2GetInteger, c, vr, n, v); }
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]) {
    CALL(fmi2GetBoolean, c, vr, n, v); }
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]) {
    CALL(fmi2GetString, c, vr, n, v); }
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]) {
    CALL(fmi2SetReal, c, vr, n, v); }
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]) {
    CALL(fmi2SetInteger, c, vr, n, v); }
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]) {
    CALL(fmi2SetBoolean, c, vr, n, v); }
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]) {
    CALL(fmi2SetString, c, vr, n, v); }
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) { CALL(fmi2GetFMUstate, c, s); }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { CALL(fmi2SetFMUstate, c, s); }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) { CALL(fmi2FreeFMUstate, c, s); }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *size) {
    CALL(fmi2SerializedFMUstateSize, c, s, size); }
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte bytes[], size_t size) {
    CALL(fmi2SerializeFMUstate, c, s, bytes, size); }
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[], size_t size, fmi2FMUstate *s) {
    CALL(fmi2DeSerializeFMUstate, c, bytes, size, s); }
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real dv[],
                                        fmi2Real dz[]) {
    CALL(fmi2GetDirectionalDerivative, c, u, nu, z, nz, dv, dz); }
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real v[]) {
    CALL(fmi2SetRealInputDerivatives, c, vr, n, order, v); }
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer order[], fmi2Real v[]) {
    CALL(fmi2GetRealOutputDerivatives, c, vr, n, order, v); }
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean discard) {
    CALL(fmi2DoStep, c, t, h, discard); }
fmi2Status fmi2CancelStep(fmi2Component c) { CALL(fmi2CancelStep, c); }
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v) { CALL(fmi2GetStatus, c, k, v); }
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v) {
    CALL(fmi2GetRealStatus, c, k, v); }
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v) {
    CALL(fmi2GetIntegerStatus, c, k, v); }
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v) {
    CALL(fmi2GetBooleanStatus, c, k, v); }
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v) {
    CALL(fmi2GetStringStatus, c, k, v); }
"""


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
        source.write_text(_SOURCE, encoding="utf-8")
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
