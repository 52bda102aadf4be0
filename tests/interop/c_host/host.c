/* A minimal FMI 2.0 co-simulation host in C, with no Python of its own (tests/interop/test_c_host.py).
 *
 *   host UNZIPDIR MODEL_IDENTIFIER GUID STEPS STEP_SIZE OUT_VRS [VR=VALUE | pVR=VALUE ...]
 *
 * prints its environment to stderr ("env KEY=VALUE" lines, what the FMU can see), loads
 * UNZIPDIR/binaries/linux64/MODEL_IDENTIFIER.so, instantiates it (logging on, messages to stderr),
 * sets up the experiment at t = 0, sets the Real inputs VR=VALUE and parameters pVR=VALUE in initialization
 * mode, leaves it, prints the Reals OUT_VRS (comma separated value references) once, then STEPS times sets
 * the inputs again, calls doStep(k * STEP_SIZE, STEP_SIZE) and prints the Reals; then terminate,
 * freeInstance and dlclose.
 * Every printed line is "k,v1,v2,..." with %.17g. Exit status: 0, or 2 + the failing call's position.
 */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...) {
    (void)env;
    va_list args;
    va_start(args, message);
    fprintf(stderr, "[%s status %d %s] ", name ? name : "?", (int)status, category ? category : "");
    vfprintf(stderr, message, args);
    fputc('\n', stderr);
    va_end(args);
}

static size_t parse_vrs(const char *text, fmi2ValueReference *out, size_t max) {
    size_t n = 0;
    const char *p = text;
    while (*p && n < max) {
        char *end;
        out[n++] = (fmi2ValueReference)strtoul(p, &end, 10);
        p = *end == ',' ? end + 1 : end;
        if (end == p && *p) return 0;
    }
    return n;
}

static void print_row(int k, const fmi2Real *v, size_t n) {
    printf("%d", k);
    for (size_t i = 0; i < n; i++) printf(",%.17g", v[i]);
    printf("\n");
}

#define LOAD(f)                                                                                                 \
    f##TYPE *f = (f##TYPE *)dlsym(lib, #f);                                                                     \
    if (!f) {                                                                                                   \
        fprintf(stderr, "missing %s\n", #f);                                                                    \
        return 1;                                                                                               \
    }
#define CHECK(call, code)                                                                                       \
    if ((call) != fmi2OK) {                                                                                     \
        fprintf(stderr, "%s failed\n", #call);                                                                  \
        return code;                                                                                            \
    }

extern char **environ;

int main(int argc, char **argv) {
    if (argc < 7) {
        fprintf(stderr, "usage: %s UNZIPDIR MODEL_IDENTIFIER GUID STEPS STEP_SIZE OUT_VRS [VR=VALUE ...]\n", argv[0]);
        return 1;
    }
    for (char **e = environ; *e; e++) fprintf(stderr, "env %s\n", *e); /* what this host really got */
    const char *dir = argv[1], *id = argv[2], *guid = argv[3];
    int steps = atoi(argv[4]);
    double h = strtod(argv[5], NULL);
    fmi2ValueReference out[64], in[64], par[64];
    fmi2Real out_values[64], in_values[64], par_values[64];
    size_t n_out = parse_vrs(argv[6], out, 64), n_in = 0, n_par = 0;
    for (int i = 7; i < argc && n_in < 64 && n_par < 64; i++) {
        char *eq = strchr(argv[i], '=');
        if (!eq) return 1;
        if (argv[i][0] == 'p') {
            par[n_par] = (fmi2ValueReference)strtoul(argv[i] + 1, NULL, 10);
            par_values[n_par++] = strtod(eq + 1, NULL);
        } else {
            in[n_in] = (fmi2ValueReference)strtoul(argv[i], NULL, 10);
            in_values[n_in++] = strtod(eq + 1, NULL);
        }
    }

    char path[4096], resources[4200];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, id);
    snprintf(resources, sizeof resources, "file://%s/resources", dir);
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "dlopen failed: %s\n", dlerror());
        return 2;
    }
    LOAD(fmi2GetVersion) LOAD(fmi2Instantiate) LOAD(fmi2SetupExperiment) LOAD(fmi2EnterInitializationMode)
    LOAD(fmi2ExitInitializationMode) LOAD(fmi2SetReal) LOAD(fmi2GetReal) LOAD(fmi2DoStep) LOAD(fmi2Terminate)
    LOAD(fmi2FreeInstance)
    if (strcmp(fmi2GetVersion(), "2.0") != 0) return 3;

    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    fmi2Component c = fmi2Instantiate("c_host", fmi2CoSimulation, guid, resources, &callbacks, fmi2False, fmi2True);
    if (!c) {
        fprintf(stderr, "fmi2Instantiate returned NULL\n");
        return 4;
    }
    CHECK(fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0), 5)
    CHECK(fmi2EnterInitializationMode(c), 6)
    if (n_par) CHECK(fmi2SetReal(c, par, n_par, par_values), 7)
    if (n_in) CHECK(fmi2SetReal(c, in, n_in, in_values), 7)
    CHECK(fmi2ExitInitializationMode(c), 8)
    CHECK(fmi2GetReal(c, out, n_out, out_values), 9)
    print_row(0, out_values, n_out);
    for (int k = 0; k < steps; k++) {
        if (n_in) CHECK(fmi2SetReal(c, in, n_in, in_values), 10)
        CHECK(fmi2DoStep(c, k * h, h, fmi2True), 11)
        CHECK(fmi2GetReal(c, out, n_out, out_values), 12)
        print_row(k + 1, out_values, n_out);
    }
    CHECK(fmi2Terminate(c), 13)
    fmi2FreeInstance(c);
    fflush(stdout);
    dlclose(lib);
    return 0;
}
