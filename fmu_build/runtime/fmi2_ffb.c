/*
 * fmi2_ffb.c - FMI 2.0 co-simulation interface of the flexible five-bar FMU.
 *
 * Hand-written runtime around the CasADi-generated model (ffb_model.c, see INTERFACE.md):
 *   - an explicit state machine (FMI 2.0 standard, section 4.2.4): every call checks the
 *     instance state and its arguments, and reports misuse through the logger and fmi2Error;
 *   - parameters validated at fmi2ExitInitializationMode (positive physical constants,
 *     assemblable start pose in the elbow-out working mode, positive definite mass matrix);
 *   - fmi2DoStep integrates with the linearly implicit integrator of ffb_integrator.c; a
 *     divergent step returns fmi2Discard with the state of the last good substep;
 *   - FMU state get/set/free and (de)serialization with a versioned, size-checked header.
 * No global mutable state: all data live in the instance, allocated with the master's
 * allocateMemory callback, so any number of instances can coexist in one process.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#include "fmi2Functions.h"

#include "ffb_fmu_config.h"
#include "ffb_integrator.h"
#include "ffb_linalg.h"
#include "ffb_model_glue.h"
#include "ffb_vr.h"

/* ---------------------------------------------------------------- instance data */

enum {
    PH_INSTANTIATED = 1 << 0,
    PH_INIT = 1 << 1,
    PH_STEP = 1 << 2,
    PH_TERMINATED = 1 << 3,
    PH_ERROR = 1 << 4,
    PH_FATAL = 1 << 5
};

#define PH_ANY_ALIVE (PH_INSTANTIATED | PH_INIT | PH_STEP | PH_TERMINATED | PH_ERROR)

enum { CAT_ERROR = 1u << 0, CAT_DISCARD = 1u << 1, CAT_WARNING = 1u << 2, CAT_CALLS = 1u << 3 };

static const char *const ffb_categories[] = {"logStatusError", "logStatusDiscard",
                                             "logStatusWarning", "logCalls"};
#define FFB_N_CATEGORIES 4

#define FFB_NAMELEN 256
#define FFB_MSGLEN 512
#define FFB_STATE_MAGIC 0x46464253u /* "FFBS" */
#define FFB_SERIAL_VERSION 1u
#define FFB_SERIAL_TAG "FFB-FMU-STATE"

/* Everything that makes up the simulation state: plain data, copied as a whole by
 * fmi2GetFMUstate and written byte for byte by fmi2SerializeFMUstate. */
typedef struct {
    int phase;
    double time;
    double start_time;
    double stop_time;
    int stop_time_defined;
    double x[FFB_NX];
    double tau[2];
    double p[FFB_NP];
    double start[4]; /* q1_start, q2_start, qd1_start, qd2_start */
    int formulation;
    int discarded;
    double last_successful_time;
    ffb_integ_state integ;
} ffb_sim;

typedef struct {
    fmi2CallbackFunctions cb;
    char name[FFB_NAMELEN];
    fmi2Boolean logging_on;
    unsigned cats;
    ffb_sim s;
    ffb_integ_scratch sc;
    ffb_model_work mw;
    double Ms[FFB_NZ * FFB_NZ];
    double acc[FFB_NZ];
} ffb_instance;

typedef struct {
    unsigned magic;
    ffb_sim s;
} ffb_saved_state;

static const double ffb_p_default[FFB_NP] = FFB_P_DEFAULTS;
static const char *const ffb_p_names[FFB_NP] = FFB_P_NAMES;

/* ---------------------------------------------------------------- logging */

/* Formats the message and hands it to the logger as the format itself with '%' doubled:
 * printf-style loggers print it unchanged, and loggers that cannot read C varargs (e.g. Python
 * ctypes callbacks) still receive the full text. */
static void ffb_emit(const fmi2CallbackFunctions *cb, const char *name, fmi2Status st,
                     const char *cat, const char *fmt, va_list ap)
{
    char buf[FFB_MSGLEN];
    char esc[2 * FFB_MSGLEN];
    size_t i, j;
    if (!cb || !cb->logger) return;
    vsnprintf(buf, sizeof(buf), fmt, ap);
    for (i = 0, j = 0; buf[i] != '\0' && j + 2 < sizeof(esc); i++) {
        if (buf[i] == '%') esc[j++] = '%';
        esc[j++] = buf[i];
    }
    esc[j] = '\0';
    cb->logger(cb->componentEnvironment, name, st, cat, esc);
}

/* Logging before an instance exists (fmi2Instantiate failures): always an error. */
static void ffb_log_early(const fmi2CallbackFunctions *cb, const char *name, const char *fmt,
                          ...)
{
    va_list ap;
    va_start(ap, fmt);
    ffb_emit(cb, name, fmi2Error, "logStatusError", fmt, ap);
    va_end(ap);
}

static void ffb_log(ffb_instance *in, fmi2Status st, unsigned cat, const char *fmt, ...)
{
    va_list ap;
    const char *cname;
    int always = (st == fmi2Error || st == fmi2Fatal || st == fmi2Discard);
    if (!in || !in->cb.logger) return;
    if (!always && !(in->logging_on && (in->cats & cat))) return;
    switch (cat) {
    case CAT_ERROR: cname = ffb_categories[0]; break;
    case CAT_DISCARD: cname = ffb_categories[1]; break;
    case CAT_WARNING: cname = ffb_categories[2]; break;
    default: cname = ffb_categories[3]; break;
    }
    va_start(ap, fmt);
    ffb_emit(&in->cb, in->name, st, cname, fmt, ap);
    va_end(ap);
}

/* Logs an error, puts the instance into the error state and returns fmi2Error. */
static fmi2Status ffb_fail(ffb_instance *in, const char *fn, const char *fmt, ...)
{
    char buf[FFB_MSGLEN];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof(buf), fmt, ap);
    va_end(ap);
    ffb_log(in, fmi2Error, CAT_ERROR, "%s: %s", fn, buf);
    if (in->s.phase != PH_FATAL) in->s.phase = PH_ERROR;
    return fmi2Error;
}

static const char *ffb_phase_name(int ph)
{
    switch (ph) {
    case PH_INSTANTIATED: return "instantiated";
    case PH_INIT: return "initializationMode";
    case PH_STEP: return "slaveInitialized";
    case PH_TERMINATED: return "terminated";
    case PH_ERROR: return "error";
    case PH_FATAL: return "fatal";
    default: return "unknown";
    }
}

/* Checks the instance pointer and its state. Returns 1 when the call may proceed. */
static int ffb_allowed(ffb_instance *in, const char *fn, int mask)
{
    if (!in) return 0;
    if (!(in->s.phase & mask)) {
        ffb_fail(in, fn, "not allowed in state '%s'", ffb_phase_name(in->s.phase));
        return 0;
    }
    ffb_log(in, fmi2OK, CAT_CALLS, "%s", fn);
    return 1;
}

static int ffb_nonnull(ffb_instance *in, const char *fn, size_t n, const void *vr,
                       const void *value)
{
    if (n > 0 && (vr == NULL || value == NULL)) {
        ffb_fail(in, fn, "NULL value reference or value array for %lu variables",
                 (unsigned long)n);
        return 0;
    }
    return 1;
}

/* ---------------------------------------------------------------- defaults, validation */

static void ffb_set_defaults(ffb_sim *s)
{
    memset(s, 0, sizeof(*s));
    s->phase = PH_INSTANTIATED;
    memcpy(s->p, ffb_p_default, sizeof(s->p));
    s->start[0] = FFB_START_Q1;
    s->start[1] = FFB_START_Q2;
    s->start[2] = 0.0;
    s->start[3] = 0.0;
    s->formulation = FFB_DEFAULT_FORMULATION;
    ffb_integ_state_init(&s->integ, FFB_DEFAULT_METHOD, FFB_DEFAULT_HMAX,
                         FFB_DEFAULT_JAC_INTERVAL, FFB_DEFAULT_RESTART_LEVELS,
                         FFB_DEFAULT_RESTART_DTAU);
    s->integ.tol = FFB_DEFAULT_TOL;
    s->integ.hmin = FFB_DEFAULT_HMIN;
}

static void ffb_state_from_starts(ffb_sim *s)
{
    memset(s->x, 0, sizeof(s->x));
    s->x[FFB_NU] = s->start[2];
    s->x[FFB_NU + 1] = s->start[3];
    s->x[FFB_NZ + FFB_NU] = s->start[0];
    s->x[FFB_NZ + FFB_NU + 1] = s->start[1];
}

/* Full check of parameters and start values; on failure logs and returns fmi2Error. */
static fmi2Status ffb_validate(ffb_instance *in, const char *fn)
{
    ffb_sim *s = &in->s;
    double chk[3];
    int k, rc;
    for (k = 0; k < FFB_NP; k++) {
        if (!isfinite(s->p[k])) {
            return ffb_fail(in, fn, "parameter %s = %g is not finite", ffb_p_names[k], s->p[k]);
        }
    }
    for (k = 0; k < 10; k++) { /* E, J, a, b, m, L1..L5 */
        if (!(s->p[k] > 0.0)) {
            return ffb_fail(in, fn, "parameter %s = %g must be positive", ffb_p_names[k],
                            s->p[k]);
        }
    }
    for (k = 10; k < 12; k++) { /* alpha, beta */
        if (s->p[k] < 0.0) {
            return ffb_fail(in, fn, "damping parameter %s = %g must not be negative",
                            ffb_p_names[k], s->p[k]);
        }
    }
    for (k = 0; k < 4; k++) {
        if (!isfinite(s->start[k])) {
            return ffb_fail(in, fn, "start value %d (%g) is not finite", k, s->start[k]);
        }
    }
    if (s->formulation != FFB_FORM_ERLS && s->formulation != FFB_FORM_CONSISTENT) {
        return ffb_fail(in, fn, "formulation = %d: must be 0 (erls) or 1 (consistent)",
                        s->formulation);
    }
    if (!ffb_method_name(s->integ.method)) {
        return ffb_fail(in, fn, "integrator_method = %d is unknown (0..%d)", s->integ.method,
                        FFB_N_METHODS - 1);
    }
    if (!(s->integ.hmax > 0.0) || !isfinite(s->integ.hmax)) {
        return ffb_fail(in, fn, "integrator_hmax = %g must be positive", s->integ.hmax);
    }
    if (s->integ.jac_interval < 0) {
        return ffb_fail(in, fn, "jacobian_interval = %d must be >= 0", s->integ.jac_interval);
    }
    if (s->integ.restart_levels < 0 || s->integ.restart_levels > 20) {
        return ffb_fail(in, fn, "integrator_restart_levels = %d must be in 0..20",
                        s->integ.restart_levels);
    }
    if (!(s->integ.tol >= 0.0)) {
        return ffb_fail(in, fn, "integrator_tol = %g must be >= 0", s->integ.tol);
    }
    if (!(s->integ.hmin >= 0.0)) {
        return ffb_fail(in, fn, "integrator_hmin = %g must be >= 0", s->integ.hmin);
    }
    if (s->integ.tol > 0.0 && s->integ.method != FFB_METHOD_RODAS4 &&
        s->integ.method != FFB_METHOD_RODAS5P && s->integ.method != FFB_METHOD_RODAS4_DAE &&
        s->integ.method != FFB_METHOD_RODAS5P_DAE) {
        return ffb_fail(in, fn, "integrator_tol > 0 (error control) needs a RODAS method (2..5)");
    }
    if (!(s->integ.restart_dtau >= 0.0)) {
        return ffb_fail(in, fn, "integrator_restart_dtau = %g must be >= 0",
                        s->integ.restart_dtau);
    }
    if (ffb_eval_assembly(&in->mw, s->start, s->p, chk) != 0 || !ffb_all_finite(chk, 3)) {
        return ffb_fail(in, fn, "assembly check failed for q_start = (%g, %g)", s->start[0],
                        s->start[1]);
    }
    if (!(chk[0] > 0.0)) {
        return ffb_fail(in, fn,
                        "the mechanism cannot be assembled at q1_start = %g rad, q2_start = %g "
                        "rad with the given lengths (L2^2 - a^2 = %g m^2 <= 0)",
                        s->start[0], s->start[1], chk[0]);
    }
    if (!(chk[1] > 0.0) || !(chk[2] < 0.0)) {
        return ffb_fail(in, fn,
                        "start pose q1_start = %g rad, q2_start = %g rad is outside the "
                        "elbow-out working mode (sB = %g must be > 0, sD = %g must be < 0)",
                        s->start[0], s->start[1], chk[1], chk[2]);
    }
    ffb_state_from_starts(s);
    rc = ffb_accelerations(&in->mw, s->formulation, s->x, s->tau, s->p, in->Ms, in->acc);
    if (rc == FFB_INTEG_MASS_NOT_SPD) {
        return ffb_fail(in, fn, "mass matrix not positive definite at the start pose");
    }
    if (rc != FFB_INTEG_OK) {
        return ffb_fail(in, fn, "model evaluation at the start pose failed (code %d)", rc);
    }
    return fmi2OK;
}

/* ---------------------------------------------------------------- variable access */

static int ffb_is_param_real(fmi2ValueReference vr)
{
    return vr < FFB_NP || (vr >= FFB_VR_Q1_START && vr <= FFB_VR_QD2_START) ||
           vr == FFB_VR_HMAX || vr == FFB_VR_RESTART_DTAU || vr == FFB_VR_TOL ||
           vr == FFB_VR_HMIN;
}

/* Reads one Real. Returns 0 on success, -1 unknown VR, -2 evaluation failure. */
static int ffb_get_real1(ffb_instance *in, fmi2ValueReference vr, double *v)
{
    ffb_sim *s = &in->s;
    if (vr < FFB_NP) { *v = s->p[vr]; return 0; }
    if (vr >= FFB_VR_U_BASE && vr < FFB_VR_U_BASE + FFB_NU) {
        *v = s->x[FFB_NZ + (vr - FFB_VR_U_BASE)];
        return 0;
    }
    if (vr >= FFB_VR_UD_BASE && vr < FFB_VR_UD_BASE + FFB_NU) {
        *v = s->x[vr - FFB_VR_UD_BASE];
        return 0;
    }
    switch (vr) {
    case FFB_VR_Q1_START: *v = s->start[0]; return 0;
    case FFB_VR_Q2_START: *v = s->start[1]; return 0;
    case FFB_VR_QD1_START: *v = s->start[2]; return 0;
    case FFB_VR_QD2_START: *v = s->start[3]; return 0;
    case FFB_VR_TAU1: *v = s->tau[0]; return 0;
    case FFB_VR_TAU2: *v = s->tau[1]; return 0;
    case FFB_VR_Q1: *v = s->x[FFB_NZ + FFB_NU]; return 0;
    case FFB_VR_Q2: *v = s->x[FFB_NZ + FFB_NU + 1]; return 0;
    case FFB_VR_U1: *v = s->x[FFB_NZ]; return 0;
    case FFB_VR_UTIP: *v = s->x[FFB_NZ + FFB_NU - 1]; return 0;
    case FFB_VR_QD1: *v = s->x[FFB_NU]; return 0;
    case FFB_VR_QD2: *v = s->x[FFB_NU + 1]; return 0;
    case FFB_VR_HMAX: *v = s->integ.hmax; return 0;
    case FFB_VR_RESTART_DTAU: *v = s->integ.restart_dtau; return 0;
    case FFB_VR_TOL: *v = s->integ.tol; return 0;
    case FFB_VR_HMIN: *v = s->integ.hmin; return 0;
    case FFB_VR_N_SUBSTEPS: *v = s->integ.n_steps; return 0;
    case FFB_VR_N_REJECTED: *v = s->integ.n_rejected; return 0;
    case FFB_VR_N_JACOBIANS: *v = s->integ.n_jac; return 0;
    case FFB_VR_XC:
    case FFB_VR_YC: {
        double xy[2];
        if (ffb_eval_outputs(&in->mw, s->x, s->p, xy) != 0 || !ffb_all_finite(xy, 2)) return -2;
        *v = xy[vr == FFB_VR_XC ? 0 : 1];
        return 0;
    }
    case FFB_VR_ENERGY:
        if (ffb_eval_energy(&in->mw, s->formulation, s->x, s->p, v) != 0 || !isfinite(*v))
            return -2;
        return 0;
    default: return -1;
    }
}

/* ---------------------------------------------------------------- common functions */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    ffb_instance *in = (ffb_instance *)c;
    size_t i;
    int k;
    if (!ffb_allowed(in, "fmi2SetDebugLogging", PH_ANY_ALIVE)) return fmi2Error;
    if (nCategories > 0 && categories == NULL) {
        return ffb_fail(in, "fmi2SetDebugLogging", "categories is NULL");
    }
    in->logging_on = loggingOn;
    if (nCategories == 0) {
        in->cats = loggingOn ? (CAT_ERROR | CAT_DISCARD | CAT_WARNING | CAT_CALLS) : 0u;
        return fmi2OK;
    }
    for (i = 0; i < nCategories; i++) {
        int found = 0;
        if (categories[i] == NULL) {
            return ffb_fail(in, "fmi2SetDebugLogging", "category %lu is NULL", (unsigned long)i);
        }
        for (k = 0; k < FFB_N_CATEGORIES; k++) {
            if (strcmp(categories[i], ffb_categories[k]) == 0) {
                if (loggingOn) in->cats |= (1u << k);
                else in->cats &= ~(1u << k);
                found = 1;
            }
        }
        if (!found) {
            return ffb_fail(in, "fmi2SetDebugLogging", "unknown log category '%s'",
                            categories[i]);
        }
    }
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn)
{
    ffb_instance *in;
    const char *name = (instanceName && instanceName[0]) ? instanceName : "?";
    (void)fmuResourceLocation;
    (void)visible;
    if (!functions || !functions->allocateMemory || !functions->freeMemory) {
        ffb_log_early(functions, name,
                      "fmi2Instantiate: allocateMemory and freeMemory callbacks are required");
        return NULL;
    }
    if (!instanceName || !instanceName[0]) {
        ffb_log_early(functions, name, "fmi2Instantiate: missing instance name");
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        ffb_log_early(functions, name, "fmi2Instantiate: %s supports co-simulation only",
                      FFB_MODEL_IDENTIFIER);
        return NULL;
    }
    if (!fmuGUID || strcmp(fmuGUID, FFB_GUID) != 0) {
        ffb_log_early(functions, name,
                      "fmi2Instantiate: wrong GUID '%s' (this binary is %s): "
                      "modelDescription.xml and binary do not belong together",
                      fmuGUID ? fmuGUID : "(null)", FFB_GUID);
        return NULL;
    }
    in = (ffb_instance *)functions->allocateMemory(1, sizeof(ffb_instance));
    if (!in) {
        ffb_log_early(functions, name, "fmi2Instantiate: out of memory");
        return NULL;
    }
    memset(in, 0, sizeof(*in));
    in->cb = *functions;
    strncpy(in->name, instanceName, FFB_NAMELEN - 1);
    in->name[FFB_NAMELEN - 1] = '\0';
    in->logging_on = loggingOn;
    in->cats = loggingOn ? (CAT_ERROR | CAT_DISCARD | CAT_WARNING | CAT_CALLS) : 0u;
    in->sc.tab_method = -1;
    if (ffb_model_work_init(&in->mw, functions->allocateMemory, functions->freeMemory) != 0) {
        ffb_log_early(functions, name,
                      "fmi2Instantiate: out of memory for the model work arrays");
        functions->freeMemory(in);
        return NULL;
    }
    ffb_set_defaults(&in->s);
    ffb_log(in, fmi2OK, CAT_CALLS, "fmi2Instantiate: %s (NU = %d, NZ = %d)", FFB_MODEL_IDENTIFIER,
            FFB_NU, FFB_NZ);
    return (fmi2Component)in;
}

void fmi2FreeInstance(fmi2Component c)
{
    ffb_instance *in = (ffb_instance *)c;
    fmi2CallbackFreeMemory fr;
    if (!in) return;
    ffb_log(in, fmi2OK, CAT_CALLS, "fmi2FreeInstance");
    fr = in->cb.freeMemory;
    ffb_model_work_free(&in->mw);
    fr(in);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    ffb_instance *in = (ffb_instance *)c;
    static const char fn[] = "fmi2SetupExperiment";
    if (!ffb_allowed(in, fn, PH_INSTANTIATED)) return fmi2Error;
    if (!isfinite(startTime)) return ffb_fail(in, fn, "startTime %g is not finite", startTime);
    if (stopTimeDefined && (!isfinite(stopTime) || stopTime < startTime)) {
        return ffb_fail(in, fn, "stopTime %g is invalid (startTime %g)", stopTime, startTime);
    }
    if (toleranceDefined) {
        ffb_log(in, fmi2OK, CAT_CALLS,
                "%s: tolerance %g ignored, the integrator is set by integrator_* parameters", fn,
                tolerance);
    }
    in->s.start_time = startTime;
    in->s.time = startTime;
    in->s.stop_time_defined = stopTimeDefined ? 1 : 0;
    in->s.stop_time = stopTimeDefined ? stopTime : 0.0;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    ffb_instance *in = (ffb_instance *)c;
    if (!ffb_allowed(in, "fmi2EnterInitializationMode", PH_INSTANTIATED)) return fmi2Error;
    in->s.phase = PH_INIT;
    ffb_state_from_starts(&in->s);
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    ffb_instance *in = (ffb_instance *)c;
    static const char fn[] = "fmi2ExitInitializationMode";
    if (!ffb_allowed(in, fn, PH_INIT)) return fmi2Error;
    if (ffb_validate(in, fn) != fmi2OK) return fmi2Error;
    ffb_state_from_starts(&in->s);
    in->s.time = in->s.start_time;
    in->s.last_successful_time = in->s.time;
    in->s.discarded = 0;
    ffb_integ_invalidate(&in->s.integ);
    in->s.phase = PH_STEP;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c)
{
    ffb_instance *in = (ffb_instance *)c;
    if (!ffb_allowed(in, "fmi2Terminate", PH_STEP)) return fmi2Error;
    in->s.phase = PH_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c)
{
    ffb_instance *in = (ffb_instance *)c;
    if (!ffb_allowed(in, "fmi2Reset", PH_ANY_ALIVE)) return fmi2Error;
    ffb_set_defaults(&in->s);
    in->sc.tab_method = -1;
    return fmi2OK;
}

/* ---------------------------------------------------------------- get / set */

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[])
{
    ffb_instance *in = (ffb_instance *)c;
    static const char fn[] = "fmi2GetReal";
    size_t i;
    if (!ffb_allowed(in, fn, PH_INIT | PH_STEP | PH_TERMINATED | PH_ERROR)) return fmi2Error;
    if (!ffb_nonnull(in, fn, nvr, vr, value)) return fmi2Error;
    if (in->s.phase == PH_INIT) ffb_state_from_starts(&in->s);
    for (i = 0; i < nvr; i++) {
        const int rc = ffb_get_real1(in, vr[i], &value[i]);
        if (rc == -1) return ffb_fail(in, fn, "unknown Real value reference %u", vr[i]);
        if (rc == -2) {
            return ffb_fail(in, fn,
                            "value reference %u cannot be evaluated (non-finite result; check "
                            "lengths and start pose)",
                            vr[i]);
        }
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[])
{
    ffb_instance *in = (ffb_instance *)c;
    static const char fn[] = "fmi2GetInteger";
    size_t i;
    if (!ffb_allowed(in, fn, PH_INIT | PH_STEP | PH_TERMINATED | PH_ERROR)) return fmi2Error;
    if (!ffb_nonnull(in, fn, nvr, vr, value)) return fmi2Error;
    for (i = 0; i < nvr; i++) {
        switch (vr[i]) {
        case FFB_VR_FORMULATION: value[i] = in->s.formulation; break;
        case FFB_VR_METHOD: value[i] = in->s.integ.method; break;
        case FFB_VR_JAC_INTERVAL: value[i] = in->s.integ.jac_interval; break;
        case FFB_VR_RESTART_LEVELS: value[i] = in->s.integ.restart_levels; break;
        default: return ffb_fail(in, fn, "unknown Integer value reference %u", vr[i]);
        }
    }
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[])
{
    ffb_instance *in = (ffb_instance *)c;
    static const char fn[] = "fmi2GetBoolean";
    if (!ffb_allowed(in, fn, PH_INIT | PH_STEP | PH_TERMINATED | PH_ERROR)) return fmi2Error;
    if (!ffb_nonnull(in, fn, nvr, vr, value)) return fmi2Error;
    if (nvr > 0) return ffb_fail(in, fn, "unknown Boolean value reference %u", vr[0]);
    return fmi2OK;
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[])
{
    ffb_instance *in = (ffb_instance *)c;
    static const char fn[] = "fmi2GetString";
    if (!ffb_allowed(in, fn, PH_INIT | PH_STEP | PH_TERMINATED | PH_ERROR)) return fmi2Error;
    if (!ffb_nonnull(in, fn, nvr, vr, value)) return fmi2Error;
    if (nvr > 0) return ffb_fail(in, fn, "unknown String value reference %u", vr[0]);
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[])
{
    ffb_instance *in = (ffb_instance *)c;
    static const char fn[] = "fmi2SetReal";
    size_t i;
    if (!ffb_allowed(in, fn, PH_INSTANTIATED | PH_INIT | PH_STEP)) return fmi2Error;
    if (!ffb_nonnull(in, fn, nvr, vr, value)) return fmi2Error;
    /* check everything first so that a rejected call changes nothing */
    for (i = 0; i < nvr; i++) {
        const fmi2ValueReference r = vr[i];
        if (r == FFB_VR_TAU1 || r == FFB_VR_TAU2) {
            if (!isfinite(value[i])) {
                return ffb_fail(in, fn, "input %s = %g is not finite",
                                r == FFB_VR_TAU1 ? "tau1" : "tau2", value[i]);
            }
        } else if (ffb_is_param_real(r)) {
            if (in->s.phase == PH_STEP) {
                return ffb_fail(in, fn,
                                "value reference %u is a fixed parameter and cannot be set "
                                "after initialization",
                                r);
            }
            if (!isfinite(value[i])) {
                return ffb_fail(in, fn, "parameter (value reference %u) = %g is not finite", r,
                                value[i]);
            }
        } else {
            double dummy;
            if (ffb_get_real1(in, r, &dummy) == -1) {
                return ffb_fail(in, fn, "unknown Real value reference %u", r);
            }
            return ffb_fail(in, fn,
                            "value reference %u is an output or state and cannot be set", r);
        }
    }
    for (i = 0; i < nvr; i++) {
        const fmi2ValueReference r = vr[i];
        if (r < FFB_NP) {
            in->s.p[r] = value[i];
        } else if (r >= FFB_VR_Q1_START && r <= FFB_VR_QD2_START) {
            in->s.start[r - FFB_VR_Q1_START] = value[i];
        } else if (r == FFB_VR_HMAX) {
            in->s.integ.hmax = value[i];
        } else if (r == FFB_VR_RESTART_DTAU) {
            in->s.integ.restart_dtau = value[i];
        } else if (r == FFB_VR_TOL) {
            in->s.integ.tol = value[i];
        } else if (r == FFB_VR_HMIN) {
            in->s.integ.hmin = value[i];
        } else if (r == FFB_VR_TAU1) {
            in->s.tau[0] = value[i];
        } else if (r == FFB_VR_TAU2) {
            in->s.tau[1] = value[i];
        }
        if (r != FFB_VR_TAU1 && r != FFB_VR_TAU2) ffb_integ_invalidate(&in->s.integ);
    }
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[])
{
    ffb_instance *in = (ffb_instance *)c;
    static const char fn[] = "fmi2SetInteger";
    size_t i;
    if (!ffb_allowed(in, fn, PH_INSTANTIATED | PH_INIT | PH_STEP)) return fmi2Error;
    if (!ffb_nonnull(in, fn, nvr, vr, value)) return fmi2Error;
    for (i = 0; i < nvr; i++) {
        const fmi2ValueReference r = vr[i];
        if (r != FFB_VR_FORMULATION && r != FFB_VR_METHOD && r != FFB_VR_JAC_INTERVAL &&
            r != FFB_VR_RESTART_LEVELS) {
            return ffb_fail(in, fn, "unknown Integer value reference %u", r);
        }
        if (in->s.phase == PH_STEP) {
            return ffb_fail(in, fn,
                            "Integer value reference %u is a fixed parameter and cannot be set "
                            "after initialization",
                            r);
        }
        if (r == FFB_VR_FORMULATION && value[i] != 0 && value[i] != 1) {
            return ffb_fail(in, fn, "formulation = %d: must be 0 (erls) or 1 (consistent)",
                            value[i]);
        }
        if (r == FFB_VR_METHOD && !ffb_method_name(value[i])) {
            return ffb_fail(in, fn, "integrator_method = %d is unknown (0..%d)", value[i],
                            FFB_N_METHODS - 1);
        }
        if (r == FFB_VR_JAC_INTERVAL && value[i] < 0) {
            return ffb_fail(in, fn, "jacobian_interval = %d must be >= 0", value[i]);
        }
        if (r == FFB_VR_RESTART_LEVELS && (value[i] < 0 || value[i] > 20)) {
            return ffb_fail(in, fn, "integrator_restart_levels = %d must be in 0..20",
                            value[i]);
        }
    }
    for (i = 0; i < nvr; i++) {
        switch (vr[i]) {
        case FFB_VR_FORMULATION: in->s.formulation = value[i]; break;
        case FFB_VR_METHOD: in->s.integ.method = value[i]; break;
        case FFB_VR_RESTART_LEVELS: in->s.integ.restart_levels = value[i]; break;
        default: in->s.integ.jac_interval = value[i]; break;
        }
        ffb_integ_invalidate(&in->s.integ);
    }
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[])
{
    ffb_instance *in = (ffb_instance *)c;
    static const char fn[] = "fmi2SetBoolean";
    if (!ffb_allowed(in, fn, PH_INSTANTIATED | PH_INIT | PH_STEP)) return fmi2Error;
    if (!ffb_nonnull(in, fn, nvr, vr, value)) return fmi2Error;
    if (nvr > 0) return ffb_fail(in, fn, "unknown Boolean value reference %u", vr[0]);
    return fmi2OK;
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[])
{
    ffb_instance *in = (ffb_instance *)c;
    static const char fn[] = "fmi2SetString";
    if (!ffb_allowed(in, fn, PH_INSTANTIATED | PH_INIT | PH_STEP)) return fmi2Error;
    if (!ffb_nonnull(in, fn, nvr, vr, value)) return fmi2Error;
    if (nvr > 0) return ffb_fail(in, fn, "unknown String value reference %u", vr[0]);
    return fmi2OK;
}

/* ---------------------------------------------------------------- FMU state */

#define PH_STATE_OK (PH_INSTANTIATED | PH_INIT | PH_STEP | PH_TERMINATED | PH_ERROR)

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    ffb_instance *in = (ffb_instance *)c;
    static const char fn[] = "fmi2GetFMUstate";
    ffb_saved_state *st;
    if (!ffb_allowed(in, fn, PH_STATE_OK)) return fmi2Error;
    if (!FMUstate) return ffb_fail(in, fn, "FMUstate pointer is NULL");
    st = (ffb_saved_state *)*FMUstate;
    if (st == NULL) {
        st = (ffb_saved_state *)in->cb.allocateMemory(1, sizeof(ffb_saved_state));
        if (!st) return ffb_fail(in, fn, "out of memory");
    } else if (st->magic != FFB_STATE_MAGIC) {
        return ffb_fail(in, fn, "the FMUstate to overwrite was not created by this FMU");
    }
    st->magic = FFB_STATE_MAGIC;
    memcpy(&st->s, &in->s, sizeof(ffb_sim));
    *FMUstate = (fmi2FMUstate)st;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate)
{
    ffb_instance *in = (ffb_instance *)c;
    static const char fn[] = "fmi2SetFMUstate";
    const ffb_saved_state *st = (const ffb_saved_state *)FMUstate;
    if (!ffb_allowed(in, fn, PH_STATE_OK)) return fmi2Error;
    if (!st) return ffb_fail(in, fn, "FMUstate is NULL");
    if (st->magic != FFB_STATE_MAGIC) {
        return ffb_fail(in, fn, "FMUstate was not created by this FMU");
    }
    memcpy(&in->s, &st->s, sizeof(ffb_sim));
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    ffb_instance *in = (ffb_instance *)c;
    static const char fn[] = "fmi2FreeFMUstate";
    ffb_saved_state *st;
    if (!ffb_allowed(in, fn, PH_STATE_OK)) return fmi2Error;
    if (!FMUstate) return ffb_fail(in, fn, "FMUstate pointer is NULL");
    st = (ffb_saved_state *)*FMUstate;
    if (st == NULL) return fmi2OK;
    if (st->magic != FFB_STATE_MAGIC) {
        return ffb_fail(in, fn, "FMUstate was not created by this FMU");
    }
    st->magic = 0u;
    in->cb.freeMemory(st);
    *FMUstate = NULL;
    return fmi2OK;
}

/* Serialized layout: tag (16 bytes, zero padded), version, state size, NX, NP (uint32 each),
 * GUID (64 bytes, zero padded), then the raw ffb_sim. */
#define FFB_SER_TAGLEN 16
#define FFB_SER_GUIDLEN 64
#define FFB_SER_HEADER (FFB_SER_TAGLEN + 4 * 4 + FFB_SER_GUIDLEN)
#define FFB_SER_SIZE (FFB_SER_HEADER + sizeof(ffb_sim))

static void ffb_put_u32(fmi2Byte *p, unsigned long v)
{
    p[0] = (fmi2Byte)(v & 0xffu);
    p[1] = (fmi2Byte)((v >> 8) & 0xffu);
    p[2] = (fmi2Byte)((v >> 16) & 0xffu);
    p[3] = (fmi2Byte)((v >> 24) & 0xffu);
}

static unsigned long ffb_get_u32(const fmi2Byte *p)
{
    const unsigned char *u = (const unsigned char *)p;
    return (unsigned long)u[0] | ((unsigned long)u[1] << 8) | ((unsigned long)u[2] << 16) |
           ((unsigned long)u[3] << 24);
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size)
{
    ffb_instance *in = (ffb_instance *)c;
    static const char fn[] = "fmi2SerializedFMUstateSize";
    const ffb_saved_state *st = (const ffb_saved_state *)FMUstate;
    if (!ffb_allowed(in, fn, PH_STATE_OK)) return fmi2Error;
    if (!st || st->magic != FFB_STATE_MAGIC) {
        return ffb_fail(in, fn, "FMUstate is NULL or was not created by this FMU");
    }
    if (!size) return ffb_fail(in, fn, "size pointer is NULL");
    *size = FFB_SER_SIZE;
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate,
                                 fmi2Byte serializedState[], size_t size)
{
    ffb_instance *in = (ffb_instance *)c;
    static const char fn[] = "fmi2SerializeFMUstate";
    const ffb_saved_state *st = (const ffb_saved_state *)FMUstate;
    fmi2Byte *p = serializedState;
    if (!ffb_allowed(in, fn, PH_STATE_OK)) return fmi2Error;
    if (!st || st->magic != FFB_STATE_MAGIC) {
        return ffb_fail(in, fn, "FMUstate is NULL or was not created by this FMU");
    }
    if (!serializedState) return ffb_fail(in, fn, "serializedState is NULL");
    if (size < FFB_SER_SIZE) {
        return ffb_fail(in, fn, "buffer of %lu bytes is too small (%lu needed)",
                        (unsigned long)size, (unsigned long)FFB_SER_SIZE);
    }
    memset(p, 0, FFB_SER_HEADER);
    memcpy(p, FFB_SERIAL_TAG, strlen(FFB_SERIAL_TAG));
    p += FFB_SER_TAGLEN;
    ffb_put_u32(p, FFB_SERIAL_VERSION);
    ffb_put_u32(p + 4, (unsigned long)sizeof(ffb_sim));
    ffb_put_u32(p + 8, (unsigned long)FFB_NX);
    ffb_put_u32(p + 12, (unsigned long)FFB_NP);
    p += 16;
    strncpy((char *)p, FFB_GUID, FFB_SER_GUIDLEN - 1);
    p += FFB_SER_GUIDLEN;
    memcpy(p, &st->s, sizeof(ffb_sim));
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[],
                                   size_t size, fmi2FMUstate *FMUstate)
{
    ffb_instance *in = (ffb_instance *)c;
    static const char fn[] = "fmi2DeSerializeFMUstate";
    const fmi2Byte *p = serializedState;
    ffb_saved_state *st;
    char guid[FFB_SER_GUIDLEN];
    if (!ffb_allowed(in, fn, PH_STATE_OK)) return fmi2Error;
    if (!serializedState || !FMUstate) {
        return ffb_fail(in, fn, "serializedState or FMUstate pointer is NULL");
    }
    if (size != FFB_SER_SIZE) {
        return ffb_fail(in, fn, "serialized state has %lu bytes, expected %lu",
                        (unsigned long)size, (unsigned long)FFB_SER_SIZE);
    }
    if (memcmp(p, FFB_SERIAL_TAG, strlen(FFB_SERIAL_TAG)) != 0) {
        return ffb_fail(in, fn, "not a serialized %s state", FFB_MODEL_IDENTIFIER);
    }
    p += FFB_SER_TAGLEN;
    if (ffb_get_u32(p) != FFB_SERIAL_VERSION) {
        return ffb_fail(in, fn, "serialization version %lu is not supported (expected %u)",
                        ffb_get_u32(p), FFB_SERIAL_VERSION);
    }
    if (ffb_get_u32(p + 4) != (unsigned long)sizeof(ffb_sim) ||
        ffb_get_u32(p + 8) != (unsigned long)FFB_NX ||
        ffb_get_u32(p + 12) != (unsigned long)FFB_NP) {
        return ffb_fail(in, fn, "serialized state has incompatible sizes (NX = %lu, NP = %lu)",
                        ffb_get_u32(p + 8), ffb_get_u32(p + 12));
    }
    p += 16;
    memcpy(guid, p, FFB_SER_GUIDLEN);
    guid[FFB_SER_GUIDLEN - 1] = '\0';
    if (strcmp(guid, FFB_GUID) != 0) {
        return ffb_fail(in, fn, "serialized state belongs to another FMU (GUID %s)", guid);
    }
    p += FFB_SER_GUIDLEN;
    st = (ffb_saved_state *)*FMUstate;
    if (st == NULL) {
        st = (ffb_saved_state *)in->cb.allocateMemory(1, sizeof(ffb_saved_state));
        if (!st) return ffb_fail(in, fn, "out of memory");
    } else if (st->magic != FFB_STATE_MAGIC) {
        return ffb_fail(in, fn, "the FMUstate to overwrite was not created by this FMU");
    }
    st->magic = FFB_STATE_MAGIC;
    memcpy(&st->s, p, sizeof(ffb_sim));
    if (!(st->s.phase & PH_STATE_OK) || !ffb_all_finite(st->s.x, FFB_NX)) {
        in->cb.freeMemory(st);
        *FMUstate = NULL;
        return ffb_fail(in, fn, "serialized state is corrupt");
    }
    *FMUstate = (fmi2FMUstate)st;
    return fmi2OK;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown[],
                                        size_t nUnknown, const fmi2ValueReference vKnown[],
                                        size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[])
{
    ffb_instance *in = (ffb_instance *)c;
    static const char fn[] = "fmi2GetDirectionalDerivative";
    (void)vUnknown;
    (void)nUnknown;
    (void)vKnown;
    (void)nKnown;
    (void)dvKnown;
    (void)dvUnknown;
    if (!ffb_allowed(in, fn, PH_INIT | PH_STEP | PH_TERMINATED | PH_ERROR)) return fmi2Error;
    return ffb_fail(in, fn, "not supported (providesDirectionalDerivative = false)");
}

/* ---------------------------------------------------------------- co-simulation */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                       size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[])
{
    ffb_instance *in = (ffb_instance *)c;
    static const char fn[] = "fmi2SetRealInputDerivatives";
    (void)vr;
    (void)order;
    (void)value;
    if (!ffb_allowed(in, fn, PH_INSTANTIATED | PH_INIT | PH_STEP)) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    return ffb_fail(in, fn, "not supported (canInterpolateInputs = false)");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[],
                                        fmi2Real value[])
{
    ffb_instance *in = (ffb_instance *)c;
    static const char fn[] = "fmi2GetRealOutputDerivatives";
    (void)vr;
    (void)order;
    (void)value;
    if (!ffb_allowed(in, fn, PH_STEP | PH_TERMINATED | PH_ERROR)) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    return ffb_fail(in, fn, "not supported (maxOutputDerivativeOrder = 0)");
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    ffb_instance *in = (ffb_instance *)c;
    static const char fn[] = "fmi2DoStep";
    ffb_sim *s;
    double t_done = 0.0, tol;
    char msg[FFB_MSGLEN];
    int rc;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!ffb_allowed(in, fn, PH_STEP)) return fmi2Error;
    s = &in->s;
    if (s->discarded) {
        return ffb_fail(in, fn,
                        "a previous step was discarded at t = %.17g; reset the FMU or restore "
                        "an FMU state",
                        s->last_successful_time);
    }
    if (!isfinite(currentCommunicationPoint) || !isfinite(communicationStepSize)) {
        return ffb_fail(in, fn, "non-finite communication point %g or step size %g",
                        currentCommunicationPoint, communicationStepSize);
    }
    if (!(communicationStepSize > 0.0)) {
        return ffb_fail(in, fn, "communicationStepSize = %g must be > 0", communicationStepSize);
    }
    tol = 1e-9 * (1.0 + fabs(s->time));
    if (fabs(currentCommunicationPoint - s->time) > tol) {
        return ffb_fail(in, fn, "wrong communication point %.17g: the FMU is at t = %.17g",
                        currentCommunicationPoint, s->time);
    }
    if (s->stop_time_defined &&
        currentCommunicationPoint + communicationStepSize > s->stop_time + tol) {
        return ffb_fail(in, fn, "step to %.17g goes beyond the stop time %.17g",
                        currentCommunicationPoint + communicationStepSize, s->stop_time);
    }
    rc = ffb_integ_advance(&s->integ, &in->sc, &in->mw, s->formulation, s->p, s->tau, s->x,
                           communicationStepSize, &t_done, msg, sizeof(msg));
    if (rc == FFB_INTEG_BAD_SETTINGS) {
        return ffb_fail(in, fn, "%s", msg);
    }
    if (rc != FFB_INTEG_OK) {
        s->time = currentCommunicationPoint + t_done;
        s->last_successful_time = s->time;
        s->discarded = 1;
        ffb_log(in, fmi2Discard, CAT_DISCARD,
                "%s: integration failed between t = %.17g and %.17g: %s; the state stays at the "
                "last good point t = %.17g",
                fn, currentCommunicationPoint, currentCommunicationPoint + communicationStepSize,
                msg, s->time);
        return fmi2Discard;
    }
    s->time = currentCommunicationPoint + communicationStepSize;
    s->last_successful_time = s->time;
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c)
{
    ffb_instance *in = (ffb_instance *)c;
    static const char fn[] = "fmi2CancelStep";
    if (!ffb_allowed(in, fn, PH_STEP)) return fmi2Error;
    return ffb_fail(in, fn, "fmi2DoStep never returns fmi2Pending: nothing to cancel");
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{
    ffb_instance *in = (ffb_instance *)c;
    static const char fn[] = "fmi2GetStatus";
    if (!ffb_allowed(in, fn, PH_STEP | PH_TERMINATED | PH_ERROR)) return fmi2Error;
    if (!value) return ffb_fail(in, fn, "value pointer is NULL");
    if (s == fmi2DoStepStatus) {
        *value = in->s.discarded ? fmi2Discard : fmi2OK;
        return fmi2OK;
    }
    return fmi2Discard;
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    ffb_instance *in = (ffb_instance *)c;
    static const char fn[] = "fmi2GetRealStatus";
    if (!ffb_allowed(in, fn, PH_STEP | PH_TERMINATED | PH_ERROR)) return fmi2Error;
    if (!value) return ffb_fail(in, fn, "value pointer is NULL");
    if (s == fmi2LastSuccessfulTime) {
        *value = in->s.last_successful_time;
        return fmi2OK;
    }
    return fmi2Discard;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)
{
    ffb_instance *in = (ffb_instance *)c;
    static const char fn[] = "fmi2GetIntegerStatus";
    (void)s;
    if (!ffb_allowed(in, fn, PH_STEP | PH_TERMINATED | PH_ERROR)) return fmi2Error;
    if (!value) return ffb_fail(in, fn, "value pointer is NULL");
    return fmi2Discard;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{
    ffb_instance *in = (ffb_instance *)c;
    static const char fn[] = "fmi2GetBooleanStatus";
    if (!ffb_allowed(in, fn, PH_STEP | PH_TERMINATED | PH_ERROR)) return fmi2Error;
    if (!value) return ffb_fail(in, fn, "value pointer is NULL");
    if (s == fmi2Terminated) {
        *value = in->s.discarded ? fmi2True : fmi2False;
        return fmi2OK;
    }
    return fmi2Discard;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value)
{
    ffb_instance *in = (ffb_instance *)c;
    static const char fn[] = "fmi2GetStringStatus";
    (void)s;
    if (!ffb_allowed(in, fn, PH_STEP | PH_TERMINATED | PH_ERROR)) return fmi2Error;
    if (!value) return ffb_fail(in, fn, "value pointer is NULL");
    return fmi2Discard;
}
