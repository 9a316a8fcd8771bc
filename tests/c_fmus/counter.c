/* Counter: an Integer output that counts the steps taken, `increment` per step while
 * `enabled`; a Boolean output says whether the count is odd, a String output spells the
 * count ("count 3"). No Reals. */
#define N_REALS 0
#define N_INTEGERS 2
#define N_BOOLEANS 2
#define N_STRINGS 1
#define REAL_CAUSALITY ""
#define INTEGER_CAUSALITY "op"   /* count, increment */
#define BOOLEAN_CAUSALITY "op"   /* odd, enabled */
#define STRING_CAUSALITY "o"    /* text */
#include "fmu_skeleton.h"

enum { COUNT, INCREMENT };
enum { ODD, ENABLED };

static void model_start(Model *m) {
    m->i[COUNT] = 0;
    m->i[INCREMENT] = 1;
    m->b[ODD] = fmi2False;
    m->b[ENABLED] = fmi2True;
}

static void model_outputs(Model *m) {
    m->b[ODD] = (m->i[COUNT] % 2 != 0) ? fmi2True : fmi2False;
    snprintf(m->s[0], STRING_CAPACITY, "count %d", (int)m->i[COUNT]);
}

static int model_step(Model *m, double t, double h) {
    (void)t; (void)h;
    if (m->b[ENABLED]) m->i[COUNT] += m->i[INCREMENT];
    return 0;
}
