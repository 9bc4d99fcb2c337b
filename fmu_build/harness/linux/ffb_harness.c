/*
 * ffb_harness.c - a minimal FMI 2.0 co-simulation master in C, linked statically with the FMU
 * sources. Two uses:
 *   ffb_harness bench [method hmax jac lev tol [reps [norm]]]  time 1 s of the impulse test,
 *                                                  1 ms steps (norm: integrator_error_norm)
 *   ffb_harness full                               one full 1 s run with the defaults
 *   ffb_harness check                              run, reset, FMU state get/set and
 *                                                  (de)serialization round trips, misuse
 *                                                  cases, divergence, all methods/formulations
 * Built with -fsanitize=address,undefined by tests/test_fmu_sanitizers.py ("check" must exit 0
 * with no sanitizer report). Exit code: 0 = all expectations met.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "fmi2Functions.h"

#include "ffb_enums.h"
#include "ffb_fmu_config.h"
#include "ffb_impulse.h"
#include "ffb_model_info.h"
#include "ffb_vr.h"
#include "fmu_variables.h"

static int n_errors_logged = 0;
static int verbose = 0;
static int failures = 0;

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...)
{
    char buf[1024];
    va_list ap;
    (void)env;
    va_start(ap, message);
    vsnprintf(buf, sizeof(buf), message, ap);
    va_end(ap);
    if (status == fmi2Error || status == fmi2Discard) n_errors_logged++;
    if (verbose || status == fmi2Error || status == fmi2Discard) {
        fprintf(stderr, "[%s|%d|%s] %s\n", name, (int)status, category, buf);
    }
}

static const fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};

#define EXPECT(cond, what)                                                                    \
    do {                                                                                      \
        if (!(cond)) {                                                                        \
            fprintf(stderr, "FAILED: %s (%s:%d)\n", what, __FILE__, __LINE__);               \
            failures++;                                                                       \
        }                                                                                     \
    } while (0)

static double now(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

/* The impulse test (generated from fmu_build/reference.py). */
static void impulse(double t, double *tau)
{
    static const double rows[FFB_N_IMPULSES][4] = FFB_IMPULSES;
    int k;
    tau[0] = tau[1] = 0.0;
    for (k = 0; k < FFB_N_IMPULSES; k++) {
        if (rows[k][0] - 1e-12 <= t && t < rows[k][1] - 1e-12) {
            tau[0] += rows[k][2];
            tau[1] += rows[k][3];
        }
    }
}

/* Default (start value) of a variable, from the generated variable table. */
static double start_of(fmu_type type, fmi2ValueReference vr)
{
    const fmu_variable *v = fmu_find_variable(type, vr);
    return v ? v->start : NAN;
}

static fmi2Component new_instance(const char *name, int method, double hmax, int jac, int lev,
                                  double tol)
{
    fmi2Component c = fmi2Instantiate(name, fmi2CoSimulation, FMU_GUID, "", &callbacks,
                                      fmi2False, fmi2False);
    if (!c) return NULL;
    if (method >= 0) {
        /* tol = 0: fixed substeps (integrator_error_control = 0) */
        const fmi2ValueReference ivr[4] = {FFB_VRI_INTEGRATOR_METHOD, FFB_VRI_JACOBIAN_INTERVAL,
                                           FFB_VRI_INTEGRATOR_RESTART_LEVELS,
                                           FFB_VRI_INTEGRATOR_ERROR_CONTROL};
        const fmi2Integer iv[4] = {method, jac, lev, tol > 0.0};
        const fmi2ValueReference rvr[2] = {FFB_VR_INTEGRATOR_HMAX, FFB_VR_INTEGRATOR_TOL};
        const fmi2Real rv[2] = {hmax, tol};
        fmi2SetInteger(c, ivr, 4, iv);
        fmi2SetReal(c, rvr, tol > 0.0 ? 2 : 1, rv);
    }
    return c;
}

static int init(fmi2Component c)
{
    if (fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) != fmi2OK) return -1;
    if (fmi2EnterInitializationMode(c) != fmi2OK) return -1;
    if (fmi2ExitInitializationMode(c) != fmi2OK) return -1;
    return 0;
}

static const fmi2ValueReference out_vr[6] = {FFB_VR_Q1, FFB_VR_Q2, FFB_VR_U1, FFB_VR_U18,
                                             FFB_VR_XC, FFB_VR_YC};

/* Runs steps k0..k1-1 of the impulse test; stores outputs after each step in out (6 per row). */
static int run_steps(fmi2Component c, int k0, int k1, double dt, double *out)
{
    const fmi2ValueReference tvr[2] = {FFB_VR_TAU1, FFB_VR_TAU2};
    int k;
    for (k = k0; k < k1; k++) {
        double tau[2];
        const double t = k * dt;
        impulse(t, tau);
        if (fmi2SetReal(c, tvr, 2, tau) != fmi2OK) return -1;
        if (fmi2DoStep(c, t, dt, fmi2True) != fmi2OK) return -1;
        if (out && fmi2GetReal(c, out_vr, 6, out + 6 * (k - k0)) != fmi2OK) return -1;
    }
    return 0;
}

static int bench(int method, double hmax, int jac, int lev, double tol, int reps, int norm)
{
    const fmi2ValueReference nvr[1] = {FFB_VRI_INTEGRATOR_ERROR_NORM};
    const fmi2Integer nv[1] = {norm};
    const int n = 1000;
    double best = 1e30, q[6] = {0.0, 0.0, 0.0, 0.0, 0.0, 0.0};
    int r;
    for (r = 0; r < reps; r++) {
        fmi2Component c = new_instance("bench", method, hmax, jac, lev, tol);
        double t0, el;
        if (c && norm >= 0 && fmi2SetInteger(c, nvr, 1, nv) != fmi2OK) return 1;
        if (!c || init(c) != 0) return 1;
        t0 = now();
        if (run_steps(c, 0, n, 1e-3, NULL) != 0) return 1;
        el = now() - t0;
        if (el < best) best = el;
        fmi2GetReal(c, out_vr, 6, q);
        fmi2FreeInstance(c);
    }
    if (norm < 0) norm = (int)start_of(FMU_INTEGER, FFB_VRI_INTEGRATOR_ERROR_NORM);
    printf("method %d hmax %g jac %d restart %d tol %g norm %d: %.2f us/doStep, real-time factor "
           "%.1f, q = (%.9f, %.9f)\n",
           method, hmax, jac, lev, tol, norm, best / n * 1e6, 1.0 / best, q[0], q[1]);
    return 0;
}

static int same(const double *a, const double *b, size_t n)
{
    return memcmp(a, b, n * sizeof(double)) == 0;
}

static int check(void)
{
    const int n = 200;
    double *ref = (double *)calloc((size_t)6 * n, sizeof(double));
    double *tmp = (double *)calloc((size_t)6 * n, sizeof(double));
    fmi2Component c, d;
    fmi2FMUstate s = NULL, s2 = NULL;
    size_t sz = 0;
    fmi2Byte *buf;
    int e0;
    const fmi2ValueReference tvr[1] = {FFB_VR_TAU1};
    const fmi2ValueReference evr[1] = {FFB_VR_E};
    double v;

    /* full run, reference trajectory */
    c = new_instance("check", -1, 0, 0, 0, 0);
    EXPECT(c != NULL, "instantiate");
    EXPECT(init(c) == 0, "initialize");
    EXPECT(run_steps(c, 0, n, 1e-3, ref) == 0, "full run");
    EXPECT(isfinite(ref[6 * n - 1]), "finite outputs");
    EXPECT(fmi2Terminate(c) == fmi2OK, "terminate");

    /* reset reproduces the run bit for bit */
    EXPECT(fmi2Reset(c) == fmi2OK, "reset");
    EXPECT(init(c) == 0, "initialize after reset");
    EXPECT(run_steps(c, 0, n / 2, 1e-3, tmp) == 0, "first half");
    /* state get at the midpoint */
    EXPECT(fmi2GetFMUstate(c, &s) == fmi2OK, "get FMU state");
    EXPECT(run_steps(c, n / 2, n, 1e-3, tmp + 6 * (n / 2)) == 0, "second half");
    EXPECT(same(ref, tmp, (size_t)6 * n), "reset run equals first run");
    /* restore and repeat the second half */
    EXPECT(fmi2SetFMUstate(c, s) == fmi2OK, "set FMU state");
    EXPECT(run_steps(c, n / 2, n, 1e-3, tmp + 6 * (n / 2)) == 0, "second half again");
    EXPECT(same(ref, tmp, (size_t)6 * n), "state round trip bit for bit");
    /* serialize, deserialize into a new state, restore in another instance */
    EXPECT(fmi2SerializedFMUstateSize(c, s, &sz) == fmi2OK && sz > 0, "serialized size");
    buf = (fmi2Byte *)malloc(sz);
    EXPECT(fmi2SerializeFMUstate(c, s, buf, sz) == fmi2OK, "serialize");
    d = new_instance("check2", -1, 0, 0, 0, 0);
    EXPECT(d != NULL, "second instance");
    EXPECT(fmi2DeSerializeFMUstate(d, buf, sz, &s2) == fmi2OK, "deserialize");
    EXPECT(fmi2SetFMUstate(d, s2) == fmi2OK, "set deserialized state");
    EXPECT(run_steps(d, n / 2, n, 1e-3, tmp + 6 * (n / 2)) == 0, "second half in instance 2");
    EXPECT(same(ref, tmp, (size_t)6 * n), "serialized round trip bit for bit");
    /* corrupt / truncated serialization is refused */
    e0 = n_errors_logged;
    EXPECT(fmi2DeSerializeFMUstate(d, buf, sz - 1, &s2) == fmi2Error, "truncated state refused");
    EXPECT(n_errors_logged > e0, "truncated state logged");
    fmi2Reset(d);
    buf[0] ^= 0x55;
    EXPECT(fmi2DeSerializeFMUstate(d, buf, sz, &s2) == fmi2Error, "corrupt header refused");
    fmi2Reset(d);
    free(buf);
    EXPECT(fmi2FreeFMUstate(c, &s) == fmi2OK && s == NULL, "free state");
    EXPECT(fmi2FreeFMUstate(d, &s2) == fmi2OK && s2 == NULL, "free state 2");

    /* misuse: each must return fmi2Error and log a message */
    e0 = n_errors_logged;
    fmi2Reset(c);
    EXPECT(fmi2DoStep(c, 0.0, 1e-3, fmi2True) == fmi2Error, "doStep before init");
    fmi2Reset(c);
    EXPECT(init(c) == 0, "init");
    v = 1e11;
    EXPECT(fmi2SetReal(c, evr, 1, &v) == fmi2Error, "set fixed parameter after init");
    fmi2Reset(c);
    EXPECT(init(c) == 0, "init");
    EXPECT(fmi2DoStep(c, 0.5, 1e-3, fmi2True) == fmi2Error, "wrong communication point");
    fmi2Reset(c);
    EXPECT(init(c) == 0, "init");
    v = NAN;
    EXPECT(fmi2SetReal(c, tvr, 1, &v) == fmi2Error, "NaN input");
    fmi2Reset(c);
    v = -1.0;
    EXPECT(fmi2SetReal(c, evr, 1, &v) == fmi2OK, "E = -1 accepted before init");
    EXPECT(fmi2SetupExperiment(c, fmi2False, 0, 0, fmi2False, 0) == fmi2OK, "setup");
    EXPECT(fmi2EnterInitializationMode(c) == fmi2OK, "enter init");
    EXPECT(fmi2ExitInitializationMode(c) == fmi2Error, "E = -1 refused at init");
    fmi2Reset(c);
    {
        const fmi2ValueReference qvr[1] = {FFB_VR_Q1_START};
        v = start_of(FMU_REAL, FFB_VR_Q1_START) - 2.5; /* far outside the elbow-out mode or unassemblable */
        EXPECT(fmi2SetReal(c, qvr, 1, &v) == fmi2OK, "set q1_start");
        EXPECT(fmi2SetupExperiment(c, fmi2False, 0, 0, fmi2False, 0) == fmi2OK, "setup");
        EXPECT(fmi2EnterInitializationMode(c) == fmi2OK, "enter init");
        EXPECT(fmi2ExitInitializationMode(c) == fmi2Error, "bad start pose refused");
    }
    fmi2Reset(c);
    {
        const fmi2ValueReference lvr[1] = {FFB_VR_L2}; /* L2 */
        v = 0.05;                                           /* C cannot be reached */
        EXPECT(fmi2SetReal(c, lvr, 1, &v) == fmi2OK, "set L2");
        EXPECT(fmi2SetupExperiment(c, fmi2False, 0, 0, fmi2False, 0) == fmi2OK, "setup");
        EXPECT(fmi2EnterInitializationMode(c) == fmi2OK, "enter init");
        EXPECT(fmi2ExitInitializationMode(c) == fmi2Error, "unassemblable lengths refused");
    }
    EXPECT(fmi2Instantiate("bad", fmi2CoSimulation, "{wrong-guid}", "", &callbacks, fmi2False,
                           fmi2False) == NULL,
           "wrong GUID refused");
    EXPECT(n_errors_logged >= e0 + 8, "every misuse logged");
    /* divergence: absurd torque -> fmi2Discard, finite outputs, then reset recovers */
    fmi2Reset(c);
    EXPECT(init(c) == 0, "init");
    v = 1e6;
    EXPECT(fmi2SetReal(c, tvr, 1, &v) == fmi2OK, "absurd torque accepted (finite)");
    EXPECT(fmi2DoStep(c, 0.0, 1e-3, fmi2True) == fmi2Discard, "divergent step discarded");
    EXPECT(fmi2GetReal(c, out_vr, 6, tmp) == fmi2OK && isfinite(tmp[4]), "finite after discard");
    EXPECT(fmi2DoStep(c, 0.0, 1e-3, fmi2True) == fmi2Error, "no step after a discard");
    fmi2Reset(c);
    /* the consistent formulation and the other integrators run too */
    {
        const fmi2ValueReference ivr[3] = {FFB_VRI_FORMULATION, FFB_VRI_INTEGRATOR_METHOD,
                                           FFB_VRI_INTEGRATOR_ERROR_CONTROL};
        const fmi2ValueReference tolvr[1] = {FFB_VR_INTEGRATOR_TOL};
        const fmi2ValueReference fixvr[1] = {FFB_VR_INTEGRATOR_HMAX};
        const fmi2Real fixv[1] = {2e-4};
        const fmi2Real tolv[1] = {1e-8};
        fmi2Integer iv[3];
        int m;
        for (m = 0; m < FFB_N_METHODS; m++) {
            iv[0] = m % FFB_N_FORMS;
            iv[1] = m;
            iv[2] = 0; /* fixed substeps */
            fmi2Reset(c);
            EXPECT(fmi2SetInteger(c, ivr, 3, iv) == fmi2OK, "set formulation and method");
            EXPECT(fmi2SetReal(c, fixvr, 1, fixv) == fmi2OK, "fixed substeps");
            EXPECT(init(c) == 0, "init");
            EXPECT(run_steps(c, 0, 30, 1e-3, tmp) == 0, "run with another formulation/method");
            EXPECT(fabs(tmp[6 * 29] - ref[6 * 29]) < 1e-3, "plausible result");
        }
        /* error control */
        fmi2Reset(c);
        EXPECT(fmi2SetReal(c, tolvr, 1, tolv) == fmi2OK, "set integrator_tol");
        EXPECT(init(c) == 0, "init");
        EXPECT(run_steps(c, 0, 30, 1e-3, tmp) == 0, "error-controlled run");
        EXPECT(fabs(tmp[6 * 29] - ref[6 * 29]) < 1e-5, "error-controlled result");
    }
    fmi2FreeInstance(c);
    fmi2FreeInstance(d);
    free(ref);
    free(tmp);
    if (failures == 0) printf("check: all expectations met (%d errors logged as expected)\n",
                              n_errors_logged);
    return failures == 0 ? 0 : 1;
}

int main(int argc, char **argv)
{
    if (argc >= 2 && strcmp(argv[1], "bench") == 0) {
        const int reps = (argc >= 8) ? atoi(argv[7]) : 5;
        const int norm = (argc >= 9) ? atoi(argv[8]) : -1;
        if (argc >= 7) {
            return bench(atoi(argv[2]), atof(argv[3]), atoi(argv[4]), atoi(argv[5]),
                         atof(argv[6]), reps, norm);
        }
        return bench((int)start_of(FMU_INTEGER, FFB_VRI_INTEGRATOR_METHOD),
                     start_of(FMU_REAL, FFB_VR_INTEGRATOR_HMAX),
                     (int)start_of(FMU_INTEGER, FFB_VRI_JACOBIAN_INTERVAL),
                     (int)start_of(FMU_INTEGER, FFB_VRI_INTEGRATOR_RESTART_LEVELS),
                     start_of(FMU_REAL, FFB_VR_INTEGRATOR_TOL), reps, -1);
    }
    if (argc >= 2 && strcmp(argv[1], "full") == 0) {
        /* one full 1 s impulse run with the default settings */
        fmi2Component c = new_instance("full", -1, 0, 0, 0, 0);
        double *out = (double *)calloc(6 * 1000, sizeof(double));
        int rc = (c && init(c) == 0 && run_steps(c, 0, 1000, 1e-3, out) == 0) ? 0 : 1;
        if (rc == 0 && !isfinite(out[6 * 999])) rc = 1;
        if (c) {
            fmi2Terminate(c);
            fmi2FreeInstance(c);
        }
        printf("full run: q = (%.9f, %.9f) rc = %d\n", out[6 * 999], out[6 * 999 + 1], rc);
        free(out);
        return rc;
    }
    if (argc >= 2 && strcmp(argv[1], "check") == 0) {
        verbose = argc >= 3;
        return check();
    }
    fprintf(stderr, "usage: %s bench [method hmax jac lev tol [reps [norm]]] | full | check [-v]\n", argv[0]);
    return 2;
}
