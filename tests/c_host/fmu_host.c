/* A minimal non-Python FMI 2.0 co-simulation host: load an FMU's binary with dlopen,
 * run the call sequence, drive one Real input with a constant and print one Real output
 * per step (%.17g), so a test can compare it with fmpy's result.
 *
 * usage: fmu_host BINARY.so RESOURCE_URI GUID INPUT_VR INPUT_VALUE OUTPUT_VR STEP_SIZE N_STEPS [normal-exit]
 *
 * It leaves with _exit (see the end of main) unless the last argument is "normal-exit": then it
 * returns from main as an ordinary host does (benchmarks/host_process_exits.py counts aborts).
 */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    (void)env;
    fprintf(stderr, "[%s] %s (status %d): %s\n", category, instance, (int)status, message);
}

#define LOAD(name)                                                              \
    name##TYPE *name = (name##TYPE *)dlsym(lib, #name);                         \
    if (!name) { fprintf(stderr, "missing symbol %s\n", #name); return 2; }

int main(int argc, char **argv) {
    if (argc != 9 && !(argc == 10 && strcmp(argv[9], "normal-exit") == 0)) {
        fprintf(stderr, "usage: %s BINARY RESOURCE_URI GUID INPUT_VR INPUT_VALUE OUTPUT_VR STEP N [normal-exit]\n",
                argv[0]);
        return 2;
    }
    int normal_exit = argc == 10;
    void *lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "dlopen failed: %s\n", dlerror()); return 2; }
    LOAD(fmi2Instantiate) LOAD(fmi2SetupExperiment) LOAD(fmi2EnterInitializationMode)
    LOAD(fmi2ExitInitializationMode) LOAD(fmi2SetReal) LOAD(fmi2GetReal) LOAD(fmi2DoStep)
    LOAD(fmi2Terminate) LOAD(fmi2FreeInstance)

    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    fmi2Component c = fmi2Instantiate("c_host", fmi2CoSimulation, argv[3], argv[2], &callbacks, fmi2False, fmi2False);
    if (!c) { fprintf(stderr, "fmi2Instantiate failed\n"); return 3; }
    fmi2ValueReference in_vr = (fmi2ValueReference)strtoul(argv[4], NULL, 10);
    fmi2Real in_value = strtod(argv[5], NULL);
    fmi2ValueReference out_vr = (fmi2ValueReference)strtoul(argv[6], NULL, 10);
    fmi2Real h = strtod(argv[7], NULL);
    long n = strtol(argv[8], NULL, 10);

    if (fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) > fmi2Warning ||
        fmi2EnterInitializationMode(c) > fmi2Warning || fmi2ExitInitializationMode(c) > fmi2Warning) {
        fprintf(stderr, "initialisation failed\n");
        return 4;
    }
    for (long k = 0; k < n; ++k) {
        fmi2Real y;
        if (fmi2SetReal(c, &in_vr, 1, &in_value) > fmi2Warning || fmi2DoStep(c, k * h, h, fmi2True) > fmi2Warning ||
            fmi2GetReal(c, &out_vr, 1, &y) > fmi2Warning) {
            fprintf(stderr, "step %ld failed\n", k);
            return 5;
        }
        printf("%.17g\n", y);
    }
    fmi2Terminate(c);
    fmi2FreeInstance(c);
    /* pythonfmu finalises its embedded interpreter from a static destructor, on a worker
     * thread; with numpy/scipy/control loaded that intermittently crashes (heap corruption in
     * Py_FinalizeEx) after the run is over. A host that leaves with _exit skips it. */
    fflush(stdout);
    if (normal_exit) return 0;
    _exit(0);
}
