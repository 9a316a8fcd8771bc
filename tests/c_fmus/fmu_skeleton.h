/* A minimal FMI 2.0 co-simulation FMU in C: the FMI calls over typed variable arrays.
 *
 * Written for the pam-cosim tests (independent of pythonfmu: the kind of FMU a user
 * brings). A model file defines, before including this header:
 *   N_REALS, N_INTEGERS, N_BOOLEANS, N_STRINGS   number of variables of each FMI type
 *                                                (Enumerations count as Integers)
 *   REAL_CAUSALITY ... STRING_CAUSALITY          one letter per value reference:
 *                                                'p' parameter, 'i' input, 'o' output
 *   MODEL_GUID                                   (passed by the build: -DMODEL_GUID=...)
 * and implements
 *   static void model_start(Model *m);                  start values
 *   static void model_outputs(Model *m);                outputs from inputs and state
 *   static int  model_step(Model *m, double t, double h); 0, or 1 after log_error
 * Value references are 0..N-1 per type. Strings hold at most STRING_CAPACITY - 1 bytes.
 */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#define STRING_CAPACITY 256
#define AT_LEAST_ONE(n) ((n) > 0 ? (n) : 1)

typedef enum { INSTANTIATED, INITIALISING, STEPPING, TERMINATED } Phase;

typedef struct {
    double r[AT_LEAST_ONE(N_REALS)];
    fmi2Integer i[AT_LEAST_ONE(N_INTEGERS)];
    fmi2Boolean b[AT_LEAST_ONE(N_BOOLEANS)];
    char s[AT_LEAST_ONE(N_STRINGS)][STRING_CAPACITY];
    long steps;
    Phase phase;
    char instance_name[128];
    fmi2CallbackFunctions callbacks;
} Model;

static void log_error(Model *m, const char *format, ...) {
    char text[512];
    va_list args;
    va_start(args, format);
    vsnprintf(text, sizeof text, format, args);
    va_end(args);
    /* the text is the message itself (no format arguments: importers such as fmpy print the
     * message they get as it is), so the messages of these FMUs contain no per cent sign */
    if (m->callbacks.logger)
        m->callbacks.logger(m->callbacks.componentEnvironment, m->instance_name, fmi2Error, "logStatusError", text);
}

static void model_start(Model *m);
static void model_outputs(Model *m);
static int model_step(Model *m, double t, double h);

/* ---------------------------------------------------------------- life cycle */
const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String categories[]) {
    (void)c; (void)on; (void)n; (void)categories;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String resources,
                              const fmi2CallbackFunctions *callbacks, fmi2Boolean visible, fmi2Boolean logging) {
    (void)resources; (void)visible; (void)logging;
    if (!callbacks || !name) return NULL;
    if (type != fmi2CoSimulation || !guid || strcmp(guid, MODEL_GUID) != 0) {
        if (callbacks->logger)
            callbacks->logger(callbacks->componentEnvironment, name, fmi2Error, "logStatusError",
                              "wrong FMU type or GUID (expected " MODEL_GUID ")");
        return NULL;
    }
    Model *m = calloc(1, sizeof(Model));
    if (!m) return NULL;
    m->callbacks = *callbacks;
    snprintf(m->instance_name, sizeof m->instance_name, "%s", name);
    model_start(m);
    m->phase = INSTANTIATED;
    return m;
}

void fmi2FreeInstance(fmi2Component c) { free(c); }

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolerance_defined, fmi2Real tolerance,
                               fmi2Real start, fmi2Boolean stop_defined, fmi2Real stop) {
    (void)c; (void)tolerance_defined; (void)tolerance; (void)start; (void)stop_defined; (void)stop;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    ((Model *)c)->phase = INITIALISING;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Model *m = c;
    model_outputs(m);
    m->phase = STEPPING;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    ((Model *)c)->phase = TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    Model *m = c;
    memset(m->r, 0, sizeof m->r); memset(m->i, 0, sizeof m->i); memset(m->b, 0, sizeof m->b);
    memset(m->s, 0, sizeof m->s);
    m->steps = 0;
    model_start(m);
    m->phase = INSTANTIATED;
    return fmi2OK;
}

/* ---------------------------------------------------------------- values */
/* may the value with causality letter `causality` be set now? */
static int settable(Model *m, const char *type, fmi2ValueReference vr, char causality) {
    if (causality == 'i') return 1;
    if (causality == 'p' && m->phase != STEPPING) return 1;
    log_error(m, "%s variable %u: a%s cannot be set%s", type, vr,
              causality == 'p' ? " parameter" : "n output", causality == 'p' ? " after initialisation" : "");
    return 0;
}

#define CHECK_VR(kind, n)                                                                   \
    if (vr[k] >= (fmi2ValueReference)(n)) {                                                 \
        log_error(m, "no %s variable with value reference %u", kind, vr[k]);                \
        return fmi2Error;                                                                   \
    }

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real value[]) {
    Model *m = c;
    for (size_t k = 0; k < n; k++) { CHECK_VR("Real", N_REALS) value[k] = m->r[vr[k]]; }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer value[]) {
    Model *m = c;
    for (size_t k = 0; k < n; k++) { CHECK_VR("Integer", N_INTEGERS) value[k] = m->i[vr[k]]; }
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean value[]) {
    Model *m = c;
    for (size_t k = 0; k < n; k++) { CHECK_VR("Boolean", N_BOOLEANS) value[k] = m->b[vr[k]]; }
    return fmi2OK;
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String value[]) {
    Model *m = c;
    for (size_t k = 0; k < n; k++) { CHECK_VR("String", N_STRINGS) value[k] = m->s[vr[k]]; }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real value[]) {
    Model *m = c;
    for (size_t k = 0; k < n; k++) {
        CHECK_VR("Real", N_REALS)
        if (!settable(m, "Real", vr[k], REAL_CAUSALITY[vr[k]])) return fmi2Error;
        m->r[vr[k]] = value[k];
    }
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer value[]) {
    Model *m = c;
    for (size_t k = 0; k < n; k++) {
        CHECK_VR("Integer", N_INTEGERS)
        if (!settable(m, "Integer", vr[k], INTEGER_CAUSALITY[vr[k]])) return fmi2Error;
        m->i[vr[k]] = value[k];
    }
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean value[]) {
    Model *m = c;
    for (size_t k = 0; k < n; k++) {
        CHECK_VR("Boolean", N_BOOLEANS)
        if (!settable(m, "Boolean", vr[k], BOOLEAN_CAUSALITY[vr[k]])) return fmi2Error;
        m->b[vr[k]] = value[k] ? fmi2True : fmi2False;
    }
    return fmi2OK;
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String value[]) {
    Model *m = c;
    for (size_t k = 0; k < n; k++) {
        CHECK_VR("String", N_STRINGS)
        if (!settable(m, "String", vr[k], STRING_CAUSALITY[vr[k]])) return fmi2Error;
        if (!value[k] || strlen(value[k]) >= STRING_CAPACITY) {
            log_error(m, "String variable %u: value missing or longer than %d bytes", vr[k], STRING_CAPACITY - 1);
            return fmi2Error;
        }
        strcpy(m->s[vr[k]], value[k]);
    }
    return fmi2OK;
}

/* ---------------------------------------------------------------- stepping */
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_set_prior) {
    Model *m = c;
    (void)no_set_prior;
    if (m->phase != STEPPING) {
        log_error(m, "fmi2DoStep before initialisation");
        return fmi2Error;
    }
    if (!(h > 0)) {
        log_error(m, "communication step must be > 0, got %g", h);
        return fmi2Error;
    }
    if (model_step(m, t, h)) return fmi2Error;
    m->steps++;
    model_outputs(m);
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c) { (void)c; return fmi2Error; }

/* ---------------------------------------------------------------- not supported */
#define UNSUPPORTED(call)                                                                   \
    {                                                                                       \
        log_error((Model *)c, call " is not supported");                                    \
        return fmi2Error;                                                                   \
    }

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)s; UNSUPPORTED("fmi2GetFMUstate") }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { (void)s; UNSUPPORTED("fmi2SetFMUstate") }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)s; UNSUPPORTED("fmi2FreeFMUstate") }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) {
    (void)s; (void)n; UNSUPPORTED("fmi2SerializedFMUstateSize") }
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) {
    (void)s; (void)b; (void)n; UNSUPPORTED("fmi2SerializeFMUstate") }
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s) {
    (void)s; (void)b; (void)n; UNSUPPORTED("fmi2DeSerializeFMUstate") }
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real dv[],
                                        fmi2Real dz[]) {
    (void)u; (void)nu; (void)z; (void)nz; (void)dv; (void)dz; UNSUPPORTED("fmi2GetDirectionalDerivative") }
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr; (void)n; (void)order; (void)value; UNSUPPORTED("fmi2SetRealInputDerivatives") }
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr; (void)n; (void)order; (void)value; UNSUPPORTED("fmi2GetRealOutputDerivatives") }
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v) {
    (void)k; (void)v; UNSUPPORTED("fmi2GetStatus") }
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v) {
    (void)k; (void)v; UNSUPPORTED("fmi2GetRealStatus") }
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v) {
    (void)k; (void)v; UNSUPPORTED("fmi2GetIntegerStatus") }
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v) {
    (void)k; (void)v; UNSUPPORTED("fmi2GetBooleanStatus") }
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v) {
    (void)k; (void)v; UNSUPPORTED("fmi2GetStringStatus") }
