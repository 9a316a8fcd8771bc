/*
 * The Linux binary of every pam-cosim FMU: a thin FMI 2.0 co-simulation layer in front of
 * pythonfmu's binary, which travels beside it in the FMU as <modelIdentifier>.pythonfmu.so.
 *
 * Every call is forwarded to pythonfmu's binary (which runs the Python slave), with five
 * things pythonfmu 0.7 cannot do by itself (the fourth, fmi2DoStep as one direct Python call,
 * is described at pamcosim_set_step_function, the fifth, a Python thread state kept per host
 * thread, at `keep_thread_state`):
 *
 * 1. fmi2Error. pythonfmu turns every Python exception into fmi2Fatal and has no way to
 *    return fmi2Error. The Python slave (fmus/fmu_base.py) reports a caller's error (an
 *    unknown value reference, a type mismatch, a fixed parameter set after initialisation, a
 *    call out of order) by logging it and calling pamcosim_flag_error() during the call;
 *    this layer then returns fmi2Error for that call.
 *
 * 2. Values without a trip through Python. When the slave enters initialisation it attaches
 *    a store of its variables' values, one per type (pamcosim_attach). fmi2GetReal,
 *    fmi2GetInteger, fmi2GetBoolean and fmi2GetString then read the store, and fmi2SetReal
 *    of Real inputs writes it, in C. The slave reads the Real inputs from the store at the
 *    start of each doStep and writes its outputs back at its end. Before any other call
 *    reaches Python, inputs set since the last step are handed over through pythonfmu's
 *    fmi2SetReal; after any call that may change values (a set, a state restored,
 *    initialisation, terminate) the store is read back through pythonfmu's getters. A call
 *    the store cannot serve (a reference it does not hold, a set of anything but a Real
 *    input) goes to Python, which checks it and logs what is wrong. A reset detaches the
 *    store (pythonfmu creates a new Python slave, which attaches its own).
 *
 * 3. A compiled step. A slave whose step has a compiled form (a C function its Python code
 *    compiled, e.g. with numba's cfunc) arms it with pamcosim_arm_compiled_step at the end of
 *    a step it accepted. fmi2DoStep then calls that function, with no Python and no GIL, as
 *    long as it takes the steps; it reads the inputs from the Real store and writes the
 *    outputs into it. A step it does not take (anything unusual: a warning, a bad input, a
 *    step that does not start where the last one ended) leaves every value as it was (this
 *    layer restores the arrays it was given) and goes to the Python step, which takes it,
 *    words what happened and arms the compiled step again if it can. Before any call reaches
 *    Python after compiled steps, the slave re-reads its time, inputs and outputs from the
 *    store (its resume function); any call forwarded to Python disarms the compiled step,
 *    since that call may change what it computes with.
 *
 * Nothing of pythonfmu is copied here: this file only calls its exported FMI functions.
 */
#include <dlfcn.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#define API __attribute__((visibility("default")))

/* ------------------------------------------------------------------ pythonfmu's binary */

typedef struct {
    fmi2InstantiateTYPE *instantiate;
    fmi2FreeInstanceTYPE *free_instance;
    fmi2SetDebugLoggingTYPE *set_debug_logging;
    fmi2SetupExperimentTYPE *setup_experiment;
    fmi2EnterInitializationModeTYPE *enter_initialization_mode;
    fmi2ExitInitializationModeTYPE *exit_initialization_mode;
    fmi2TerminateTYPE *terminate;
    fmi2ResetTYPE *reset;
    fmi2GetRealTYPE *get_real;
    fmi2GetIntegerTYPE *get_integer;
    fmi2GetBooleanTYPE *get_boolean;
    fmi2GetStringTYPE *get_string;
    fmi2SetRealTYPE *set_real;
    fmi2SetIntegerTYPE *set_integer;
    fmi2SetBooleanTYPE *set_boolean;
    fmi2SetStringTYPE *set_string;
    fmi2GetFMUstateTYPE *get_fmu_state;
    fmi2SetFMUstateTYPE *set_fmu_state;
    fmi2FreeFMUstateTYPE *free_fmu_state;
    fmi2SerializedFMUstateSizeTYPE *serialized_fmu_state_size;
    fmi2SerializeFMUstateTYPE *serialize_fmu_state;
    fmi2DeSerializeFMUstateTYPE *deserialize_fmu_state;
    fmi2GetDirectionalDerivativeTYPE *get_directional_derivative;
    fmi2SetRealInputDerivativesTYPE *set_real_input_derivatives;
    fmi2GetRealOutputDerivativesTYPE *get_real_output_derivatives;
    fmi2DoStepTYPE *do_step;
    fmi2CancelStepTYPE *cancel_step;
    fmi2GetStatusTYPE *get_status;
    fmi2GetRealStatusTYPE *get_real_status;
    fmi2GetIntegerStatusTYPE *get_integer_status;
    fmi2GetBooleanStatusTYPE *get_boolean_status;
    fmi2GetStringStatusTYPE *get_string_status;
} Backend;

static Backend backend;
static char backend_problem[8192];
static pthread_once_t backend_once = PTHREAD_ONCE_INIT;

/* <this library's path without ".so"> + ".pythonfmu.so" */
static void load_backend(void)
{
    Dl_info self;
    char path[4096];
    if (!dladdr((void *)&load_backend, &self) || self.dli_fname == NULL) {
        snprintf(backend_problem, sizeof backend_problem, "cannot find the path of the FMU binary");
        return;
    }
    size_t length = strlen(self.dli_fname);
    if (length < 3 || strcmp(self.dli_fname + length - 3, ".so") != 0 || length + 16 > sizeof path) {
        snprintf(backend_problem, sizeof backend_problem, "unexpected FMU binary path %.4096s", self.dli_fname);
        return;
    }
    memcpy(path, self.dli_fname, length - 3);
    strcpy(path + length - 3, ".pythonfmu.so");
    void *handle = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (handle == NULL) {
        const char *why = dlerror();
        snprintf(backend_problem, sizeof backend_problem, "cannot load pythonfmu's binary %.4096s: %.2048s", path,
                 why ? why : "unknown error");
        return;
    }
#define RESOLVE(field, name)                                                                              \
    do {                                                                                                  \
        *(void **)&backend.field = dlsym(handle, name);                                                   \
        if (backend.field == NULL) {                                                                      \
            snprintf(backend_problem, sizeof backend_problem, "%.4096s has no function %s", path, name);    \
            return;                                                                                       \
        }                                                                                                 \
    } while (0)
    RESOLVE(instantiate, "fmi2Instantiate");
    RESOLVE(free_instance, "fmi2FreeInstance");
    RESOLVE(set_debug_logging, "fmi2SetDebugLogging");
    RESOLVE(setup_experiment, "fmi2SetupExperiment");
    RESOLVE(enter_initialization_mode, "fmi2EnterInitializationMode");
    RESOLVE(exit_initialization_mode, "fmi2ExitInitializationMode");
    RESOLVE(terminate, "fmi2Terminate");
    RESOLVE(reset, "fmi2Reset");
    RESOLVE(get_real, "fmi2GetReal");
    RESOLVE(get_integer, "fmi2GetInteger");
    RESOLVE(get_boolean, "fmi2GetBoolean");
    RESOLVE(get_string, "fmi2GetString");
    RESOLVE(set_real, "fmi2SetReal");
    RESOLVE(set_integer, "fmi2SetInteger");
    RESOLVE(set_boolean, "fmi2SetBoolean");
    RESOLVE(set_string, "fmi2SetString");
    RESOLVE(get_fmu_state, "fmi2GetFMUstate");
    RESOLVE(set_fmu_state, "fmi2SetFMUstate");
    RESOLVE(free_fmu_state, "fmi2FreeFMUstate");
    RESOLVE(serialized_fmu_state_size, "fmi2SerializedFMUstateSize");
    RESOLVE(serialize_fmu_state, "fmi2SerializeFMUstate");
    RESOLVE(deserialize_fmu_state, "fmi2DeSerializeFMUstate");
    RESOLVE(get_directional_derivative, "fmi2GetDirectionalDerivative");
    RESOLVE(set_real_input_derivatives, "fmi2SetRealInputDerivatives");
    RESOLVE(get_real_output_derivatives, "fmi2GetRealOutputDerivatives");
    RESOLVE(do_step, "fmi2DoStep");
    RESOLVE(cancel_step, "fmi2CancelStep");
    RESOLVE(get_status, "fmi2GetStatus");
    RESOLVE(get_real_status, "fmi2GetRealStatus");
    RESOLVE(get_integer_status, "fmi2GetIntegerStatus");
    RESOLVE(get_boolean_status, "fmi2GetBooleanStatus");
    RESOLVE(get_string_status, "fmi2GetStringStatus");
#undef RESOLVE
}

/* ------------------------------------------------------------------ host threads and Python

 * pythonfmu enters Python with PyGILState_Ensure and leaves with PyGILState_Release. On a host
 * thread that has no Python thread state (every thread of a C++ master such as libcosim or
 * Ecos, the main thread of a C host) that pair creates a thread state and destroys it again
 * on every call: allocations, and an mmap/munmap of the thread's frame stack in Python 3.11.
 * `keep_thread_state` gives such a thread one thread state for good (created with the GIL,
 * which it releases at once), so pythonfmu's calls only take and release the GIL. Threads
 * that already have one (any thread of a Python host) are left alone. The Python C API is
 * looked up in the process (the host has libpython loaded, or pythonfmu could not run). */

typedef void *(*python_pointer_function)(void);
typedef int (*python_int_function)(void);

static struct {
    python_int_function is_initialized;         /* Py_IsInitialized */
    python_pointer_function this_thread_state;  /* PyGILState_GetThisThreadState */
    python_int_function gil_ensure;             /* PyGILState_Ensure (returns an enum) */
    python_pointer_function save_thread;        /* PyEval_SaveThread */
    /* for the slave's step function (see fmi2DoStep) */
    void (*gil_release)(int);                                 /* PyGILState_Release */
    void *(*call_function)(void *callable, const char *format, ...); /* PyObject_CallFunction */
    long (*as_long)(void *);                                  /* PyLong_AsLong */
    void (*decref)(void *);                                   /* Py_DecRef */
    void (*clear_error)(void);                                /* PyErr_Clear */
} python;
static pthread_once_t python_once = PTHREAD_ONCE_INIT;
static _Thread_local int thread_state_kept;

static void find_python(void)
{
    *(void **)&python.is_initialized = dlsym(RTLD_DEFAULT, "Py_IsInitialized");
    *(void **)&python.this_thread_state = dlsym(RTLD_DEFAULT, "PyGILState_GetThisThreadState");
    *(void **)&python.gil_ensure = dlsym(RTLD_DEFAULT, "PyGILState_Ensure");
    *(void **)&python.save_thread = dlsym(RTLD_DEFAULT, "PyEval_SaveThread");
    *(void **)&python.gil_release = dlsym(RTLD_DEFAULT, "PyGILState_Release");
    *(void **)&python.call_function = dlsym(RTLD_DEFAULT, "PyObject_CallFunction");
    *(void **)&python.as_long = dlsym(RTLD_DEFAULT, "PyLong_AsLong");
    *(void **)&python.decref = dlsym(RTLD_DEFAULT, "Py_DecRef");
    *(void **)&python.clear_error = dlsym(RTLD_DEFAULT, "PyErr_Clear");
}

static void keep_thread_state(void)
{
    if (thread_state_kept)
        return;
    pthread_once(&python_once, find_python);
    if (!python.is_initialized || !python.this_thread_state || !python.gil_ensure || !python.save_thread)
        return;
    if (!python.is_initialized())
        return; /* not yet: pythonfmu starts the interpreter in the first fmi2Instantiate */
    thread_state_kept = 1;
    if (python.this_thread_state() != NULL)
        return; /* a Python thread, or one whose state someone else keeps */
    python.gil_ensure();  /* a thread state for this thread, and the GIL ... */
    python.save_thread(); /* ... released again; the thread state stays */
}

/* ------------------------------------------------------------------ one instance */

/* the variable types, as pamcosim_attach numbers them */
enum { REAL, INTEGER, BOOLEAN, STRING, N_TYPES };

/* A compiled step: (arrays, t [s], h [s]) -> 1 when it took the step, anything else when the
 * Python step must take it. arrays[0] is the Real store's values, the rest the slave's. */
typedef long (*compiled_step_function)(double **arrays, double t, double h);
#define MAX_COMPILED_ARRAYS 8

/* the values of one type the binary serves without Python (attached by the slave) */
typedef struct {
    size_t n_values, n_inputs;        /* inputs first (Real only: fmi2SetReal writes them) */
    fmi2ValueReference *references;   /* value reference of each value */
    int *slot;                        /* per value reference: index in the values, or -1 */
    void *values;                     /* double[], fmi2Integer[], fmi2Boolean[] or char *[] (copies) */
} Store;

typedef struct {
    fmi2Component inner;              /* pythonfmu's instance */
    int error_flagged;                /* the slave called pamcosim_flag_error() during this call */
    size_t n_references;              /* value references 0 .. n_references-1 (0: no store yet) */
    Store store[N_TYPES];
    int inputs_pending;               /* Real inputs set in the store that the slave has not read */
    void *step_function;              /* the slave's step (a Python callable it keeps alive), or NULL */
    void *resume_function;            /* the slave's re-read of the store after compiled steps, or NULL */
    compiled_step_function compiled;  /* the armed compiled step, or NULL (pamcosim_arm_compiled_step) */
    double *compiled_arrays[MAX_COMPILED_ARRAYS]; /* its arrays: the Real store, then the slave's */
    size_t compiled_saved[MAX_COMPILED_ARRAYS];   /* leading values of each restored when it refuses */
    size_t n_compiled_arrays;
    double *compiled_backup;          /* room for the saved values */
    size_t compiled_backup_size;
    int compiled_since_resume;        /* compiled steps taken since the slave last read the store */
    fmi2CallbackFunctions host;       /* the host's callbacks, for this layer's own messages */
    char *name;                       /* the instance name */
} Instance;

/* the instance whose call is running on this thread (the slave asks for it) */
static _Thread_local Instance *current_call;

static fmi2Status worst(fmi2Status status, const Instance *instance)
{
    return instance->error_flagged && status < fmi2Error ? fmi2Error : status;
}

/* hand Real inputs set since the last step over to the slave (before a call that may read them) */
static void hand_over_inputs(Instance *instance)
{
    if (!instance->inputs_pending)
        return;
    instance->inputs_pending = 0;
    Store *real = &instance->store[REAL];
    Instance *outer = current_call;
    current_call = instance;
    backend.set_real(instance->inner, real->references, real->n_inputs, real->values);
    current_call = outer;
}

/* read every stored value back from the slave (after a call that may have changed values) */
static void refresh_store(Instance *instance)
{
    if (instance->n_references == 0)
        return;
    int flagged = instance->error_flagged;
    Instance *outer = current_call;
    current_call = instance;
    Store *store = instance->store;
    fmi2Component inner = instance->inner;
    if (store[REAL].n_values)
        backend.get_real(inner, store[REAL].references, store[REAL].n_values, store[REAL].values);
    if (store[INTEGER].n_values)
        backend.get_integer(inner, store[INTEGER].references, store[INTEGER].n_values, store[INTEGER].values);
    if (store[BOOLEAN].n_values)
        backend.get_boolean(inner, store[BOOLEAN].references, store[BOOLEAN].n_values, store[BOOLEAN].values);
    size_t n_strings = store[STRING].n_values;
    fmi2String *fetched = n_strings ? malloc(n_strings * sizeof *fetched) : NULL;
    if (fetched != NULL) {
        char **copies = store[STRING].values;
        if (backend.get_string(inner, store[STRING].references, n_strings, fetched) <= fmi2Warning) {
            for (size_t i = 0; i < n_strings; ++i) {
                char *copy = strdup(fetched[i] ? fetched[i] : "");
                if (copy != NULL) {
                    free(copies[i]);
                    copies[i] = copy;
                }
            }
        }
        free(fetched);
    }
    current_call = outer;
    instance->error_flagged = flagged;
}

static void free_store(Store *store, int type)
{
    if (type == STRING && store->values != NULL)
        for (size_t i = 0; i < store->n_values; ++i)
            free(((char **)store->values)[i]);
    free(store->references);
    free(store->slot);
    free(store->values);
    memset(store, 0, sizeof *store);
}

static void detach(Instance *instance)
{
    for (int type = 0; type < N_TYPES; ++type)
        free_store(&instance->store[type], type);
    instance->n_references = 0;
    instance->inputs_pending = 0;
    instance->step_function = NULL;
    instance->resume_function = NULL;
    instance->compiled = NULL;
    instance->compiled_since_resume = 0;
    free(instance->compiled_backup);
    instance->compiled_backup = NULL;
    instance->compiled_backup_size = 0;
}

/* Before a call reaches Python: disarm the compiled step (the call may change what it computes
 * with) and, after compiled steps, let the slave read its time, inputs and outputs from the
 * store. The host's thread has its Python thread state (keep_thread_state). */
static void resume_slave(Instance *instance)
{
    instance->compiled = NULL;
    if (!instance->compiled_since_resume)
        return;
    instance->compiled_since_resume = 0;
    if (instance->resume_function == NULL)
        return;
    Instance *outer = current_call;
    current_call = instance;
    int gil = python.gil_ensure();
    void *result = python.call_function(instance->resume_function, NULL);
    if (result != NULL)
        python.decref(result);
    else
        python.clear_error(); /* the resume function never raises; should it, the step after says so */
    python.gil_release(gil);
    current_call = outer;
}

/* a forwarded call: `call` is an expression of `inner` */
#define FORWARD(component, call, reads_inputs, changes_values)                                            \
    do {                                                                                                  \
        Instance *instance_ = (Instance *)(component);                                                    \
        if (instance_ == NULL)                                                                            \
            return fmi2Error;                                                                             \
        fmi2Component inner = instance_->inner;                                                           \
        keep_thread_state();                                                                              \
        resume_slave(instance_);                                                                          \
        if (reads_inputs)                                                                                 \
            hand_over_inputs(instance_);                                                                  \
        Instance *outer_ = current_call;                                                                  \
        current_call = instance_;                                                                         \
        instance_->error_flagged = 0;                                                                     \
        fmi2Status status_ = (call);                                                                      \
        current_call = outer_;                                                                            \
        if (changes_values)                                                                               \
            refresh_store(instance_);                                                                     \
        return worst(status_, instance_);                                                                 \
    } while (0)

/* serve a get from the store when it holds every reference (else fall through to Python) */
#define SERVE_GET(component, type, ctype, vr, nvr, value)                                                 \
    do {                                                                                                  \
        Instance *instance_ = (Instance *)(component);                                                    \
        if (instance_ != NULL && instance_->n_references != 0 && (nvr == 0 || (vr != NULL && value != NULL))) { \
            const Store *store_ = &instance_->store[type];                                                \
            const ctype *values_ = store_->values;                                                        \
            size_t i_ = 0;                                                                                \
            for (; i_ < nvr; ++i_) {                                                                      \
                if (vr[i_] >= instance_->n_references || store_->slot[vr[i_]] < 0)                        \
                    break;                                                                                \
                value[i_] = values_[store_->slot[vr[i_]]];                                                \
            }                                                                                             \
            if (i_ == nvr)                                                                                \
                return fmi2OK;                                                                            \
        }                                                                                                 \
    } while (0)

/* ------------------------------------------------------------------ the slave's side */

/* The instance whose call is running on this thread, NULL outside a call of this binary. */
API void *pamcosim_current(void)
{
    return current_call;
}

/* Make the call running on this thread return fmi2Error (the slave has logged why). */
API void pamcosim_flag_error(void)
{
    if (current_call != NULL)
        current_call->error_flagged = 1;
}

/* Attach the store of one type (0 Real, 1 Integer, 2 Boolean, 3 String) of the instance whose
 * call is running on this thread.
 *
 * references[0 .. n_values-1] are the value references the store holds, inputs first
 * (n_inputs of them, Real only: those fmi2SetReal may write into the store); every
 * reference is below n_references (the number of variables of the FMU). The values are read
 * from the slave when the call ends. Returns 0 on success, -1 if there is no call running,
 * the arguments do not fit or memory runs out, -2 on a bad or repeated reference. */
API int pamcosim_attach(int type, size_t n_references, const fmi2ValueReference *references, size_t n_values,
                        size_t n_inputs)
{
    Instance *instance = current_call;
    if (instance == NULL || type < 0 || type >= N_TYPES || n_inputs > n_values || (type != REAL && n_inputs)
        || (instance->n_references != 0 && instance->n_references != n_references))
        return -1;
    static const size_t sizes[N_TYPES] = {sizeof(double), sizeof(fmi2Integer), sizeof(fmi2Boolean), sizeof(char *)};
    Store *store = &instance->store[type];
    free_store(store, type);
    store->slot = malloc((n_references ? n_references : 1) * sizeof *store->slot);
    store->values = calloc(n_values ? n_values : 1, sizes[type]);
    store->references = malloc((n_values ? n_values : 1) * sizeof *store->references);
    if (!store->slot || !store->values || !store->references) {
        free_store(store, type);
        return -1;
    }
    for (size_t vr = 0; vr < n_references; ++vr)
        store->slot[vr] = -1;
    for (size_t i = 0; i < n_values; ++i) {
        fmi2ValueReference vr = references[i];
        if (vr >= n_references || store->slot[vr] != -1) {
            free_store(store, type);
            return -2;
        }
        store->slot[vr] = (int)i;
        store->references[i] = vr;
    }
    store->n_values = n_values;
    store->n_inputs = n_inputs;
    instance->n_references = n_references;
    return 0;
}

/* Detach every store of the instance whose call is running (the binary serves nothing then). */
API void pamcosim_detach(void)
{
    if (current_call != NULL)
        detach(current_call);
}

/* The slave's step for fmi2DoStep, called directly instead of through pythonfmu's binary:
 * a Python callable (t [s], h [s]) -> int, bit 0 set when the step is refused (fmi2Discard),
 * bit 1 set when it logged messages (pythonfmu's binary then passes them to the host). The
 * slave keeps the callable alive while its store is attached. Returns 0, or -1 where the
 * Python C API is not found in the process (fmi2DoStep then goes through pythonfmu). */
API int pamcosim_set_step_function(void *callable)
{
    pthread_once(&python_once, find_python);
    if (current_call == NULL || !python.gil_ensure || !python.gil_release || !python.call_function
        || !python.as_long || !python.decref || !python.clear_error)
        return -1;
    current_call->step_function = callable;
    return 0;
}

/* The slave's function that reads its time, inputs and outputs back from the store after
 * compiled steps (a Python callable () -> None that never raises, kept alive by the slave).
 * Returns 0, or -1 outside a call or where the Python C API is not found. */
API int pamcosim_set_resume_function(void *callable)
{
    pthread_once(&python_once, find_python);
    if (current_call == NULL || !python.gil_ensure || !python.gil_release || !python.call_function
        || !python.decref || !python.clear_error)
        return -1;
    current_call->resume_function = callable;
    return 0;
}

/* Arm the compiled step of the instance whose call is running (function NULL: disarm).
 *
 * `function` is called by fmi2DoStep with the arrays (the Real store's values first, then
 * arrays[0 .. n_arrays-1]; the slave keeps them alive and in place while armed), t and h;
 * it returns 1 when it took the step. saved[i] leading values of each array (saved[0] of the
 * Real store, then one per array given) are copied before it runs and put back when it
 * does not take the step. The slave's resume function must be set. Returns 0, or -1 outside a
 * call, without a Real store or resume function, with too many arrays or out of memory. */
API int pamcosim_arm_compiled_step(void *function, double *const *arrays, size_t n_arrays, const size_t *saved)
{
    Instance *instance = current_call;
    if (instance == NULL)
        return -1;
    instance->compiled = NULL;
    if (function == NULL)
        return 0;
    const Store *real = &instance->store[REAL];
    if (instance->resume_function == NULL || real->values == NULL || n_arrays + 1 > MAX_COMPILED_ARRAYS
        || saved == NULL || saved[0] > real->n_values || (n_arrays && arrays == NULL))
        return -1;
    size_t total = 0;
    for (size_t i = 0; i <= n_arrays; ++i)
        total += saved[i];
    if (total > instance->compiled_backup_size) {
        double *backup = realloc(instance->compiled_backup, total * sizeof *backup);
        if (backup == NULL)
            return -1;
        instance->compiled_backup = backup;
        instance->compiled_backup_size = total;
    }
    instance->compiled_arrays[0] = real->values;
    for (size_t i = 0; i < n_arrays; ++i)
        instance->compiled_arrays[i + 1] = arrays[i];
    memcpy(instance->compiled_saved, saved, (n_arrays + 1) * sizeof *saved);
    instance->n_compiled_arrays = n_arrays + 1;
    *(void **)&instance->compiled = function;
    return 0;
}

/* the compiled step of fmi2DoStep: 1 if it took the step, else 0 with every saved value back */
static int take_compiled_step(Instance *instance, double t, double h)
{
    double *backup = instance->compiled_backup;
    size_t n = instance->n_compiled_arrays;
    for (size_t i = 0; i < n; ++i) {
        memcpy(backup, instance->compiled_arrays[i], instance->compiled_saved[i] * sizeof *backup);
        backup += instance->compiled_saved[i];
    }
    if (instance->compiled(instance->compiled_arrays, t, h) == 1) {
        instance->compiled_since_resume = 1;
        return 1;
    }
    backup = instance->compiled_backup;
    for (size_t i = 0; i < n; ++i) {
        memcpy(instance->compiled_arrays[i], backup, instance->compiled_saved[i] * sizeof *backup);
        backup += instance->compiled_saved[i];
    }
    return 0;
}

/* The values of one type's store (for the slave's doStep), NULL outside a call. */
API void *pamcosim_store(int type)
{
    return current_call != NULL && type >= 0 && type < N_TYPES ? current_call->store[type].values : NULL;
}

/* ------------------------------------------------------------------ FMI 2.0 */

API const char *fmi2GetTypesPlatform(void)
{
    return fmi2TypesPlatform;
}

API const char *fmi2GetVersion(void)
{
    return fmi2Version;
}

API fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                                  fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                                  fmi2Boolean visible, fmi2Boolean loggingOn)
{
    pthread_once(&backend_once, load_backend);
    if (backend_problem[0] != '\0') {
        if (functions != NULL && functions->logger != NULL)
            functions->logger(functions->componentEnvironment, instanceName, fmi2Error, "logStatusError",
                              "%s", backend_problem);
        return NULL;
    }
    Instance *instance = calloc(1, sizeof *instance);
    if (instance == NULL)
        return NULL;
    if (functions != NULL)
        instance->host = *functions;
    instance->name = strdup(instanceName != NULL ? instanceName : "");
    Instance *outer = current_call;
    current_call = instance;
    keep_thread_state();
    instance->inner = backend.instantiate(instanceName, fmuType, fmuGUID, fmuResourceLocation, functions,
                                          visible, loggingOn);
    current_call = outer;
    keep_thread_state(); /* the first instantiate of a process has just started Python */
    if (instance->inner == NULL) {
        detach(instance);
        free(instance->name);
        free(instance);
        return NULL;
    }
    return instance;
}

API void fmi2FreeInstance(fmi2Component c)
{
    Instance *instance = (Instance *)c;
    if (instance == NULL)
        return;
    keep_thread_state();
    Instance *outer = current_call;
    current_call = instance;
    backend.free_instance(instance->inner);
    current_call = outer;
    detach(instance);
    free(instance->name);
    free(instance);
}

API fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                                   const fmi2String categories[])
{
    FORWARD(c, backend.set_debug_logging(inner, loggingOn, nCategories, categories), 0, 0);
}

API fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                                   fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    FORWARD(c, backend.setup_experiment(inner, toleranceDefined, tolerance, startTime, stopTimeDefined,
                                        stopTime), 1, 1);
}

API fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    FORWARD(c, backend.enter_initialization_mode(inner), 1, 1);
}

API fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    FORWARD(c, backend.exit_initialization_mode(inner), 1, 1);
}

API fmi2Status fmi2Terminate(fmi2Component c)
{
    FORWARD(c, backend.terminate(inner), 1, 1);
}

/* pythonfmu's reset creates a new Python slave, which attaches a store of its own */
API fmi2Status fmi2Reset(fmi2Component c)
{
    if (c != NULL)
        detach((Instance *)c);
    FORWARD(c, backend.reset(inner), 0, 0);
}

/* the getters: from the store when it holds every reference, else through the slave */
API fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{
    SERVE_GET(c, REAL, double, vr, nvr, value);
    FORWARD(c, backend.get_real(inner, vr, nvr, value), 1, 0);
}

/* write Real inputs into the store when every reference is one, else set them through the slave */
API fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[])
{
    Instance *instance = (Instance *)c;
    if (instance != NULL && instance->n_references != 0 && (nvr == 0 || (vr != NULL && value != NULL))) {
        const Store *real = &instance->store[REAL];
        size_t i = 0;
        while (i < nvr && vr[i] < instance->n_references && real->slot[vr[i]] >= 0
               && (size_t)real->slot[vr[i]] < real->n_inputs)
            ++i;
        if (i == nvr) {
            double *values = real->values;
            for (i = 0; i < nvr; ++i)
                values[real->slot[vr[i]]] = value[i];
            instance->inputs_pending = instance->inputs_pending || nvr > 0;
            return fmi2OK;
        }
    }
    FORWARD(c, backend.set_real(inner, vr, nvr, value), 1, 1);
}

API fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[])
{
    SERVE_GET(c, INTEGER, fmi2Integer, vr, nvr, value);
    FORWARD(c, backend.get_integer(inner, vr, nvr, value), 1, 0);
}

API fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[])
{
    SERVE_GET(c, BOOLEAN, fmi2Boolean, vr, nvr, value);
    FORWARD(c, backend.get_boolean(inner, vr, nvr, value), 1, 0);
}

API fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[])
{
    SERVE_GET(c, STRING, char *, vr, nvr, value);
    FORWARD(c, backend.get_string(inner, vr, nvr, value), 1, 0);
}

API fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                              const fmi2Integer value[])
{
    FORWARD(c, backend.set_integer(inner, vr, nvr, value), 1, 1);
}

API fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                              const fmi2Boolean value[])
{
    FORWARD(c, backend.set_boolean(inner, vr, nvr, value), 1, 1);
}

API fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[])
{
    FORWARD(c, backend.set_string(inner, vr, nvr, value), 1, 1);
}

API fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state)
{
    FORWARD(c, backend.get_fmu_state(inner, state), 1, 0);
}

API fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state)
{
    FORWARD(c, backend.set_fmu_state(inner, state), 0, 1);
}

API fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state)
{
    FORWARD(c, backend.free_fmu_state(inner, state), 0, 0);
}

API fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size)
{
    FORWARD(c, backend.serialized_fmu_state_size(inner, state, size), 0, 0);
}

API fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte serializedState[],
                                     size_t size)
{
    FORWARD(c, backend.serialize_fmu_state(inner, state, serializedState, size), 0, 0);
}

API fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                       fmi2FMUstate *state)
{
    FORWARD(c, backend.deserialize_fmu_state(inner, serializedState, size, state), 0, 0);
}

API fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                            size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                            size_t nKnown, const fmi2Real dvKnown[], fmi2Real dvUnknown[])
{
    FORWARD(c, backend.get_directional_derivative(inner, vUnknown_ref, nUnknown, vKnown_ref, nKnown, dvKnown,
                                                  dvUnknown), 1, 0);
}

API fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                           const fmi2Integer order[], const fmi2Real value[])
{
    FORWARD(c, backend.set_real_input_derivatives(inner, vr, nvr, order, value), 1, 1);
}

API fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                            const fmi2Integer order[], fmi2Real value[])
{
    FORWARD(c, backend.get_real_output_derivatives(inner, vr, nvr, order, value), 1, 0);
}

/* the armed compiled step takes the step if it can; else the slave reads the inputs from the
 * store and writes its outputs into it (fmus/fmu_base.py); with a step function, the step is
 * one Python call made here */
API fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                          fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    Instance *instance = (Instance *)c;
    if (instance != NULL)
        instance->inputs_pending = 0;
    if (instance != NULL && instance->compiled != NULL
        && take_compiled_step(instance, currentCommunicationPoint, communicationStepSize))
        return fmi2OK;
    if (instance != NULL && instance->step_function != NULL) {
        keep_thread_state();
        resume_slave(instance); /* the Python step arms the compiled step again if it can */
        Instance *outer = current_call;
        current_call = instance;
        instance->error_flagged = 0;
        int gil = python.gil_ensure();
        void *result = python.call_function(instance->step_function, "dd", currentCommunicationPoint,
                                            communicationStepSize);
        long code = 1; /* a Python exception: the step is refused */
        if (result != NULL) {
            code = python.as_long(result);
            python.decref(result);
        }
        if (result == NULL || code < 0) {
            python.clear_error();
            code = 1;
            instance->error_flagged = 1;
            if (instance->host.logger != NULL)
                instance->host.logger(instance->host.componentEnvironment, instance->name, fmi2Error,
                                      "logStatusError", "doStep at t = %.17g s: the slave's step raised a Python "
                                      "exception (cleared)", currentCommunicationPoint);
        }
        python.gil_release(gil);
        if (code & 2) /* pythonfmu's binary hands the logged messages to the host with any call */
            backend.get_real(instance->inner, NULL, 0, NULL);
        current_call = outer;
        return worst(code & 1 ? fmi2Discard : fmi2OK, instance);
    }
    FORWARD(c, backend.do_step(inner, currentCommunicationPoint, communicationStepSize,
                               noSetFMUStatePriorToCurrentPoint), 0, 0);
}

API fmi2Status fmi2CancelStep(fmi2Component c)
{
    FORWARD(c, backend.cancel_step(inner), 0, 0);
}

API fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{
    FORWARD(c, backend.get_status(inner, s, value), 0, 0);
}

API fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    FORWARD(c, backend.get_real_status(inner, s, value), 0, 0);
}

API fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)
{
    FORWARD(c, backend.get_integer_status(inner, s, value), 0, 0);
}

API fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{
    FORWARD(c, backend.get_boolean_status(inner, s, value), 0, 0);
}

API fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value)
{
    FORWARD(c, backend.get_string_status(inner, s, value), 0, 0);
}
