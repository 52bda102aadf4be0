/* nmtf native loader: what it does and why is in orchestrator/export/native_loader.py.
   Compiled at build time with -DNMTF_MODEL, -DNMTF_GUID, -DNMTF_BUILD_PYTHON and -DNMTF_REAL_BINARY (string
   literals) and with probe.h, which defines NMTF_PROBE: the source of python_probe.py as a string literal.
   It includes no Python header and links no libpython: every Python function is looked up at run time, from
   the interpreter already in the process or from the one it finds, and only the stable C API is used. */
#define _GNU_SOURCE /* dladdr, RTLD_DEFAULT */
#include <dlfcn.h>
#include <errno.h>
#include <limits.h>
#include <math.h> /* NAN (a constant: no libm) */
#include <poll.h>
#include <pthread.h>
#include <signal.h>
#include <spawn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <strings.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>
#include "fmi2Functions.h"
#include "probe.h"

extern char **environ;

/* Marks a library as this loader: a master may keep it loaded until the process exits (the exit handler below
   makes that safe), where pythonfmu's own binary must be unloaded after use. */
const int nmtf_native_loader = 1;

#define ENV_PYTHON "NMTF_FMU_PYTHON"
#define MAX_PATHS 256

/* ---- the Python C API, looked up at run time (stable ABI functions only) ---------------------------------- */

typedef struct py_object PyObject;
static struct {
    int (*IsInitialized)(void);
    void (*InitializeEx)(int);
    void *(*SaveThread)(void);
    int (*GILEnsure)(void);
    void (*GILRelease)(int);
    PyObject *(*RunString)(const char *, int, PyObject *, PyObject *);
    PyObject *(*DictNew)(void);
    int (*DictSet)(PyObject *, const char *, PyObject *);
    PyObject *(*ListNew)(long);
    int (*ListAppend)(PyObject *, PyObject *);
    PyObject *(*Decode)(const char *);
    const char *(*AsUTF8)(PyObject *);
    void (*DecRef)(PyObject *);
    void (*ErrPrint)(void);
} py;
enum { PY_FILE_INPUT = 257, PY_EVAL_INPUT = 258 };

static int bind_python(void *lib) {
#define BIND(field, name) if (!(*(void **)&py.field = dlsym(lib, name))) return 0;
    BIND(IsInitialized, "Py_IsInitialized") BIND(InitializeEx, "Py_InitializeEx")
    BIND(SaveThread, "PyEval_SaveThread") BIND(GILEnsure, "PyGILState_Ensure") BIND(GILRelease, "PyGILState_Release")
    BIND(RunString, "PyRun_String") BIND(DictNew, "PyDict_New") BIND(DictSet, "PyDict_SetItemString")
    BIND(ListNew, "PyList_New") BIND(ListAppend, "PyList_Append") BIND(Decode, "PyUnicode_DecodeFSDefault")
    BIND(AsUTF8, "PyUnicode_AsUTF8") BIND(DecRef, "Py_DecRef") BIND(ErrPrint, "PyErr_Print")
    return 1;
}

/* ---- state ------------------------------------------------------------------------------------------------ */

static char failure[8192];       /* why no instance can be made (logged by every fmi2Instantiate) */
static char started_note[PATH_MAX + 256]; /* which Python this loader started, logged at each instantiate */
static char requirements[PATH_MAX];
static void *real;               /* pythonfmu's binary, once loaded */
static int python_ready;         /* the FMU's requirements were found in the Python that runs it */
static int started_failed;       /* a Python was loaded and did not start: final for this process */
static pthread_mutex_t lock = PTHREAD_MUTEX_INITIALIZER;
static void (*release_state)(void);
static int reloaded; /* pythonfmu's binary was loaded already: this library was unloaded since, and loaded again */
static int pinned;   /* this library stays loaded until the process exits */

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

static void release_python_state(void) {
    if (release_state) release_state();
    release_state = NULL;
}

static void fail(const char *format, ...) {
    va_list args;
    va_start(args, format);
    vsnprintf(failure, sizeof failure, format, args);
    va_end(args);
}

static void append(char *buf, size_t size, const char *format, ...) {
    size_t used = strlen(buf);
    if (used + 1 >= size) return;
    va_list args;
    va_start(args, format);
    vsnprintf(buf + used, size - used, format, args);
    va_end(args);
}

/* ---- running the probe in a Python ------------------------------------------------------------------------ */

/* Run NMTF_PROBE in a fresh namespace of the current interpreter (GIL held) and evaluate `expression` there,
   with `requirements_file` and, if given, `paths` and `executable` bound; returns a new reference or NULL. */
static PyObject *probe_eval(const char *expression, PyObject *paths, const char *executable) {
    PyObject *g = py.DictNew(), *result = NULL;
    if (!g) return NULL;
    PyObject *name = py.Decode("nmtf_probe"), *req = py.Decode(requirements);
    if (name && req && py.DictSet(g, "__name__", name) == 0 && py.DictSet(g, "requirements_file", req) == 0
        && (!paths || py.DictSet(g, "paths", paths) == 0)) {
        PyObject *exe = executable ? py.Decode(executable) : NULL;
        if (!executable || (exe && py.DictSet(g, "executable", exe) == 0)) {
            PyObject *module = py.RunString(NMTF_PROBE, PY_FILE_INPUT, g, g);
            if (module) {
                py.DecRef(module);
                result = py.RunString(expression, PY_EVAL_INPUT, g, g);
            }
        }
        if (exe) py.DecRef(exe);
    }
    if (name) py.DecRef(name);
    if (req) py.DecRef(req);
    if (!result) py.ErrPrint();
    py.DecRef(g);
    return result;
}

/* The Python in this process can run the FMU: check the requirements there (a Python host). */
static int check_python_in_process(void) {
    int gil = py.GILEnsure();
    PyObject *why = probe_eval("problem(requirements_file)", NULL, NULL);
    const char *text = why ? py.AsUTF8(why) : NULL;
    int ok = text && !*text;
    if (!why || !text) fail(NMTF_MODEL ": checking its requirements (%s) in this process's Python failed (its "
                            "traceback is on stderr)", requirements);
    else if (!ok) fail(NMTF_MODEL ": the Python in this process cannot run it: %s", text);
    if (why) py.DecRef(why);
    py.GILRelease(gil);
    return ok;
}

/* ---- finding a Python (a C/C++ host) ---------------------------------------------------------------------- */

typedef struct {
    char version[32], executable[PATH_MAX], libpython[PATH_MAX], home[2 * PATH_MAX + 2], problem[2048];
    char *paths[MAX_PATHS];
    int npaths, complete;
} Probe;

static void probe_free(Probe *p) {
    for (int i = 0; i < p->npaths; i++) free(p->paths[i]);
    p->npaths = 0;
}

static void take(char *field, size_t size, const char *value) { snprintf(field, size, "%s", value); }

/* The probe's first stage, valid Python 2 and 3: it says the version before the probe itself (Python >= 3.6 syntax)
   is compiled, so an old interpreter is named as too old instead of "not answering". */
static const char PROBE_STAGE[] =
    "import sys; v = sys.version_info; sys.stdout.write('version=%d.%d.%d\\n' % (v[0], v[1], v[2])); "
    "sys.stdout.flush(); source = sys.argv.pop(1); exec(compile(source, 'nmtf_probe', 'exec'))";
#define PROBE_TIMEOUT_S 20 /* s: a candidate that has not answered by then is killed and passed over */
#define ENV_PROBE_TIMEOUT "NMTF_FMU_PROBE_TIMEOUT" /* overrides it (s) */

static long probe_timeout_ms(void) {
    const char *given = getenv(ENV_PROBE_TIMEOUT);
    double s = given && *given ? atof(given) : 0.0;
    return (long)(1000.0 * (s > 0.0 && s < 3600.0 ? s : PROBE_TIMEOUT_S));
}

static void parse_report_line(char *line, Probe *p) {
    char *eq = strchr(line, '=');
    if (!eq) return;
    *eq = 0;
    const char *key = line, *value = eq + 1;
    if (!strcmp(key, "version")) take(p->version, sizeof p->version, value);
    else if (!strcmp(key, "executable")) take(p->executable, sizeof p->executable, value);
    else if (!strcmp(key, "libpython")) take(p->libpython, sizeof p->libpython, value);
    else if (!strcmp(key, "home")) take(p->home, sizeof p->home, value);
    else if (!strcmp(key, "problem")) take(p->problem, sizeof p->problem, value);
    else if (!strcmp(key, "path") && p->npaths < MAX_PATHS) p->paths[p->npaths++] = strdup(value);
    else if (!strcmp(key, "end")) p->complete = 1;
}

/* Run `python -c PROBE_STAGE NMTF_PROBE requirements` and read its report until its "end" line, for at most
   PROBE_TIMEOUT_S (a candidate that hangs, or leaves a child holding its stdout, is killed); 0 if it could not be
   run, or did not answer in full (why says which, and names a Python older than 3.10 as too old). */
static int probe_run(const char *python, Probe *p, char *why, size_t why_size) {
    memset(p, 0, sizeof *p);
    int fds[2];
    if (pipe(fds) != 0) {
        snprintf(why, why_size, "pipe: %s", strerror(errno));
        return 0;
    }
    posix_spawn_file_actions_t actions;
    posix_spawn_file_actions_init(&actions);
    posix_spawn_file_actions_adddup2(&actions, fds[1], STDOUT_FILENO);
    posix_spawn_file_actions_addclose(&actions, fds[0]);
    posix_spawn_file_actions_addopen(&actions, STDERR_FILENO, "/dev/null", 0, 0);
    char *argv[] = {(char *)python, "-c", (char *)PROBE_STAGE, (char *)NMTF_PROBE, requirements, NULL};
    pid_t pid;
    int err = strchr(python, '/') ? posix_spawn(&pid, python, &actions, NULL, argv, environ)
                                  : posix_spawnp(&pid, python, &actions, NULL, argv, environ);
    posix_spawn_file_actions_destroy(&actions);
    close(fds[1]);
    if (err != 0) {
        close(fds[0]);
        snprintf(why, why_size, "cannot run it: %s", strerror(err));
        return 0;
    }
    char line[PATH_MAX + 64];
    size_t used = 0;
    int timed_out = 0;
    struct timespec start, now;
    long timeout_ms = probe_timeout_ms();
    clock_gettime(CLOCK_MONOTONIC, &start);
    while (!p->complete) {
        clock_gettime(CLOCK_MONOTONIC, &now);
        long left = timeout_ms - ((now.tv_sec - start.tv_sec) * 1000L +
                                                (now.tv_nsec - start.tv_nsec) / 1000000L);
        if (left <= 0) {
            timed_out = 1;
            break;
        }
        struct pollfd pfd = {fds[0], POLLIN, 0};
        int ready = poll(&pfd, 1, (int)left);
        if (ready < 0 && errno == EINTR) continue;
        if (ready <= 0) continue; /* the deadline is checked above */
        char chunk[4096];
        ssize_t got = read(fds[0], chunk, sizeof chunk);
        if (got < 0 && errno == EINTR) continue;
        if (got <= 0) break; /* end of its output */
        for (ssize_t i = 0; i < got && !p->complete; i++) {
            if (chunk[i] == '\n') {
                line[used] = 0;
                parse_report_line(line, p);
                used = 0;
            } else if (used + 1 < sizeof line) {
                line[used++] = chunk[i];
            }
        }
    }
    close(fds[0]);
    int status = 0;
    if (timed_out || !p->complete) kill(pid, SIGKILL); /* it hangs, or said all it will: no zombie, no hang */
    while (waitpid(pid, &status, 0) < 0 && errno == EINTR) {}
    if (!p->complete) {
        int major = 0, minor = 0;
        if (sscanf(p->version, "%d.%d", &major, &minor) == 2 && (major < 3 || (major == 3 && minor < 10)))
            snprintf(why, why_size, "it is Python %s, too old: this FMU needs CPython 3.10-3.13", p->version);
        else if (timed_out)
            snprintf(why, why_size, "it did not answer within %g s (killed; " ENV_PROBE_TIMEOUT " sets the bound)",
                     timeout_ms / 1000.0);
        else
            snprintf(why, why_size, "it did not answer (is it a CPython?)");
        probe_free(p);
        return 0;
    }
    return 1;
}

/* Why the probed Python cannot be used, or NULL. */
static const char *unusable(const Probe *p) {
    if (*p->problem) return p->problem;
    if (!*p->libpython) return "it has no shared libpython (it was built without --enable-shared)";
    return NULL;
}

/* Load and start the probed interpreter in this process as that interpreter (its stdlib, its sys.path). */
static int start_python(const Probe *p) {
    started_failed = 1; /* until it has started: a libpython once loaded stays, so no other can be tried */
    void *lib = dlopen(p->libpython, RTLD_NOW | RTLD_GLOBAL);
    if (!lib) {
        fail(NMTF_MODEL ": cannot load %s: %s", p->libpython, dlerror());
        return 0;
    }
    if (!bind_python(lib)) {
        fail(NMTF_MODEL ": %s lacks the Python C API functions the loader uses", p->libpython);
        return 0;
    }
    if (!py.IsInitialized()) {
        /* PYTHONHOME for the start only: the interpreter then finds its own standard library, whatever the host's
           program name and PATH are. Restored at once (the host's child processes never see it). */
        const char *before = getenv("PYTHONHOME");
        char *saved = before ? strdup(before) : NULL;
        setenv("PYTHONHOME", p->home, 1);
        py.InitializeEx(0); /* 0: no signal handlers (the host owns SIGINT) */
        if (saved) { setenv("PYTHONHOME", saved, 1); free(saved); } else unsetenv("PYTHONHOME");
        PyObject *paths = py.ListNew(0);
        for (int i = 0; paths && i < p->npaths; i++) {
            PyObject *item = py.Decode(p->paths[i]);
            if (item) { py.ListAppend(paths, item); py.DecRef(item); }
        }
        PyObject *done = paths ? probe_eval("adopt(paths, executable)", paths, p->executable) : NULL;
        if (paths) py.DecRef(paths);
        if (!done) {
            fail(NMTF_MODEL ": started %s but could not set its sys.path (traceback on stderr)", p->executable);
            return 0;
        }
        py.DecRef(done);
        py.SaveThread(); /* release the GIL: pythonfmu takes it per call */
    }
    started_failed = 0;
    return 1;
}

/* The candidates in order: NMTF_FMU_PYTHON (if set, the only one), the build Python, python3 on PATH. */
static int find_and_start_python(void) {
    char tried[6144] = "", why[512];
    const char *chosen = getenv(ENV_PYTHON);
    const char *candidates[3];
    const char *labels[3];
    int n = 0;
    if (chosen && *chosen) {
        candidates[n] = chosen, labels[n++] = ENV_PYTHON;
    } else {
        candidates[n] = NMTF_BUILD_PYTHON, labels[n++] = "the build Python";
        candidates[n] = "python3", labels[n++] = "python3 on PATH";
    }
    for (int i = 0; i < n; i++) {
        Probe p;
        if (candidates[i][0] == '/' && access(candidates[i], X_OK) != 0) {
            append(tried, sizeof tried, "%s%s %s: %s", *tried ? "; " : "", labels[i], candidates[i], strerror(errno));
            continue;
        }
        if (!probe_run(candidates[i], &p, why, sizeof why)) {
            append(tried, sizeof tried, "%s%s %s: %s", *tried ? "; " : "", labels[i], candidates[i], why);
            continue;
        }
        const char *bad = unusable(&p);
        if (bad) {
            append(tried, sizeof tried, "%s%s %s: %s", *tried ? "; " : "", labels[i], candidates[i], bad);
            probe_free(&p);
            continue;
        }
        int ok = start_python(&p);
        if (ok) snprintf(started_note, sizeof started_note, NMTF_MODEL ": running in Python %s (%s), found as %s",
                         p.version, p.executable, labels[i]);
        probe_free(&p);
        return ok;
    }
    fail(NMTF_MODEL ": no Python can run this FMU (tried %s%s). Set " ENV_PYTHON " to the python of a CPython "
         "3.10-3.13 (built with --enable-shared, as pyenv, python.org and Linux distributions build it) that has "
         "the packages in %s", tried, chosen && *chosen ? "" : "; " ENV_PYTHON " is not set", requirements);
    return 0;
}

/* ---- loading pythonfmu's binary --------------------------------------------------------------------------- */

static int here(char *dir, size_t size) {
    Dl_info self;
    if (!dladdr((void *)&here, &self) || !self.dli_fname) return 0;
    snprintf(dir, size, "%s", self.dli_fname);
    char *slash = strrchr(dir, '/');
    if (!slash) return 0;
    slash[1] = 0;
    return 1;
}

/* Keep this library loaded until the process exits, as pythonfmu's binary (which it never unloads) and the Python in
   it stay: then the instances kept below are not lost, and the requirements are not checked again at every load.
   Only for a folder the host comes back to (see Core): a host that unpacks every instance into a folder of its own
   loads a library per instance, and each would stay (about 60 kB) for nothing. 1 where it is pinned. */
static int pin(void) {
    Dl_info self;
    if (!pinned && dladdr((void *)&here, &self) && self.dli_fname &&
        dlopen(self.dli_fname, RTLD_NOW | RTLD_LOCAL | RTLD_NOLOAD | RTLD_NODELETE))
        pinned = 1; /* that handle is never closed */
    return pinned;
}

/* Once per process (under `lock`): a Python that can run the FMU, then pythonfmu's binary. */
static int ready(void) {
    if (real && python_ready) return 1;
    char dir[PATH_MAX], path[PATH_MAX];
    if (!here(dir, sizeof dir)) {
        fail(NMTF_MODEL ": cannot find the folder of this FMU's binary");
        return 0;
    }
    snprintf(requirements, sizeof requirements, "%s../../resources/requirements.txt", dir);
    if (!python_ready) {
        if (started_failed) return 0;
        void *in_process = dlsym(RTLD_DEFAULT, "Py_IsInitialized");
        if (in_process && ((int (*)(void))in_process)()) {
            if (!bind_python(RTLD_DEFAULT)) {
                fail(NMTF_MODEL ": the Python in this process lacks the C API functions the loader uses");
                return 0;
            }
            if (!check_python_in_process()) return 0; /* checked again next time: the user may install it */
        } else if (!find_and_start_python()) {
            return 0; /* tried again next time, unless a Python was loaded and failed (started_failed) */
        }
        python_ready = 1; /* for a Python it found, the probe checked the requirements in that interpreter */
    }
    if (real) return 1;
    snprintf(path, sizeof path, "%s%s", dir, NMTF_REAL_BINARY);
    void *before = dlopen(path, RTLD_NOW | RTLD_LOCAL | RTLD_NOLOAD); /* this library never unloads it */
    if (before) {
        reloaded = 1;
        dlclose(before);
    } else {
        (void)dlerror(); /* not loaded yet: no error to leave pending */
    }
    void *handle = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!handle) {
        fail(NMTF_MODEL ": cannot load pythonfmu's binary %s: %s", path, dlerror());
        return 0;
    }
#define RESOLVE(f) p_##f = (f##TYPE *)dlsym(handle, #f);
    POINTERS(RESOLVE)
    if (!p_fmi2Instantiate || !p_fmi2FreeInstance || !p_fmi2DoStep) {
        fail(NMTF_MODEL ": %s does not export the FMI 2.0 functions", path);
        return 0;
    }
    /* pythonfmu 0.7 resets a static shared_ptr in its ELF destructor, which at process exit runs after that
       static was destroyed (use after free; the heap is then corrupted, and e.g. scipy's libgfortran aborts
       in its own destructor). Reset it from an exit handler registered now, which runs before the static's
       destructor (and at dlclose of this loader, if that comes first): both later resets are then no-ops. */
    release_state = (void (*)(void))dlsym(handle, "finalizePythonInterpreter");
    if (release_state) atexit(release_python_state);
    real = handle;
    if (reloaded) pin(); /* a host that unloads the library after each fmi2FreeInstance (fmpy does) comes back */
    return 1;
}

/* ---- instances: the host's logger, and statuses that say what was logged ---------------------------------- */

/* Our component: pythonfmu's (a Core), and the host's callbacks. pythonfmu's instance always logs (it forwards
   nothing otherwise); the relay passes a message on when the host asked for its category, and errors always. A call
   during which the FMU logged an error returns fmi2Error (pythonfmu returns OK or Discard there): a refused
   value, a configuration error, an unknown value reference. */
typedef struct Core Core;
typedef struct Instance {
    fmi2Component real;    /* pythonfmu's instance (core->real) */
    Core *core;
    fmi2CallbackFunctions host;
    fmi2Status worst; /* the worst status logged during the current call */
    int logging;      /* the host's loggingOn */
    int muted;        /* the fmi2Reset that readies a kept pythonfmu instance is running: nothing is the host's */
    int reused;       /* pythonfmu's instance was kept from an earlier fmi2Instantiate (see Core) */
    int stepped;      /* a doStep completed (OK or Discard): pythonfmu's last successful time is this instance's */
    int discarded;    /* a doStep returned fmi2Discard: pythonfmu's fmi2Terminated status (it never clears it) */
    int broken;       /* pythonfmu raised (fmi2Fatal) or refused to start: its instance is freed, never kept */
    size_t ncategories;
    char **categories;
    char *name;            /* the host's instanceName, for the messages this library logs itself */
    struct Instance *next; /* the live instances, a list (alive()) */
} Instance;

/* pythonfmu's instance, and the callbacks it was given (its logger keeps their address): they outlive the host's
   instance when fmi2FreeInstance keeps them for the next fmi2Instantiate of the same resources and name.

   pythonfmu 0.7's fmi2Instantiate leaks about 1 kB of Python objects every time (it inserts the resources folder
   into sys.path and never releases its string; it runs the FMU script again and keeps, for every class the script
   defines, a list of its MRO and the repr and UTF-8 bytes of every class in it), and its fmi2FreeInstance gives
   none of it back. A host that instantiates and frees each run (fmpy's FMU2Slave, say) grew by that much per run.
   So fmi2FreeInstance keeps pythonfmu's instance (at most KEPT_MAX of them, the oldest freed first), and an
   fmi2Instantiate with the same resource folder, instanceName and visible flag takes it back through pythonfmu's
   fmi2Reset, which builds a new instance of the slave class with exactly the arguments fmi2Instantiate gives it;
   pythonfmu's script, sys.path and class lookup are then not touched. Only pythonfmu's two status values are its
   own and not reset: fmi2GetRealStatus(fmi2LastSuccessfulTime) and fmi2GetBooleanStatus(fmi2Terminated) are
   answered here for a kept instance as a new one answers them (NaN before the first step, fmi2False until a step
   was discarded). An instance is kept only where the host is seen to come back: the same folder and name were
   instantiated and freed once before while this library stayed loaded; the library then stays loaded (pin()),
   and it is kept loaded at once where it is loaded again for a folder it was unloaded from (a host that unloads
   the library after each run, as fmpy does). A host that unpacks every instance into a folder of its own
   (libcosim) never comes back to one, and keeping its instance (100-200 kB of Python objects) or this library
   would only cost memory; nor are instances kept for a host that names every instance anew. */
struct Core {
    fmi2Component real;
    fmi2CallbackFunctions ours; /* relay, with componentEnvironment = this Core */
    Instance *owner;            /* the host's instance using it; NULL while kept (nothing is relayed then) */
    char *folder, *name;
    int visible;
    Core *next; /* in the list of kept ones */
};

/* Every instance this library made and has not freed. A host that frees an instance twice, or calls into one
   it freed, gets fmi2Error (or nothing, for the free) instead of a crash inside pythonfmu; the check costs one
   uncontended lock and a walk over the live instances (a few, in any host). */
static Instance *live;
static pthread_mutex_t live_lock = PTHREAD_MUTEX_INITIALIZER;

static int alive(const Instance *in) {
    int found = 0;
    pthread_mutex_lock(&live_lock);
    for (const Instance *i = live; i && !found; i = i->next) found = i == in;
    pthread_mutex_unlock(&live_lock);
    return found;
}

static void enlist(Instance *in) {
    pthread_mutex_lock(&live_lock);
    in->next = live;
    live = in;
    pthread_mutex_unlock(&live_lock);
}

static int delist(const Instance *in) { /* 1 where in was alive */
    int found = 0;
    pthread_mutex_lock(&live_lock);
    for (Instance **i = &live; *i; i = &(*i)->next)
        if (*i == in) {
            *i = in->next;
            found = 1;
            break;
        }
    pthread_mutex_unlock(&live_lock);
    return found;
}

/* Every FMU state this library handed out (fmi2GetFMUstate, fmi2DeSerializeFMUstate) and that was not freed. A
   state freed twice, used after its fmi2FreeFMUstate, or not made by this FMU gets fmi2Error and a logged reason
   instead of a crash inside pythonfmu. A state outlives the instance that made it (it holds its own copy), so
   another instance of this FMU may still set it or free it. */
typedef struct State {
    fmi2FMUstate state;
    struct State *next;
} State;
static State *states;

static int known_state(fmi2FMUstate s) {
    int found = 0;
    pthread_mutex_lock(&live_lock);
    for (const State *i = states; i && !found; i = i->next) found = i->state == s;
    pthread_mutex_unlock(&live_lock);
    return found;
}

static void enlist_state(fmi2FMUstate s) {
    if (!s || known_state(s)) return;
    State *node = malloc(sizeof *node);
    if (!node) return; /* not guarded then, but not lost: the host holds it */
    node->state = s;
    pthread_mutex_lock(&live_lock);
    node->next = states;
    states = node;
    pthread_mutex_unlock(&live_lock);
}

static int delist_state(fmi2FMUstate s) { /* 1 where s was known */
    int found = 0;
    pthread_mutex_lock(&live_lock);
    for (State **i = &states; *i; i = &(*i)->next)
        if ((*i)->state == s) {
            State *gone = *i;
            *i = gone->next;
            free(gone);
            found = 1;
            break;
        }
    pthread_mutex_unlock(&live_lock);
    return found;
}

/* ---- pythonfmu's instances kept between fmi2FreeInstance and fmi2Instantiate (see Core) ------------------- */

#define KEPT_MAX 8 /* pythonfmu instances kept per loaded library */
#define SEEN_MAX 16 /* folder and name pairs remembered as freed once */
static Core *kept;
static int nkept;
static char *seen[SEEN_MAX]; /* "visible folder\nname" of the pythonfmu instances freed once */
static int nseen;
static pthread_mutex_t kept_lock = PTHREAD_MUTEX_INITIALIZER;

static int same_key(const Core *c, const char *folder, const char *name, int visible) {
    return c->visible == visible && !strcmp(c->folder, folder) && !strcmp(c->name, name);
}

/* A kept pythonfmu instance for this folder, name and visible flag (taken out of the list), or NULL. */
static Core *take_kept(const char *folder, const char *name, int visible) {
    Core *found = NULL;
    pthread_mutex_lock(&kept_lock);
    for (Core **i = &kept; *i; i = &(*i)->next)
        if (same_key(*i, folder, name, visible)) {
            found = *i;
            *i = found->next;
            found->next = NULL;
            nkept--;
            break;
        }
    pthread_mutex_unlock(&kept_lock);
    return found;
}

static void core_free(Core *c) {
    if (c->real && p_fmi2FreeInstance) p_fmi2FreeInstance(c->real);
    free(c->folder);
    free(c->name);
    free(c);
}

/* Has this folder and name been freed before (remembered now if not)? Under kept_lock. */
static int freed_before(const Core *c) {
    size_t n = strlen(c->folder) + strlen(c->name) + 4;
    char *key = malloc(n);
    if (!key) return 0;
    snprintf(key, n, "%d%s\n%s", c->visible, c->folder, c->name);
    for (int i = 0; i < nseen; i++)
        if (!strcmp(seen[i], key)) {
            free(key);
            return 1;
        }
    if (nseen == SEEN_MAX) { /* forget the oldest */
        free(seen[0]);
        memmove(seen, seen + 1, (SEEN_MAX - 1) * sizeof *seen);
        nseen--;
    }
    seen[nseen++] = key;
    return 0;
}

/* The host freed its instance: keep pythonfmu's (its messages were delivered) if it may be asked for again, freeing
   the oldest kept one beyond KEPT_MAX; else free it. */
static void keep_or_free(Core *c, int keepable) {
    Core *evicted = NULL;
    c->owner = NULL;
    pthread_mutex_lock(&kept_lock);
    int keep = keepable && p_fmi2Reset && freed_before(c) && pin();
    if (keep) {
        c->next = kept;
        kept = c;
        if (++nkept > KEPT_MAX) {
            Core **last = &kept;
            while ((*last)->next) last = &(*last)->next;
            evicted = *last;
            *last = NULL;
            nkept--;
        }
    }
    pthread_mutex_unlock(&kept_lock);
    if (!keep) core_free(c);
    if (evicted) core_free(evicted);
}

/* Ready a kept pythonfmu instance for `in`: pythonfmu's fmi2Reset makes a new slave instance, as its
   fmi2Instantiate would. 0 where that failed: pythonfmu's state after a Python exception must not be touched again,
   so that instance (and its callbacks, which its logger holds) is left as it is, and a new one is instantiated. */
static int reuse(Instance *in, Core *c) {
    c->owner = in;
    in->core = c;
    in->real = c->real;
    in->muted = 1;
    fmi2Status status = p_fmi2Reset(c->real);
    in->muted = 0;
    in->worst = fmi2OK;
    if (status <= fmi2Warning) {
        in->reused = 1;
        return 1;
    }
    c->owner = NULL;
    in->core = NULL;
    in->real = NULL;
    return 0;
}

/* ---- the resource location: RFC 3986 file URIs, decoded and checked before pythonfmu sees them ------------- */

static int hex(char c) {
    return c >= '0' && c <= '9' ? c - '0' : c >= 'a' && c <= 'f' ? c - 'a' + 10 : c >= 'A' && c <= 'F' ? c - 'A' + 10
                                                                                                          : -1;
}

/* The local folder of a resource URI: file:///p, file:/p and file://localhost/p, percent-decoded, the query and
   fragment cut off (or a plain absolute path, taken as it is), checked to hold the FMU's resources; or 0 with why
   set. pythonfmu itself only strips "file://" and turns %20 into spaces, so any
   other form or escape (fmpy escapes every non-ASCII byte, '#', '%', '?') gave it a folder that does not exist,
   and then a NULL class it called. */
static int file_uri_path(const char *uri, const char *p, char *out, size_t size, char *why, size_t why_size);

static int resource_folder(const char *uri, char *out, size_t size, char *why, size_t why_size) {
    const char *p = uri;
    if (p[0] == '/') { /* not a URI but a plain absolute path, which some hosts pass: taken as it is */
        if (strlen(p) >= size) {
            snprintf(why, why_size, "fmuResourceLocation \"%.200s...\" is longer than a path can be", uri);
            return 0;
        }
        strcpy(out, p);
    } else if (strncmp(p, "file:", 5) != 0) {
        snprintf(why, why_size, "fmuResourceLocation \"%.200s\" is not a file: URI (the FMU's resources must be a "
                 "local folder, as file:///path)", uri);
        return 0;
    } else if (!file_uri_path(uri, p + 5, out, size, why, why_size))
        return 0;
    size_t k = strlen(out);
    while (k > 1 && out[k - 1] == '/') k--;
    out[k] = '\0';
    if (strstr(out, "%20")) { /* pythonfmu would read it as a space */
        snprintf(why, why_size, "the resource folder %.300s has \"%%20\" in its name, which pythonfmu reads as a "
                 "space: unzip the FMU elsewhere", out);
        return 0;
    }
    char marker[PATH_MAX + 32];
    struct stat st;
    snprintf(marker, sizeof marker, "%s/slavemodule.txt", out);
    if (stat(out, &st) != 0 || !S_ISDIR(st.st_mode) || access(marker, R_OK) != 0) {
        snprintf(why, why_size, "fmuResourceLocation \"%.200s\" is not this FMU's resources folder (%.300s has no "
                 "readable slavemodule.txt)", uri, out);
        return 0;
    }
    return 1;
}

/* The decoded path of a file URI after its "file:" (p), into out; or 0 with why set. */
static int file_uri_path(const char *uri, const char *p, char *out, size_t size, char *why, size_t why_size) {
    if (p[0] == '/' && p[1] == '/') { /* an authority: empty or localhost */
        p += 2;
        const char *end = strchr(p, '/');
        size_t n = end ? (size_t)(end - p) : strlen(p);
        if (n && !(n == 9 && strncasecmp(p, "localhost", 9) == 0)) {
            snprintf(why, why_size, "fmuResourceLocation \"%.200s\" names the host \"%.*s\": only local folders "
                     "(file:///path or file://localhost/path) can be read", uri, (int)(n < 100 ? n : 100), p);
            return 0;
        }
        p += n;
    }
    if (*p != '/') {
        snprintf(why, why_size, "fmuResourceLocation \"%.200s\" has no absolute path", uri);
        return 0;
    }
    size_t k = 0;
    for (; *p && *p != '?' && *p != '#'; p++) {
        char c = *p;
        if (c == '%') {
            int a = hex(p[1]), b = a < 0 ? -1 : hex(p[2]);
            if (b < 0) {
                snprintf(why, why_size, "fmuResourceLocation \"%.200s\" has a malformed escape (RFC 3986: %% and "
                         "two hex digits)", uri);
                return 0;
            }
            c = (char)(16 * a + b);
            p += 2;
            if (c == '\0') {
                snprintf(why, why_size, "fmuResourceLocation \"%.200s\" has an escaped NUL", uri);
                return 0;
            }
        }
        if (k + 1 >= size) {
            snprintf(why, why_size, "fmuResourceLocation \"%.200s...\" is longer than a path can be", uri);
            return 0;
        }
        out[k++] = c;
    }
    out[k] = '\0';
    return 1;
}

static int wanted(const Instance *in, fmi2Status status, const char *category) {
    if (status >= fmi2Error) return 1;
    if (!in->logging) return 0;
    if (!in->ncategories) return 1;
    for (size_t i = 0; i < in->ncategories; i++)
        if (category && !strcmp(in->categories[i], category)) return 1;
    return 0;
}

/* pythonfmu passes each message as the format with no arguments: it is forwarded verbatim (as "%s"). */
static void relay(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                  fmi2String message, ...) {
    Instance *in = ((Core *)env)->owner;
    if (!in || in->muted) return;
    if (status > in->worst && status <= fmi2Fatal) in->worst = status;
    if (in->host.logger && wanted(in, status, category))
        in->host.logger(in->host.componentEnvironment, name, status, category ? category : "logEvents", "%s",
                        message ? message : "");
}

/* pythonfmu delivers an instance's messages at the end of each call but not of fmi2Instantiate, and its
   fmi2FreeInstance destroys the logger before the instance, whose destructor then delivers what is left through
   the destroyed logger (a use after free that crashes once logging is on). An empty fmi2GetReal delivers them. */
static void flush(Instance *in) {
    in->worst = fmi2OK;
    if (p_fmi2GetReal) p_fmi2GetReal(in->real, NULL, 0, NULL);
}

void fmi2FreeInstance(fmi2Component c);

static void *host_alloc(size_t n, size_t size) { return calloc(n, size); }
static void host_free(void *p) { free(p); }

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String resources,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible, fmi2Boolean loggingOn) {
    char refused[1024] = "", folder[PATH_MAX], uri[PATH_MAX + 8];
    if (!name)
        snprintf(refused, sizeof refused, NMTF_MODEL ": fmi2Instantiate refused: instanceName is NULL");
    else if (!resources)
        snprintf(refused, sizeof refused, NMTF_MODEL ": fmi2Instantiate refused: fmuResourceLocation is NULL");
    else if (type != fmi2CoSimulation)
        snprintf(refused, sizeof refused, NMTF_MODEL ": fmi2Instantiate refused: this FMU is for co-simulation "
                 "only (fmi2CoSimulation), fmi2ModelExchange was requested");
    else if (!guid || strcmp(guid, NMTF_GUID) != 0)
        snprintf(refused, sizeof refused, NMTF_MODEL ": fmi2Instantiate refused: GUID %s is not this FMU's "
                 "(%s): the model description and the binary are not from one FMU", guid ? guid : "(null)",
                 NMTF_GUID);
    else {
        char why[900];
        if (!resource_folder(resources, folder, sizeof folder, why, sizeof why))
            snprintf(refused, sizeof refused, NMTF_MODEL ": fmi2Instantiate refused: %s", why);
        else {
            snprintf(uri, sizeof uri, "file://%s", folder);
            pthread_mutex_lock(&lock);
            if (!ready()) snprintf(refused, sizeof refused, "%s", failure);
            pthread_mutex_unlock(&lock);
        }
    }
    if (*refused) {
        if (functions && functions->logger)
            functions->logger(functions->componentEnvironment, name ? name : "", fmi2Error, "logStatusError", "%s",
                              refused);
        return NULL;
    }
    Instance *in = calloc(1, sizeof *in);
    if (!in) return NULL;
    if (functions) in->host = *functions;
    in->logging = loggingOn ? 1 : 0;
    in->name = strdup(name);
    int shown = visible ? 1 : 0;
    Core *core = take_kept(folder, name, shown);
    if (core && !reuse(in, core)) core = NULL;
    if (!core) {
        core = calloc(1, sizeof *core);
        if (core) {
            core->folder = strdup(folder);
            core->name = strdup(name);
        }
        if (core && core->folder && core->name) {
            core->ours.logger = relay; /* pythonfmu calls none of the host's functions but the logger */
            core->ours.allocateMemory = host_alloc;
            core->ours.freeMemory = host_free;
            core->ours.componentEnvironment = core;
            core->owner = in;
            core->visible = shown;
            core->real = p_fmi2Instantiate(name, type, guid, uri, &core->ours, visible, fmi2True);
        }
        if (!core || !core->real) {
            if (core) core_free(core); /* pythonfmu made no instance: its logger is gone with it */
            free(in->name);
            free(in);
            return NULL;
        }
        in->core = core;
        in->real = core->real;
    }
    enlist(in);
    flush(in);
    if (in->worst >= fmi2Error) { /* the FMU said it cannot run (its shipped code is not what was imported) */
        in->broken = 1;
        fmi2FreeInstance(in);
        return NULL;
    }
    if (*started_note && in->logging && in->host.logger)
        in->host.logger(in->host.componentEnvironment, name, fmi2OK, "logEvents", "%s", started_note);
    return in;
}

static fmi2Status mapped(Instance *in, fmi2Status status) {
    if (status == fmi2Fatal || in->worst == fmi2Fatal) in->broken = 1; /* pythonfmu raised: never kept */
    if (status < fmi2Error && in->worst >= fmi2Error) return fmi2Error;
    if (status == fmi2OK && in->worst == fmi2Warning) return fmi2Warning;
    return status;
}

#define CALL(f, ...) do { \
        Instance *in = (Instance *)c; \
        if (!in || !p_##f || !alive(in)) return fmi2Error; \
        in->worst = fmi2OK; \
        return mapped(in, p_##f(in->real, __VA_ARGS__)); \
    } while (0)
#define CALL0(f) do { \
        Instance *in = (Instance *)c; \
        if (!in || !p_##f || !alive(in)) return fmi2Error; \
        in->worst = fmi2OK; \
        return mapped(in, p_##f(in->real)); \
    } while (0)

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cats[]) {
    Instance *in = (Instance *)c;
    if (!in || !alive(in)) return fmi2Error;
    for (size_t i = 0; i < in->ncategories; i++) free(in->categories[i]);
    free(in->categories);
    in->categories = NULL;
    in->ncategories = 0;
    in->logging = on ? 1 : 0;
    if (on && n && cats) {
        in->categories = calloc(n, sizeof *in->categories);
        for (size_t i = 0; in->categories && i < n; i++)
            if (cats[i]) in->categories[in->ncategories++] = strdup(cats[i]);
    }
    return fmi2OK;
}

void fmi2FreeInstance(fmi2Component c) {
    Instance *in = (Instance *)c;
    if (!in || !delist(in)) return; /* NULL, freed already, or never ours */
    flush(in);
    if (in->worst == fmi2Fatal) in->broken = 1;
    keep_or_free(in->core, !in->broken);
    for (size_t i = 0; i < in->ncategories; i++) free(in->categories[i]);
    free(in->categories);
    free(in->name);
    free(in);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDefined, fmi2Real tol, fmi2Real start,
                               fmi2Boolean stopDefined, fmi2Real stop) {
    CALL(fmi2SetupExperiment, tolDefined, tol, start, stopDefined, stop); }
fmi2Status fmi2EnterInitializationMode(fmi2Component c) { CALL0(fmi2EnterInitializationMode); }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) { CALL0(fmi2ExitInitializationMode); }
fmi2Status fmi2Terminate(fmi2Component c) { CALL0(fmi2Terminate); }
fmi2Status fmi2Reset(fmi2Component c) { CALL0(fmi2Reset); }
fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    CALL(fmi2GetReal, vr, n, v); }
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]) {
    CALL(fmi2GetInteger, vr, n, v); }
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]) {
    CALL(fmi2GetBoolean, vr, n, v); }
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]) {
    CALL(fmi2GetString, vr, n, v); }
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]) {
    CALL(fmi2SetReal, vr, n, v); }
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]) {
    CALL(fmi2SetInteger, vr, n, v); }
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]) {
    CALL(fmi2SetBoolean, vr, n, v); }
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]) {
    CALL(fmi2SetString, vr, n, v); }
/* A state argument that is not a live state of this FMU: logged (naming the call) and refused. */
static fmi2Status unknown_state(Instance *in, const char *call) {
    if (in->host.logger)
        in->host.logger(in->host.componentEnvironment, in->name ? in->name : "", fmi2Error, "logStatusError",
                        NMTF_MODEL ": %s refused: the FMU state is not one this FMU handed out, or it was freed "
                        "already (fmi2FreeFMUstate)", call);
    return fmi2Error;
}

#define CALL_STATE(f, s, ...) do { \
        Instance *in = (Instance *)c; \
        if (!in || !p_##f || !alive(in)) return fmi2Error; \
        if (!known_state(s)) return unknown_state(in, #f); \
        in->worst = fmi2OK; \
        return mapped(in, p_##f(in->real, __VA_ARGS__)); \
    } while (0)

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) {
    Instance *in = (Instance *)c;
    if (!in || !p_fmi2GetFMUstate || !alive(in) || !s) return fmi2Error;
    in->worst = fmi2OK;
    fmi2Status status = mapped(in, p_fmi2GetFMUstate(in->real, s));
    if (status <= fmi2Warning) enlist_state(*s);
    return status;
}
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { CALL_STATE(fmi2SetFMUstate, s, s); }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) {
    Instance *in = (Instance *)c;
    if (!in || !p_fmi2FreeFMUstate || !alive(in)) return fmi2Error;
    if (!s || !*s) return fmi2OK; /* FMI 2.0: freeing NULL does nothing */
    if (!delist_state(*s)) return unknown_state(in, "fmi2FreeFMUstate");
    in->worst = fmi2OK;
    fmi2Status status = mapped(in, p_fmi2FreeFMUstate(in->real, s));
    *s = NULL;
    return status;
}
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *size) {
    CALL_STATE(fmi2SerializedFMUstateSize, s, s, size); }
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte bytes[], size_t size) {
    CALL_STATE(fmi2SerializeFMUstate, s, s, bytes, size); }
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[], size_t size, fmi2FMUstate *s) {
    Instance *in = (Instance *)c;
    if (!in || !p_fmi2DeSerializeFMUstate || !alive(in) || !s) return fmi2Error;
    in->worst = fmi2OK;
    fmi2Status status = mapped(in, p_fmi2DeSerializeFMUstate(in->real, bytes, size, s));
    if (status <= fmi2Warning) enlist_state(*s);
    return status;
}
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real dv[],
                                        fmi2Real dz[]) {
    CALL(fmi2GetDirectionalDerivative, u, nu, z, nz, dv, dz); }
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real v[]) {
    CALL(fmi2SetRealInputDerivatives, vr, n, order, v); }
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer order[], fmi2Real v[]) {
    CALL(fmi2GetRealOutputDerivatives, vr, n, order, v); }
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean discard) {
    Instance *in = (Instance *)c;
    if (!in || !p_fmi2DoStep || !alive(in)) return fmi2Error;
    in->worst = fmi2OK;
    fmi2Status status = p_fmi2DoStep(in->real, t, h, discard);
    if (status == fmi2OK || status == fmi2Discard) in->stepped = 1;
    if (status == fmi2Discard) in->discarded = 1;
    return mapped(in, status);
}
fmi2Status fmi2CancelStep(fmi2Component c) { CALL0(fmi2CancelStep); }
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v) { CALL(fmi2GetStatus, k, v); }
/* A kept pythonfmu instance still holds its earlier run's last successful time and terminated flag: this
   instance's are answered here (as pythonfmu answers for a new one). */
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v) {
    Instance *in = (Instance *)c;
    if (in && v && k == fmi2LastSuccessfulTime && alive(in) && in->reused && !in->stepped) {
        *v = NAN;
        return fmi2OK;
    }
    CALL(fmi2GetRealStatus, k, v); }
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v) {
    CALL(fmi2GetIntegerStatus, k, v); }
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v) {
    Instance *in = (Instance *)c;
    if (in && v && k == fmi2Terminated && alive(in) && in->reused) {
        *v = in->discarded ? fmi2True : fmi2False;
        return fmi2OK;
    }
    CALL(fmi2GetBooleanStatus, k, v); }
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v) {
    CALL(fmi2GetStringStatus, k, v); }
