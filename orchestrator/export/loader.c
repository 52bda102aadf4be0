/* nmtf native loader: what it does and why is in orchestrator/export/native_loader.py.
   Compiled at build time with -DNMTF_LIBPYTHON, -DNMTF_EXECUTABLE and -DNMTF_REAL_BINARY (string literals). */
#include <Python.h> /* first, as Python asks; it also defines _GNU_SOURCE (dladdr, RTLD_DEFAULT) */
#include <dlfcn.h>
#include <limits.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "fmi2Functions.h"

/* Marks a library as this loader: a master may keep it loaded until the process exits (the exit handler below
   makes that safe), where pythonfmu's own binary must be unloaded after use. */
const int nmtf_native_loader = 1;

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
