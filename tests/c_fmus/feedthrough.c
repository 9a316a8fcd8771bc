/* FeedThrough: one input and one output of every FMI type. At each step (and at the end
 * of initialisation) the outputs take the inputs set before:
 *   real_out = gain * real_in          ratio_out = ratio_in / 2     int_out = int_in + offset
 *   bool_out = bool_in xor invert      string_out = prefix + string_in
 *   sign     = sign of real_in (Enumeration: -1, 0, 1; sign_when_zero for 0)    steps = steps taken */
#define N_REALS 5
#define N_INTEGERS 6
#define N_BOOLEANS 3
#define N_STRINGS 3
#define REAL_CAUSALITY "iopio"    /* real_in, real_out, gain, ratio_in, ratio_out */
#define INTEGER_CAUSALITY "iopoop" /* int_in, int_out, offset, sign, steps, sign_when_zero */
#define BOOLEAN_CAUSALITY "iop"   /* bool_in, bool_out, invert */
#define STRING_CAUSALITY "iop"    /* string_in, string_out, prefix */
#include "fmu_skeleton.h"

enum { IN, OUT, PARAMETER, SIGN, STEPS };
enum { RATIO_IN = 3, RATIO_OUT = 4 };
enum { SIGN_WHEN_ZERO = 5 };

static void model_start(Model *m) {
    m->r[PARAMETER] = 1.0;
    m->i[PARAMETER] = 0;
    m->b[PARAMETER] = fmi2False;
    strcpy(m->s[PARAMETER], "got ");
    m->i[SIGN_WHEN_ZERO] = 0;
}

static void model_outputs(Model *m) {
    m->r[OUT] = m->r[PARAMETER] * m->r[IN];
    m->r[RATIO_OUT] = m->r[RATIO_IN] / 2;
    m->i[OUT] = m->i[IN] + m->i[PARAMETER];
    m->i[SIGN] = m->r[IN] == 0 ? m->i[SIGN_WHEN_ZERO] : (m->r[IN] > 0) - (m->r[IN] < 0);
    m->i[STEPS] = (fmi2Integer)m->steps;
    m->b[OUT] = (m->b[IN] != 0) != (m->b[PARAMETER] != 0);
    size_t n_prefix = strlen(m->s[PARAMETER]), n_in = strlen(m->s[IN]);
    if (n_prefix + n_in >= STRING_CAPACITY) n_in = STRING_CAPACITY - 1 - n_prefix; /* model_step refuses it */
    memcpy(m->s[OUT], m->s[PARAMETER], n_prefix);
    memcpy(m->s[OUT] + n_prefix, m->s[IN], n_in);
    m->s[OUT][n_prefix + n_in] = '\0';
}

static int model_step(Model *m, double t, double h) {
    (void)t; (void)h;
    if (m->i[SIGN_WHEN_ZERO] < -1 || m->i[SIGN_WHEN_ZERO] > 1) {
        log_error(m, "sign_when_zero must be -1, 0 or 1");
        return 1;
    }
    if (strlen(m->s[PARAMETER]) + strlen(m->s[IN]) >= STRING_CAPACITY) {
        log_error(m, "prefix + string_in is longer than %d bytes", STRING_CAPACITY - 1);
        return 1;
    }
    return 0;
}
