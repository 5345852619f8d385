/* FMI 2.0 co-simulation binary of the gearbox FMUs: a native layer that runs a pythonfmu slave
 * class (the FMU's resources/) in an embedded CPython interpreter.
 *
 * The library has no link-time dependency on Python. At the first fmi2Instantiate it finds an
 * interpreter (see docs/fmu.md, "What a host machine needs"):
 *   - the host process already has Python (a Python host such as fmpy or libcosimpy): its
 *     interpreter is used, with the GIL taken around every call;
 *   - otherwise libpython is loaded with dlopen(RTLD_GLOBAL) from the path recorded at build time
 *     in resources/gearbox_fmi2.cfg (or $GEARBOX_FMU_LIBPYTHON) and initialised, isolated from
 *     the environment, with the build environment's sys.path (or $GEARBOX_FMU_PYTHONPATH).
 * Every Python C-API function is resolved with dlsym into a table; this file is compiled against
 * the building interpreter's headers only for types and PyConfig, and the runtime version must
 * match the recorded one (checked before any use).
 *
 * All FMI semantics (state machine, value-reference checks, statuses, state serialisation with
 * version and checksum) live in the Python bridge, resources/gearbox_fmi2_bridge.py; this layer
 * converts arguments, takes the GIL, turns any Python exception into fmi2Error with a message
 * through the FMI logger, and forwards the bridge's queued log messages.
 *
 * Finalisation: an interpreter this library started is never finalised. numpy and other
 * extension modules cannot be initialised twice in one process, and a finalisation from a library
 * destructor at process exit would run after the destructors of those modules' libraries. Each
 * instance releases its Python objects in fmi2FreeInstance; the library holds no C++ statics and
 * no unique symbols, so dlclose unloads it and process exit runs no code of it.
 */
#define _GNU_SOURCE
#include <Python.h>

#include <dlfcn.h>
#include <limits.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#define CONFIG_FILE "gearbox_fmi2.cfg"
#define MESSAGES_PENDING 0x100
#define MAX_PATHS 256
#define ERRLEN 4096

/* ---------------------------------------------------------------------------------------------
 * The Python C-API, resolved at run time
 * ------------------------------------------------------------------------------------------- */
#define PY_FUNCTIONS(X) \
    X(Py_IsInitialized) X(Py_GetVersion) X(Py_InitializeFromConfig) X(PyConfig_InitIsolatedConfig) \
    X(PyConfig_Clear) X(PyConfig_SetBytesString) X(PyWideStringList_Append) \
    X(Py_DecodeLocale) X(PyMem_RawFree) X(PyStatus_Exception) X(PyEval_SaveThread) \
    X(PyGILState_Ensure) X(PyGILState_Release) X(Py_IncRef) X(Py_DecRef) \
    X(PyRun_StringFlags) X(PyDict_New) X(PyDict_GetItemString) \
    X(PyObject_GetAttrString) X(PyObject_CallFunctionObjArgs) \
    X(PyObject_CallMethod) X(PyUnicode_FromString) X(PyUnicode_DecodeFSDefault) \
    X(PyUnicode_AsUTF8) X(PyFloat_FromDouble) X(PyFloat_AsDouble) X(PyLong_FromLong) \
    X(PyLong_FromUnsignedLong) X(PyLong_AsLong) X(PyList_New) X(PyList_SetItem) \
    X(PyList_GetItem) X(PyList_Size) X(PyTuple_GetItem) X(PyBytes_FromStringAndSize) \
    X(PyBytes_AsStringAndSize) X(PyErr_Occurred) X(PyErr_Fetch) X(PyErr_NormalizeException) \
    X(PyErr_Clear) X(PyObject_Str) X(PyBool_FromLong) X(PyLong_AsVoidPtr)

static struct {
#define DECLARE(name) __typeof__(&name) name;
    PY_FUNCTIONS(DECLARE)
#undef DECLARE
} py;

static pthread_mutex_t g_lock = PTHREAD_MUTEX_INITIALIZER;
static int g_ready = 0;              /* py resolved, interpreter running, bootstrap loaded */
static PyObject *g_instantiate = NULL;  /* bootstrap's instantiate() */
static PyObject *g_describe = NULL;     /* bootstrap's describe(exc) -> str */

/* The bootstrap: loads the bridge module from the resources by file (under a name derived from
 * its content, as all FMUs of a process share sys.modules) and creates the bridge instance. */
static const char *BOOTSTRAP =
    "import sys\n"
    "def describe(exc):\n"
    "    import traceback\n"
    "    return ''.join(traceback.format_exception(exc)).strip()\n"
    "def _missing(exc):\n"
    "    return ('the FMU cannot import %r with the Python at %s (version %s); sys.path = %r. '\n"
    "            'Install it into that environment, or set GEARBOX_FMU_PYTHONPATH to the '\n"
    "            'search path that has it (see docs/fmu.md)' % (exc.name, sys.executable,\n"
    "            sys.version.split()[0], sys.path))\n"
    "def instantiate(resources, bridge, module, cls, name, guid, logging_on, visible):\n"
    "    try:\n"
    "        import hashlib, importlib.util\n"
    "        if resources not in sys.path:\n"
    "            sys.path.insert(0, resources)\n"
    "        with open(bridge, 'rb') as f:\n"
    "            key = 'gearbox_fmi2_bridge_' + hashlib.sha1(f.read()).hexdigest()[:16]\n"
    "        m = sys.modules.get(key)\n"
    "        if m is None:\n"
    "            spec = importlib.util.spec_from_file_location(key, bridge)\n"
    "            m = importlib.util.module_from_spec(spec)\n"
    "            sys.modules[key] = m\n"
    "            try:\n"
    "                spec.loader.exec_module(m)\n"
    "            except BaseException:\n"
    "                del sys.modules[key]\n"
    "                raise\n"
    "        return m.Instance(resources, module, cls, name, guid, bool(logging_on),\n"
    "                          bool(visible)), ''\n"
    "    except ModuleNotFoundError as exc:\n"
    "        return None, _missing(exc)\n"
    "    except BaseException as exc:\n"
    "        return None, 'the FMU slave could not be created: ' + describe(exc)\n";

/* ---------------------------------------------------------------------------------------------
 * Instances
 * ------------------------------------------------------------------------------------------- */
/* The step lane (gearbox/fmi/native_step.py, gearbox/transient/step_lane.py): a header the
 * bridge owns for the instance's life. While armed, doStep and the getReal/setReal of outputs
 * and inputs are served by the lane's C functions without Python; each returns 0 when it served
 * the call and 1 (nothing changed) when Python must. Before any call into Python the lane is
 * disarmed and, when it served anything since it was armed (dirty), the bridge takes its state
 * (lane_sync); the slave arms it again after a step it took itself. */
#define LANE_VERSION 1
typedef struct {
    int64_t version, armed, dirty;
    double stop;             /* stopTime of fmi2SetupExperiment, +inf when not defined */
    void *data;
    long (*step)(void *data, double t, double h);
    long (*get)(void *data, const fmi2ValueReference *vr, size_t n, double *value);
    long (*set)(void *data, const fmi2ValueReference *vr, size_t n, const double *value);
} Lane;

typedef struct {
    char *name;
    fmi2CallbackFunctions cb;
    PyObject *bridge;
    Lane *lane;              /* the bridge's lane header, or NULL (a slave without one) */
    PyObject *m_get_real, *m_set_real, *m_do_step;   /* bound methods of the per-step calls */
    char **strings;          /* storage behind the last fmi2GetString */
    size_t n_strings;
    /* the value-reference lists of the last fmi2GetReal and fmi2SetReal, reused while the host
     * passes the same references (the usual case: the same outputs and inputs every step);
     * the bridge never changes them */
    fmi2ValueReference *get_vr, *set_vr;
    size_t n_get_vr, n_set_vr;
    PyObject *get_list, *set_list;
} Component;

typedef struct {
    PyObject *state;         /* the bridge's state object */
    char *bytes;             /* its serialisation, once asked for */
    size_t size;
} State;

/* FMI loggers take a printf format: pass the message with every '%' doubled. */
static void emit(fmi2CallbackLogger logger, fmi2ComponentEnvironment env, const char *instance,
                 fmi2Status status, const char *category, const char *message)
{
    size_t n = strlen(message), extra = 0;
    for (size_t i = 0; i < n; ++i) extra += message[i] == '%';
    if (logger == NULL) {
        if (status >= fmi2Error) fprintf(stderr, "%s: %s\n", instance ? instance : "gearbox", message);
        return;
    }
    char *text = malloc(n + extra + 1);
    if (text == NULL) return;
    char *p = text;
    for (size_t i = 0; i < n; ++i) {
        *p++ = message[i];
        if (message[i] == '%') *p++ = '%';
    }
    *p = 0;
    logger(env, instance ? instance : "", status, category ? category : "logAll", text);
    free(text);
}

static void log_c(Component *c, fmi2Status status, const char *fmt, ...)
{
    char text[ERRLEN];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(text, sizeof text, fmt, ap);
    va_end(ap);
    emit(c->cb.logger, c->cb.componentEnvironment, c->name, status,
         status >= fmi2Error ? "logStatusError" : "logAll", text);
}

/* Log the current Python exception (cleared) and return fmi2Error. */
static fmi2Status python_error(Component *c, const char *call)
{
    PyObject *type = NULL, *value = NULL, *tb = NULL;
    py.PyErr_Fetch(&type, &value, &tb);
    py.PyErr_NormalizeException(&type, &value, &tb);
    const char *text = "unknown error";
    PyObject *described = NULL;
    if (value != NULL && g_describe != NULL) {
        described = py.PyObject_CallFunctionObjArgs(g_describe, value, NULL);
        if (described != NULL) text = py.PyUnicode_AsUTF8(described);
        if (text == NULL) text = "unprintable error";
        py.PyErr_Clear();
    }
    log_c(c, fmi2Error, "%s: internal error: %s", call, text);
    if (described) py.Py_DecRef(described);
    if (type) py.Py_DecRef(type);
    if (value) py.Py_DecRef(value);
    if (tb) py.Py_DecRef(tb);
    return fmi2Error;
}

/* Forward the bridge's queued messages: a list of (status, category, message). */
static void drain(Component *c)
{
    PyObject *list = py.PyObject_CallMethod(c->bridge, "drain", NULL);
    if (list == NULL) {
        python_error(c, "log");
        return;
    }
    Py_ssize_t n = py.PyList_Size(list);
    for (Py_ssize_t i = 0; i < n; ++i) {
        PyObject *item = py.PyList_GetItem(list, i);
        long status = py.PyLong_AsLong(py.PyTuple_GetItem(item, 0));
        const char *category = py.PyUnicode_AsUTF8(py.PyTuple_GetItem(item, 1));
        const char *message = py.PyUnicode_AsUTF8(py.PyTuple_GetItem(item, 2));
        if (py.PyErr_Occurred()) {
            py.PyErr_Clear();
            continue;
        }
        emit(c->cb.logger, c->cb.componentEnvironment, c->name, (fmi2Status)status, category,
             message);
    }
    py.Py_DecRef(list);
}

/* Status from an int result of the bridge (new reference, consumed). */
static fmi2Status status_of(Component *c, PyObject *result, const char *call)
{
    if (result == NULL) return python_error(c, call);
    long s = py.PyLong_AsLong(result);
    py.Py_DecRef(result);
    if (s == -1 && py.PyErr_Occurred()) return python_error(c, call);
    if (s & MESSAGES_PENDING) drain(c);
    return (fmi2Status)(s & 0xff);
}

/* [status, values...] result: status, with the list left in *out (new reference) on success. */
static fmi2Status list_status(Component *c, PyObject *result, const char *call)
{
    if (result == NULL) return python_error(c, call);
    long s = py.PyLong_AsLong(py.PyList_GetItem(result, 0));
    if (s == -1 && py.PyErr_Occurred()) {
        py.Py_DecRef(result);
        return python_error(c, call);
    }
    if (s & MESSAGES_PENDING) drain(c);
    return (fmi2Status)(s & 0xff);
}

#define CHECK_C(c, call)                                                                     \
    do {                                                                                    \
        if ((c) == NULL) return fmi2Error;                                                  \
    } while (0)

#define ENTER PyGILState_STATE gil__ = py.PyGILState_Ensure()
#define LEAVE py.PyGILState_Release(gil__)

/* Before a call into Python (the GIL held): the lane stops serving, Python takes its state. */
static void lane_yield(Component *c)
{
    Lane *L = c->lane;
    if (L == NULL)
        return;
    L->armed = 0;
    if (L->dirty)
        status_of(c, py.PyObject_CallMethod(c->bridge, "lane_sync", NULL), "fmi2DoStep");
}

/* Every call into Python of an instance: the GIL, then the lane yields. */
#define ENTER_C ENTER; lane_yield(c)

static PyObject *vr_list(const fmi2ValueReference vr[], size_t n);

/* A list of the value references (new reference), reused from *cached when they are the same. */
static PyObject *cached_vr_list(const fmi2ValueReference vr[], size_t n, fmi2ValueReference **keep,
                                size_t *n_keep, PyObject **cached)
{
    if (*cached != NULL && *n_keep == n && (n == 0 || memcmp(*keep, vr, n * sizeof *vr) == 0)) {
        py.Py_IncRef(*cached);
        return *cached;
    }
    PyObject *list = vr_list(vr, n);
    if (list == NULL) return NULL;
    fmi2ValueReference *copy = malloc(n ? n * sizeof *vr : 1);
    if (copy != NULL) {
        if (n) memcpy(copy, vr, n * sizeof *vr);
        if (*cached) py.Py_DecRef(*cached);
        free(*keep);
        *keep = copy;
        *n_keep = n;
        *cached = list;
        py.Py_IncRef(list);
    }
    return list;
}

static PyObject *vr_list(const fmi2ValueReference vr[], size_t n)
{
    PyObject *list = py.PyList_New((Py_ssize_t)n);
    if (list == NULL) return NULL;
    for (size_t i = 0; i < n; ++i) {
        PyObject *item = py.PyLong_FromUnsignedLong(vr[i]);
        if (item == NULL) {
            py.Py_DecRef(list);
            return NULL;
        }
        py.PyList_SetItem(list, (Py_ssize_t)i, item);
    }
    return list;
}

/* ---------------------------------------------------------------------------------------------
 * Finding and starting Python
 * ------------------------------------------------------------------------------------------- */
typedef struct {
    char python_version[32], libpython[PATH_MAX], executable[PATH_MAX], guid[128];
    char module[256], cls[256], bridge[256];
    char *paths[MAX_PATHS];
    int n_paths;
} Config;

static void config_clear(Config *cfg)
{
    for (int i = 0; i < cfg->n_paths; ++i) free(cfg->paths[i]);
    cfg->n_paths = 0;
}

static int read_config(const char *resources, Config *cfg, char *err)
{
    char file[PATH_MAX + 64];
    snprintf(file, sizeof file, "%s/%s", resources, CONFIG_FILE);
    FILE *f = fopen(file, "r");
    memset(cfg, 0, sizeof *cfg);
    if (f == NULL) {
        snprintf(err, ERRLEN, "cannot read %s: the resource location does not point into a "
                 "gearbox FMU's resources folder", file);
        return 0;
    }
    char line[PATH_MAX + 64];
    while (fgets(line, sizeof line, f)) {
        line[strcspn(line, "\r\n")] = 0;
        char *eq = strchr(line, '=');
        if (line[0] == '#' || eq == NULL) continue;
        *eq = 0;
        const char *key = line, *value = eq + 1;
#define FIELD(name) if (strcmp(key, #name) == 0) snprintf(cfg->name, sizeof cfg->name, "%s", value);
        FIELD(python_version) FIELD(libpython) FIELD(executable) FIELD(guid)
        FIELD(module) FIELD(bridge)
#undef FIELD
        if (strcmp(key, "class") == 0) snprintf(cfg->cls, sizeof cfg->cls, "%s", value);
        if (strcmp(key, "path") == 0 && cfg->n_paths < MAX_PATHS) cfg->paths[cfg->n_paths++] = strdup(value);
    }
    fclose(f);
    if (!cfg->python_version[0] || !cfg->module[0] || !cfg->cls[0] || !cfg->bridge[0]) {
        snprintf(err, ERRLEN, "%s is incomplete (python_version, module, class and bridge are "
                 "required); rebuild the FMU", file);
        config_clear(cfg);
        return 0;
    }
    return 1;
}

static int resolve(void *handle, char *err, const char *where)
{
#define RESOLVE(name)                                                                     \
    *(void **)&py.name = dlsym(handle, #name);                                            \
    if (py.name == NULL) {                                                                \
        snprintf(err, ERRLEN, "the Python library %s has no symbol %s", where, #name);    \
        return 0;                                                                         \
    }
    PY_FUNCTIONS(RESOLVE)
#undef RESOLVE
    return 1;
}

static int version_matches(const Config *cfg, char *err, const char *where)
{
    const char *v = py.Py_GetVersion();
    size_t n = strlen(cfg->python_version);
    if (strncmp(v, cfg->python_version, n) != 0 || (v[n] != '.' && v[n] != ' ' && v[n] != 0)) {
        char got[32];
        snprintf(got, sizeof got, "%.*s", (int)strcspn(v, " "), v);
        snprintf(err, ERRLEN, "%s is Python %s, but this FMU was built for Python %s; run the "
                 "host with Python %s or rebuild the FMU (python build_fmu.py) with the Python "
                 "the host uses", where, got, cfg->python_version, cfg->python_version);
        return 0;
    }
    return 1;
}

static int start_interpreter(const Config *cfg, char *err)
{
    const char *override = getenv("GEARBOX_FMU_PYTHONPATH");
    PyConfig config;
    py.PyConfig_InitIsolatedConfig(&config);
    config.install_signal_handlers = 0;   /* the host owns its signals */
    config.parse_argv = 0;
    config.site_import = 0;               /* sys.path is exactly the recorded one */
    config.user_site_directory = 0;
    PyStatus status;
    if (cfg->executable[0]) {
        status = py.PyConfig_SetBytesString(&config, &config.program_name, cfg->executable);
        if (py.PyStatus_Exception(status)) goto fail;
        status = py.PyConfig_SetBytesString(&config, &config.executable, cfg->executable);
        if (py.PyStatus_Exception(status)) goto fail;
    }
    config.module_search_paths_set = 1;
    if (override != NULL && override[0]) {
        char *copy = strdup(override), *save = NULL;
        for (char *p = strtok_r(copy, ":", &save); p; p = strtok_r(NULL, ":", &save)) {
            wchar_t *w = py.Py_DecodeLocale(p, NULL);
            if (w == NULL) continue;
            status = py.PyWideStringList_Append(&config.module_search_paths, w);
            py.PyMem_RawFree(w);
            if (py.PyStatus_Exception(status)) {
                free(copy);
                goto fail;
            }
        }
        free(copy);
    } else {
        for (int i = 0; i < cfg->n_paths; ++i) {
            wchar_t *w = py.Py_DecodeLocale(cfg->paths[i], NULL);
            if (w == NULL) continue;
            status = py.PyWideStringList_Append(&config.module_search_paths, w);
            py.PyMem_RawFree(w);
            if (py.PyStatus_Exception(status)) goto fail;
        }
    }
    status = py.Py_InitializeFromConfig(&config);
    if (py.PyStatus_Exception(status)) goto fail;
    py.PyConfig_Clear(&config);
    py.PyEval_SaveThread();   /* release the GIL; every FMI call takes it */
    return 1;
fail:
    snprintf(err, ERRLEN, "starting the embedded Python failed: %s%s%s (search path: %s); set "
             "GEARBOX_FMU_PYTHONPATH to the Python %s standard library and site-packages, or "
             "rebuild the FMU",
             status.func ? status.func : "", status.func ? ": " : "",
             status.err_msg ? status.err_msg : "unknown error",
             override && override[0] ? "$GEARBOX_FMU_PYTHONPATH" : "recorded at build time",
             cfg->python_version);
    py.PyConfig_Clear(&config);
    return 0;
}

/* Called with g_lock held. */
static int ensure_python(const Config *cfg, char *err)
{
    if (g_ready) return 1;
    void *self = dlopen(NULL, RTLD_NOW);
    int in_process = self != NULL && dlsym(self, "Py_IsInitialized") != NULL;
    void *handle = self;
    const char *where = "in this process";
    char lib[PATH_MAX];
    if (!in_process) {
        const char *env = getenv("GEARBOX_FMU_LIBPYTHON");
        snprintf(lib, sizeof lib, "%s", env && env[0] ? env : cfg->libpython);
        if (!lib[0]) {
            snprintf(err, ERRLEN, "this FMU was built with a Python that has no shared libpython "
                     "(it needs libpython%s.so); set GEARBOX_FMU_LIBPYTHON to one, or rebuild "
                     "the FMU with a Python built with --enable-shared", cfg->python_version);
            return 0;
        }
        handle = dlopen(lib, RTLD_NOW | RTLD_GLOBAL);
        if (handle == NULL) {
            snprintf(err, ERRLEN, "cannot load the Python %s library %s (%s): install Python %s "
                     "with its shared library there, or set GEARBOX_FMU_LIBPYTHON to the path of "
                     "libpython%s.so.1.0", cfg->python_version, lib, dlerror(),
                     cfg->python_version, cfg->python_version);
            return 0;
        }
        where = lib;
    }
    if (!resolve(handle, err, where)) return 0;
    if (!version_matches(cfg, err, in_process ? "the Python in this process" : where)) return 0;
    if (!py.Py_IsInitialized() && !start_interpreter(cfg, err)) return 0;
    PyGILState_STATE gil = py.PyGILState_Ensure();
    PyObject *globals = py.PyDict_New();
    PyObject *done = globals ? py.PyRun_StringFlags(BOOTSTRAP, Py_file_input, globals, globals, NULL) : NULL;
    if (done != NULL) {
        g_instantiate = py.PyDict_GetItemString(globals, "instantiate");
        g_describe = py.PyDict_GetItemString(globals, "describe");
        py.Py_IncRef(g_instantiate);
        py.Py_IncRef(g_describe);
        py.Py_DecRef(done);
        /* globals stays alive: the bootstrap's functions refer to it */
    } else {
        py.PyErr_Clear();
        snprintf(err, ERRLEN, "the embedded Python cannot run its bootstrap (is the standard "
                 "library on its search path?)");
    }
    py.PyGILState_Release(gil);
    if (done == NULL) return 0;
    g_ready = 1;
    return 1;
}

/* "file:///a%20b/c", "file:/a/c", "file://localhost/a/c" or a plain path -> decoded path. */
static int uri_to_path(const char *uri, char *out, size_t size)
{
    const char *p = uri;
    size_t scheme = strspn(p, "abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789+.-");
    if (scheme > 1 && p[scheme] == ':' && strncmp(p, "file:", 5) != 0) return 0;  /* http: ... */
    if (strncmp(p, "file:", 5) == 0) {
        p += 5;
        if (strncmp(p, "//", 2) == 0) {
            p += 2;
            const char *slash = strchr(p, '/');
            if (slash == NULL) return 0;
            if (slash != p && strncmp(p, "localhost", (size_t)(slash - p)) != 0) return 0;
            p = slash;
        }
    }
    size_t n = 0;
    for (; *p && n + 1 < size; ++p) {
        if (p[0] == '%' && p[1] && p[2]) {
            char hex[3] = {p[1], p[2], 0};
            char *end = NULL;
            long v = strtol(hex, &end, 16);
            if (end == hex + 2) {
                out[n++] = (char)v;
                p += 2;
                continue;
            }
        }
        out[n++] = *p;
    }
    out[n] = 0;
    while (n > 1 && out[n - 1] == '/') out[--n] = 0;
    return n > 0;
}

/* <fmu>/binaries/linux64/X.so -> <fmu>/resources, for hosts that pass no resource location. */
static int resources_from_library(char *out, size_t size)
{
    Dl_info info;
    if (!dladdr((void *)&resources_from_library, &info) || info.dli_fname == NULL) return 0;
    char *real = realpath(info.dli_fname, NULL);
    if (real == NULL) return 0;
    for (int k = 0; k < 3; ++k) {
        char *slash = strrchr(real, '/');
        if (slash == NULL) {
            free(real);
            return 0;
        }
        *slash = 0;
    }
    snprintf(out, size, "%s/resources", real);
    free(real);
    return 1;
}

static void component_free(Component *c)
{
    if (c == NULL) return;
    free(c->get_vr);
    free(c->set_vr);
    for (size_t i = 0; i < c->n_strings; ++i) free(c->strings[i]);
    free(c->strings);
    free(c->name);
    free(c);
}

/* ---------------------------------------------------------------------------------------------
 * FMI 2.0: common functions
 * ------------------------------------------------------------------------------------------- */
const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn)
{
    fmi2CallbackLogger logger = functions ? functions->logger : NULL;
    fmi2ComponentEnvironment env = functions ? functions->componentEnvironment : NULL;
    const char *name = instanceName ? instanceName : "";
    char err[ERRLEN] = "";
    char resources[PATH_MAX];
    if (instanceName == NULL || instanceName[0] == 0) {
        emit(logger, env, name, fmi2Error, "logStatusError",
             "fmi2Instantiate: the instance name must be a non-empty string");
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        emit(logger, env, name, fmi2Error, "logStatusError",
             "fmi2Instantiate: this FMU implements co-simulation only (fmuType must be "
             "fmi2CoSimulation)");
        return NULL;
    }
    if (fmuResourceLocation && fmuResourceLocation[0]) {
        if (!uri_to_path(fmuResourceLocation, resources, sizeof resources)) {
            snprintf(err, sizeof err, "fmi2Instantiate: cannot read the resource location %s "
                     "(expected a file: URI or a path)", fmuResourceLocation);
            emit(logger, env, name, fmi2Error, "logStatusError", err);
            return NULL;
        }
    } else if (!resources_from_library(resources, sizeof resources)) {
        emit(logger, env, name, fmi2Error, "logStatusError",
             "fmi2Instantiate: no resource location given and the FMU's folder is unknown");
        return NULL;
    }
    Config cfg;
    if (!read_config(resources, &cfg, err)) {
        char text[ERRLEN + 32];
        snprintf(text, sizeof text, "fmi2Instantiate: %s", err);
        emit(logger, env, name, fmi2Error, "logStatusError", text);
        return NULL;
    }
    if (fmuGUID == NULL || (cfg.guid[0] && strcmp(fmuGUID, cfg.guid) != 0)) {
        snprintf(err, sizeof err, "fmi2Instantiate: GUID %s does not match this FMU's %s",
                 fmuGUID ? fmuGUID : "(null)", cfg.guid);
        emit(logger, env, name, fmi2Error, "logStatusError", err);
        config_clear(&cfg);
        return NULL;
    }
    pthread_mutex_lock(&g_lock);
    int ok = ensure_python(&cfg, err);
    pthread_mutex_unlock(&g_lock);
    if (!ok) {
        char text[ERRLEN + 32];
        snprintf(text, sizeof text, "fmi2Instantiate: %s", err);
        emit(logger, env, name, fmi2Error, "logStatusError", text);
        config_clear(&cfg);
        return NULL;
    }
    Component *c = calloc(1, sizeof *c);
    if (c == NULL || (c->name = strdup(name)) == NULL) {
        free(c);
        config_clear(&cfg);
        return NULL;
    }
    if (functions) c->cb = *functions;
    char bridge[PATH_MAX + 300];
    snprintf(bridge, sizeof bridge, "%s/%s", resources, cfg.bridge);
    ENTER;
    PyObject *args[8] = {py.PyUnicode_DecodeFSDefault(resources),
                         py.PyUnicode_DecodeFSDefault(bridge),
                         py.PyUnicode_FromString(cfg.module), py.PyUnicode_FromString(cfg.cls),
                         py.PyUnicode_FromString(name),
                         py.PyUnicode_FromString(fmuGUID),
                         py.PyBool_FromLong(loggingOn), py.PyBool_FromLong(visible)};
    PyObject *result = NULL;
    int complete = 1;
    for (int i = 0; i < 8; ++i) complete &= args[i] != NULL;
    if (complete)
        result = py.PyObject_CallFunctionObjArgs(g_instantiate, args[0], args[1], args[2],
                                                 args[3], args[4], args[5], args[6], args[7],
                                                 NULL);
    for (int i = 0; i < 8; ++i)
        if (args[i]) py.Py_DecRef(args[i]);
    PyObject *bridge_obj = result ? py.PyTuple_GetItem(result, 0) : NULL;
    PyObject *message = result ? py.PyTuple_GetItem(result, 1) : NULL;
    if (result == NULL || bridge_obj == NULL || message == NULL) {
        python_error(c, "fmi2Instantiate");
    } else if (py.PyUnicode_AsUTF8(message)[0]) {
        log_c(c, fmi2Error, "fmi2Instantiate: %s", py.PyUnicode_AsUTF8(message));
    } else {
        c->bridge = bridge_obj;
        py.Py_IncRef(bridge_obj);
        c->m_get_real = py.PyObject_GetAttrString(bridge_obj, "get_real");
        c->m_set_real = py.PyObject_GetAttrString(bridge_obj, "set_real");
        c->m_do_step = py.PyObject_GetAttrString(bridge_obj, "do_step");
        if (!c->m_get_real || !c->m_set_real || !c->m_do_step) {
            python_error(c, "fmi2Instantiate");
        } else {
            PyObject *s = py.PyObject_CallMethod(bridge_obj, "pending", NULL);
            status_of(c, s, "fmi2Instantiate");
            /* the lane header, when the bridge has one of this layout (else: Python only) */
            PyObject *lane = py.PyObject_CallMethod(bridge_obj, "lane_header", NULL);
            Lane *L = lane ? py.PyLong_AsVoidPtr(lane) : NULL;
            if (lane) py.Py_DecRef(lane);
            if (py.PyErr_Occurred()) {
                py.PyErr_Clear();
                L = NULL;
            }
            c->lane = L != NULL && L->version == LANE_VERSION ? L : NULL;
        }
    }
    if (py.PyErr_Occurred()) py.PyErr_Clear();
    if (result) py.Py_DecRef(result);
    int failed = c->bridge == NULL || !c->m_get_real || !c->m_set_real || !c->m_do_step;
    if (failed) {
        if (c->m_get_real) py.Py_DecRef(c->m_get_real);
        if (c->m_set_real) py.Py_DecRef(c->m_set_real);
        if (c->m_do_step) py.Py_DecRef(c->m_do_step);
        if (c->bridge) py.Py_DecRef(c->bridge);
    }
    LEAVE;
    config_clear(&cfg);
    if (failed) {
        component_free(c);
        return NULL;
    }
    return c;
}

void fmi2FreeInstance(fmi2Component component)
{
    Component *c = component;
    if (c == NULL) return;
    ENTER_C;                 /* the lane's last points reach the slave (and its log) */
    c->lane = NULL;          /* the bridge's memory: gone with it */
    status_of(c, py.PyObject_CallMethod(c->bridge, "free", NULL), "fmi2FreeInstance");
    py.Py_DecRef(c->m_get_real);
    py.Py_DecRef(c->m_set_real);
    py.Py_DecRef(c->m_do_step);
    if (c->get_list) py.Py_DecRef(c->get_list);
    if (c->set_list) py.Py_DecRef(c->set_list);
    py.Py_DecRef(c->bridge);
    LEAVE;
    component_free(c);
}

fmi2Status fmi2SetDebugLogging(fmi2Component component, fmi2Boolean loggingOn, size_t n,
                               const fmi2String categories[])
{
    Component *c = component;
    CHECK_C(c, "fmi2SetDebugLogging");
    (void)n;
    (void)categories;
    ENTER_C;
    fmi2Status s = status_of(c, py.PyObject_CallMethod(c->bridge, "set_debug_logging", "i",
                                                       (int)loggingOn), "fmi2SetDebugLogging");
    LEAVE;
    return s;
}

fmi2Status fmi2SetupExperiment(fmi2Component component, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime, fmi2Boolean stopTimeDefined,
                               fmi2Real stopTime)
{
    Component *c = component;
    CHECK_C(c, "fmi2SetupExperiment");
    ENTER_C;
    fmi2Status s = status_of(c, py.PyObject_CallMethod(c->bridge, "setup_experiment", "iddid",
                                                       (int)toleranceDefined, tolerance, startTime,
                                                       (int)stopTimeDefined, stopTime),
                             "fmi2SetupExperiment");
    LEAVE;
    return s;
}

#define SIMPLE(fmi_name, method)                                                           \
    fmi2Status fmi_name(fmi2Component component)                                           \
    {                                                                                      \
        Component *c = component;                                                          \
        CHECK_C(c, #fmi_name);                                                             \
        ENTER_C;                                                                           \
        fmi2Status s = status_of(c, py.PyObject_CallMethod(c->bridge, method, NULL), #fmi_name); \
        LEAVE;                                                                             \
        return s;                                                                          \
    }
SIMPLE(fmi2EnterInitializationMode, "enter_initialization_mode")
SIMPLE(fmi2ExitInitializationMode, "exit_initialization_mode")
SIMPLE(fmi2Terminate, "terminate")
SIMPLE(fmi2Reset, "reset")
SIMPLE(fmi2CancelStep, "cancel_step")

/* ---------------------------------------------------------------------------------------------
 * Get and set
 * ------------------------------------------------------------------------------------------- */
#define NULL_ARRAYS(c, call, nvr, a, b)                                                    \
    if ((nvr) > 0 && ((a) == NULL || (b) == NULL)) {                                       \
        log_c(c, fmi2Error, "%s: null array for %zu value references", call, (size_t)(nvr)); \
        return fmi2Error;                                                                  \
    }

fmi2Status fmi2GetReal(fmi2Component component, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[])
{
    Component *c = component;
    CHECK_C(c, "fmi2GetReal");
    NULL_ARRAYS(c, "fmi2GetReal", nvr, vr, value);
    Lane *L = c->lane;
    if (L != NULL && L->armed && L->get(L->data, vr, nvr, value) == 0)
        return fmi2OK;
    ENTER_C;
    PyObject *vrs = cached_vr_list(vr, nvr, &c->get_vr, &c->n_get_vr, &c->get_list);
    PyObject *r = vrs ? py.PyObject_CallFunctionObjArgs(c->m_get_real, vrs, NULL) : NULL;
    if (vrs) py.Py_DecRef(vrs);
    fmi2Status s = list_status(c, r, "fmi2GetReal");
    if (r != NULL && s <= fmi2Warning) {
        if ((size_t)py.PyList_Size(r) != nvr + 1) {
            s = fmi2Error;
            log_c(c, s, "fmi2GetReal: the slave returned %zd values for %zu references",
                  py.PyList_Size(r) - 1, nvr);
        } else {
            for (size_t i = 0; i < nvr; ++i) value[i] = py.PyFloat_AsDouble(py.PyList_GetItem(r, (Py_ssize_t)i + 1));
            if (py.PyErr_Occurred()) s = python_error(c, "fmi2GetReal");
        }
    }
    if (r) py.Py_DecRef(r);
    LEAVE;
    return s;
}

static fmi2Status get_ints(Component *c, const char *call, const char *method,
                           const fmi2ValueReference vr[], size_t nvr, int value[])
{
    ENTER_C;
    PyObject *vrs = vr_list(vr, nvr);
    PyObject *r = vrs ? py.PyObject_CallMethod(c->bridge, method, "O", vrs) : NULL;
    if (vrs) py.Py_DecRef(vrs);
    fmi2Status s = list_status(c, r, call);
    if (r != NULL && s <= fmi2Warning) {
        if ((size_t)py.PyList_Size(r) != nvr + 1) {
            s = fmi2Error;
            log_c(c, s, "%s: the slave returned %zd values for %zu references", call,
                  py.PyList_Size(r) - 1, nvr);
        } else {
            for (size_t i = 0; i < nvr; ++i) value[i] = (int)py.PyLong_AsLong(py.PyList_GetItem(r, (Py_ssize_t)i + 1));
            if (py.PyErr_Occurred()) s = python_error(c, call);
        }
    }
    if (r) py.Py_DecRef(r);
    LEAVE;
    return s;
}

fmi2Status fmi2GetInteger(fmi2Component component, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[])
{
    Component *c = component;
    CHECK_C(c, "fmi2GetInteger");
    NULL_ARRAYS(c, "fmi2GetInteger", nvr, vr, value);
    return get_ints(c, "fmi2GetInteger", "get_integer", vr, nvr, value);
}

fmi2Status fmi2GetBoolean(fmi2Component component, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[])
{
    Component *c = component;
    CHECK_C(c, "fmi2GetBoolean");
    NULL_ARRAYS(c, "fmi2GetBoolean", nvr, vr, value);
    return get_ints(c, "fmi2GetBoolean", "get_boolean", vr, nvr, value);
}

fmi2Status fmi2GetString(fmi2Component component, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[])
{
    Component *c = component;
    CHECK_C(c, "fmi2GetString");
    NULL_ARRAYS(c, "fmi2GetString", nvr, vr, value);
    ENTER_C;
    PyObject *vrs = vr_list(vr, nvr);
    PyObject *r = vrs ? py.PyObject_CallMethod(c->bridge, "get_string", "O", vrs) : NULL;
    if (vrs) py.Py_DecRef(vrs);
    fmi2Status s = list_status(c, r, "fmi2GetString");
    if (r != NULL && s <= fmi2Warning) {
        if ((size_t)py.PyList_Size(r) != nvr + 1) {
            s = fmi2Error;
            log_c(c, s, "fmi2GetString: the slave returned %zd values for %zu references",
                  py.PyList_Size(r) - 1, nvr);
        } else {
            /* the strings stay valid until the next fmi2GetString or fmi2FreeInstance */
            for (size_t i = 0; i < c->n_strings; ++i) free(c->strings[i]);
            free(c->strings);
            c->strings = calloc(nvr ? nvr : 1, sizeof(char *));
            c->n_strings = c->strings ? nvr : 0;
            for (size_t i = 0; i < c->n_strings; ++i) {
                const char *text = py.PyUnicode_AsUTF8(py.PyList_GetItem(r, (Py_ssize_t)i + 1));
                if (text == NULL) {
                    s = python_error(c, "fmi2GetString");
                    break;
                }
                c->strings[i] = strdup(text);
                value[i] = c->strings[i];
            }
        }
    }
    if (r) py.Py_DecRef(r);
    LEAVE;
    return s;
}

fmi2Status fmi2SetReal(fmi2Component component, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[])
{
    Component *c = component;
    CHECK_C(c, "fmi2SetReal");
    NULL_ARRAYS(c, "fmi2SetReal", nvr, vr, value);
    Lane *L = c->lane;
    if (L != NULL && L->armed && L->set(L->data, vr, nvr, value) == 0) {
        L->dirty = 1;
        return fmi2OK;
    }
    ENTER_C;
    PyObject *vrs = cached_vr_list(vr, nvr, &c->set_vr, &c->n_set_vr, &c->set_list);
    PyObject *values = py.PyList_New((Py_ssize_t)nvr);
    fmi2Status s;
    if (vrs == NULL || values == NULL) {
        s = python_error(c, "fmi2SetReal");
    } else {
        for (size_t i = 0; i < nvr; ++i) py.PyList_SetItem(values, (Py_ssize_t)i, py.PyFloat_FromDouble(value[i]));
        s = status_of(c, py.PyObject_CallFunctionObjArgs(c->m_set_real, vrs, values, NULL),
                      "fmi2SetReal");
    }
    if (vrs) py.Py_DecRef(vrs);
    if (values) py.Py_DecRef(values);
    LEAVE;
    return s;
}

static fmi2Status set_ints(Component *c, const char *call, const char *method,
                           const fmi2ValueReference vr[], size_t nvr, const int value[])
{
    ENTER_C;
    PyObject *vrs = vr_list(vr, nvr), *values = py.PyList_New((Py_ssize_t)nvr);
    fmi2Status s;
    if (vrs == NULL || values == NULL) {
        s = python_error(c, call);
    } else {
        for (size_t i = 0; i < nvr; ++i) py.PyList_SetItem(values, (Py_ssize_t)i, py.PyLong_FromLong(value[i]));
        s = status_of(c, py.PyObject_CallMethod(c->bridge, method, "OO", vrs, values), call);
    }
    if (vrs) py.Py_DecRef(vrs);
    if (values) py.Py_DecRef(values);
    LEAVE;
    return s;
}

fmi2Status fmi2SetInteger(fmi2Component component, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[])
{
    Component *c = component;
    CHECK_C(c, "fmi2SetInteger");
    NULL_ARRAYS(c, "fmi2SetInteger", nvr, vr, value);
    return set_ints(c, "fmi2SetInteger", "set_integer", vr, nvr, value);
}

fmi2Status fmi2SetBoolean(fmi2Component component, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[])
{
    Component *c = component;
    CHECK_C(c, "fmi2SetBoolean");
    NULL_ARRAYS(c, "fmi2SetBoolean", nvr, vr, value);
    return set_ints(c, "fmi2SetBoolean", "set_boolean", vr, nvr, value);
}

fmi2Status fmi2SetString(fmi2Component component, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[])
{
    Component *c = component;
    CHECK_C(c, "fmi2SetString");
    NULL_ARRAYS(c, "fmi2SetString", nvr, vr, value);
    for (size_t i = 0; i < nvr; ++i) {
        if (value[i] == NULL) {
            log_c(c, fmi2Error, "fmi2SetString: value %zu (value reference %u) is a null pointer",
                  i, vr[i]);
            return fmi2Error;
        }
    }
    ENTER_C;
    PyObject *vrs = vr_list(vr, nvr), *values = py.PyList_New((Py_ssize_t)nvr);
    fmi2Status s = fmi2OK;
    if (vrs == NULL || values == NULL) {
        s = python_error(c, "fmi2SetString");
    } else {
        for (size_t i = 0; i < nvr; ++i) {
            PyObject *text = py.PyUnicode_FromString(value[i]);
            if (text == NULL) {
                py.PyErr_Clear();
                log_c(c, fmi2Error, "fmi2SetString: value %zu (value reference %u) is not UTF-8",
                      i, vr[i]);
                s = fmi2Error;
                break;
            }
            py.PyList_SetItem(values, (Py_ssize_t)i, text);
        }
        if (s == fmi2OK)
            s = status_of(c, py.PyObject_CallMethod(c->bridge, "set_string", "OO", vrs, values),
                          "fmi2SetString");
    }
    if (vrs) py.Py_DecRef(vrs);
    if (values) py.Py_DecRef(values);
    LEAVE;
    return s;
}

/* ---------------------------------------------------------------------------------------------
 * FMU state
 * ------------------------------------------------------------------------------------------- */
static void state_release(State *st)
{
    if (st == NULL) return;
    if (st->state) py.Py_DecRef(st->state);
    free(st->bytes);
    free(st);
}

fmi2Status fmi2GetFMUstate(fmi2Component component, fmi2FMUstate *FMUstate)
{
    Component *c = component;
    CHECK_C(c, "fmi2GetFMUstate");
    if (FMUstate == NULL) {
        log_c(c, fmi2Error, "fmi2GetFMUstate: null state pointer");
        return fmi2Error;
    }
    ENTER_C;
    PyObject *r = py.PyObject_CallMethod(c->bridge, "get_state", NULL);
    fmi2Status s = list_status(c, r, "fmi2GetFMUstate");
    if (r != NULL && s <= fmi2Warning) {
        PyObject *obj = py.PyList_GetItem(r, 1);
        State *st = *FMUstate ? (State *)*FMUstate : calloc(1, sizeof(State));
        if (st == NULL || obj == NULL) {
            py.PyErr_Clear();
            s = fmi2Error;
            log_c(c, s, "fmi2GetFMUstate: out of memory");
        } else {
            /* a non-null *FMUstate is a state of this instance to overwrite */
            if (st->state) py.Py_DecRef(st->state);
            free(st->bytes);
            st->bytes = NULL;
            st->size = 0;
            st->state = obj;
            py.Py_IncRef(obj);
            *FMUstate = st;
        }
    }
    if (r) py.Py_DecRef(r);
    LEAVE;
    return s;
}

fmi2Status fmi2SetFMUstate(fmi2Component component, fmi2FMUstate FMUstate)
{
    Component *c = component;
    CHECK_C(c, "fmi2SetFMUstate");
    State *st = FMUstate;
    if (st == NULL || st->state == NULL) {
        log_c(c, fmi2Error, "fmi2SetFMUstate: null state");
        return fmi2Error;
    }
    ENTER_C;
    fmi2Status s = status_of(c, py.PyObject_CallMethod(c->bridge, "set_state", "O", st->state),
                             "fmi2SetFMUstate");
    LEAVE;
    return s;
}

fmi2Status fmi2FreeFMUstate(fmi2Component component, fmi2FMUstate *FMUstate)
{
    Component *c = component;
    CHECK_C(c, "fmi2FreeFMUstate");
    if (FMUstate == NULL || *FMUstate == NULL) return fmi2OK;
    ENTER;
    state_release(*FMUstate);
    LEAVE;
    *FMUstate = NULL;
    return fmi2OK;
}

static fmi2Status ensure_bytes(Component *c, State *st)
{
    if (st->bytes) return fmi2OK;
    PyObject *r = py.PyObject_CallMethod(c->bridge, "serialize", "O", st->state);
    fmi2Status s = list_status(c, r, "fmi2SerializeFMUstate");
    if (r != NULL && s <= fmi2Warning) {
        char *data = NULL;
        Py_ssize_t n = 0;
        if (py.PyBytes_AsStringAndSize(py.PyList_GetItem(r, 1), &data, &n) != 0) {
            s = python_error(c, "fmi2SerializeFMUstate");
        } else if ((st->bytes = malloc(n ? (size_t)n : 1)) == NULL) {
            s = fmi2Error;
        } else {
            memcpy(st->bytes, data, (size_t)n);
            st->size = (size_t)n;
        }
    }
    if (r) py.Py_DecRef(r);
    return s;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component component, fmi2FMUstate FMUstate,
                                      size_t *size)
{
    Component *c = component;
    CHECK_C(c, "fmi2SerializedFMUstateSize");
    State *st = FMUstate;
    if (st == NULL || st->state == NULL || size == NULL) {
        log_c(c, fmi2Error, "fmi2SerializedFMUstateSize: null state or size pointer");
        return fmi2Error;
    }
    ENTER_C;
    fmi2Status s = ensure_bytes(c, st);
    LEAVE;
    if (s <= fmi2Warning) *size = st->size;
    return s;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component component, fmi2FMUstate FMUstate,
                                 fmi2Byte serializedState[], size_t size)
{
    Component *c = component;
    CHECK_C(c, "fmi2SerializeFMUstate");
    State *st = FMUstate;
    if (st == NULL || st->state == NULL || serializedState == NULL) {
        log_c(c, fmi2Error, "fmi2SerializeFMUstate: null state or buffer");
        return fmi2Error;
    }
    ENTER_C;
    fmi2Status s = ensure_bytes(c, st);
    LEAVE;
    if (s > fmi2Warning) return s;
    if (size < st->size) {
        log_c(c, fmi2Error, "fmi2SerializeFMUstate: buffer of %zu bytes, the state needs %zu",
              size, st->size);
        return fmi2Error;
    }
    memcpy(serializedState, st->bytes, st->size);
    return s;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component component, const fmi2Byte serializedState[],
                                   size_t size, fmi2FMUstate *FMUstate)
{
    Component *c = component;
    CHECK_C(c, "fmi2DeSerializeFMUstate");
    if (FMUstate == NULL || (serializedState == NULL && size > 0)) {
        log_c(c, fmi2Error, "fmi2DeSerializeFMUstate: null buffer or state pointer");
        return fmi2Error;
    }
    ENTER_C;
    PyObject *data = py.PyBytes_FromStringAndSize(serializedState ? serializedState : "",
                                                  (Py_ssize_t)size);
    PyObject *r = data ? py.PyObject_CallMethod(c->bridge, "deserialize", "O", data) : NULL;
    if (data) py.Py_DecRef(data);
    fmi2Status s = list_status(c, r, "fmi2DeSerializeFMUstate");
    if (r != NULL && s <= fmi2Warning) {
        PyObject *obj = py.PyList_GetItem(r, 1);
        State *st = calloc(1, sizeof(State));
        if (st == NULL || obj == NULL) {
            py.PyErr_Clear();
            free(st);
            s = fmi2Error;
        } else {
            st->state = obj;
            py.Py_IncRef(obj);
            if (*FMUstate) state_release(*FMUstate);
            *FMUstate = st;
        }
    }
    if (r) py.Py_DecRef(r);
    LEAVE;
    return s;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component component, const fmi2ValueReference u[],
                                        size_t nu, const fmi2ValueReference z[], size_t nz,
                                        const fmi2Real du[], fmi2Real dz[])
{
    (void)u; (void)nu; (void)z; (void)nz; (void)du; (void)dz;
    Component *c = component;
    CHECK_C(c, "fmi2GetDirectionalDerivative");
    log_c(c, fmi2Error, "fmi2GetDirectionalDerivative: not provided "
          "(providesDirectionalDerivative is false)");
    return fmi2Error;
}

/* ---------------------------------------------------------------------------------------------
 * Co-simulation
 * ------------------------------------------------------------------------------------------- */
fmi2Status fmi2SetRealInputDerivatives(fmi2Component component, const fmi2ValueReference vr[],
                                       size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[])
{
    (void)vr; (void)nvr; (void)order; (void)value;
    Component *c = component;
    CHECK_C(c, "fmi2SetRealInputDerivatives");
    log_c(c, fmi2Error, "fmi2SetRealInputDerivatives: input derivatives are not supported "
          "(canInterpolateInputs is false)");
    return fmi2Error;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component component, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[], fmi2Real value[])
{
    (void)vr; (void)nvr; (void)order; (void)value;
    Component *c = component;
    CHECK_C(c, "fmi2GetRealOutputDerivatives");
    log_c(c, fmi2Error, "fmi2GetRealOutputDerivatives: output derivatives are not provided "
          "(maxOutputDerivativeOrder is 0)");
    return fmi2Error;
}

fmi2Status fmi2DoStep(fmi2Component component, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    (void)noSetFMUStatePriorToCurrentPoint;
    Component *c = component;
    CHECK_C(c, "fmi2DoStep");
    Lane *L = c->lane;
    /* the lane steps within stopTime only (the bridge's rule, which refuses the rest) */
    if (L != NULL && L->armed
        && !(currentCommunicationPoint + communicationStepSize > L->stop * (1 + 1e-12) + 1e-12)
        && L->step(L->data, currentCommunicationPoint, communicationStepSize) == 0) {
        L->dirty = 1;
        return fmi2OK;
    }
    ENTER_C;
    PyObject *t = py.PyFloat_FromDouble(currentCommunicationPoint);
    PyObject *h = py.PyFloat_FromDouble(communicationStepSize);
    PyObject *r = t && h ? py.PyObject_CallFunctionObjArgs(c->m_do_step, t, h, NULL) : NULL;
    if (t) py.Py_DecRef(t);
    if (h) py.Py_DecRef(h);
    fmi2Status s = status_of(c, r, "fmi2DoStep");
    LEAVE;
    return s;
}

fmi2Status fmi2GetStatus(fmi2Component component, const fmi2StatusKind s, fmi2Status *value)
{
    (void)s; (void)value;
    Component *c = component;
    CHECK_C(c, "fmi2GetStatus");
    log_c(c, fmi2Discard, "fmi2GetStatus: no asynchronous step is ever pending");
    return fmi2Discard;
}

fmi2Status fmi2GetRealStatus(fmi2Component component, const fmi2StatusKind s, fmi2Real *value)
{
    Component *c = component;
    CHECK_C(c, "fmi2GetRealStatus");
    if (s != fmi2LastSuccessfulTime || value == NULL) {
        log_c(c, fmi2Discard, "fmi2GetRealStatus: only fmi2LastSuccessfulTime is provided");
        return fmi2Discard;
    }
    ENTER_C;
    PyObject *r = py.PyObject_CallMethod(c->bridge, "last_successful_time", NULL);
    fmi2Status st = list_status(c, r, "fmi2GetRealStatus");
    if (r != NULL && st <= fmi2Warning) *value = py.PyFloat_AsDouble(py.PyList_GetItem(r, 1));
    if (py.PyErr_Occurred()) st = python_error(c, "fmi2GetRealStatus");
    if (r) py.Py_DecRef(r);
    LEAVE;
    return st;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component component, const fmi2StatusKind s, fmi2Integer *value)
{
    (void)s; (void)value;
    Component *c = component;
    CHECK_C(c, "fmi2GetIntegerStatus");
    log_c(c, fmi2Discard, "fmi2GetIntegerStatus: no integer status is defined");
    return fmi2Discard;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component component, const fmi2StatusKind s, fmi2Boolean *value)
{
    Component *c = component;
    CHECK_C(c, "fmi2GetBooleanStatus");
    if (s != fmi2Terminated || value == NULL) {
        log_c(c, fmi2Discard, "fmi2GetBooleanStatus: only fmi2Terminated is provided");
        return fmi2Discard;
    }
    *value = fmi2False;   /* the slave never asks to end the simulation */
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component component, const fmi2StatusKind s, fmi2String *value)
{
    (void)s; (void)value;
    Component *c = component;
    CHECK_C(c, "fmi2GetStringStatus");
    log_c(c, fmi2Discard, "fmi2GetStringStatus: no asynchronous step is ever pending");
    return fmi2Discard;
}
