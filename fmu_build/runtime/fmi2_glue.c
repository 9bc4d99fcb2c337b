/*
 * fmi2_glue.c - the FMI 2.0 co-simulation functions, generic over the model (fmu_glue.h).
 *
 *   - one table of the instance states in which each function may be called (fmu_allowed);
 *     every call checks it on entry, then its arguments, and reports misuse through the logger
 *     and fmi2Error;
 *   - instance lifecycle: instantiate, setup, initialization mode, terminate, reset, free;
 *   - variable access by value reference through the generated variable table, with the ranges
 *     of the table checked on set (Integers) and at fmi2ExitInitializationMode (all parameters);
 *   - fmi2DoStep checks the communication point and hands the step to the model; a failed step
 *     returns fmi2Discard with the state of the last good point.
 * FMU-state copies and their serialization are in fmu_state.c, logging in fmu_log.c.
 */
#include <float.h>
#include <limits.h>
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "ffb_fmu_config.h"
#include "fmu_glue.h"
#include "fmu_model.h"
#include "fmu_variables.h"

/* Sets of states (FMI 2.0, section 4.2.4, co-simulation). stepInProgress and stepCanceled are
 * never entered: fmi2DoStep does not return fmi2Pending. */
#define PH_ALIVE                                                                              \
    (FMU_PH_INSTANTIATED | FMU_PH_INIT | FMU_PH_STEP | FMU_PH_STEP_FAILED | FMU_PH_TERMINATED | \
     FMU_PH_ERROR)
#define PH_CONFIGURE (FMU_PH_INSTANTIATED | FMU_PH_INIT | FMU_PH_STEP)
#define PH_READ                                                                               \
    (FMU_PH_INIT | FMU_PH_STEP | FMU_PH_STEP_FAILED | FMU_PH_TERMINATED | FMU_PH_ERROR)
#define PH_AFTER_INIT (FMU_PH_STEP | FMU_PH_STEP_FAILED | FMU_PH_TERMINATED | FMU_PH_ERROR)
#define PH_STATUS (FMU_PH_STEP | FMU_PH_STEP_FAILED | FMU_PH_TERMINATED)

/* The state machine: in which states each FMI function may be called. */
static const struct {
    const char *name;
    int allowed;
} fmu_calls[FMU_N_FUNCTIONS] = {
    [FMU_F_SET_DEBUG_LOGGING] = {"fmi2SetDebugLogging", PH_ALIVE},
    [FMU_F_SETUP_EXPERIMENT] = {"fmi2SetupExperiment", FMU_PH_INSTANTIATED},
    [FMU_F_ENTER_INIT] = {"fmi2EnterInitializationMode", FMU_PH_INSTANTIATED},
    [FMU_F_EXIT_INIT] = {"fmi2ExitInitializationMode", FMU_PH_INIT},
    [FMU_F_TERMINATE] = {"fmi2Terminate", FMU_PH_STEP | FMU_PH_STEP_FAILED},
    [FMU_F_RESET] = {"fmi2Reset", PH_ALIVE},
    [FMU_F_GET_REAL] = {"fmi2GetReal", PH_READ},
    [FMU_F_GET_INTEGER] = {"fmi2GetInteger", PH_READ},
    [FMU_F_GET_BOOLEAN] = {"fmi2GetBoolean", PH_READ},
    [FMU_F_GET_STRING] = {"fmi2GetString", PH_READ},
    [FMU_F_SET_REAL] = {"fmi2SetReal", PH_CONFIGURE},
    [FMU_F_SET_INTEGER] = {"fmi2SetInteger", PH_CONFIGURE},
    [FMU_F_SET_BOOLEAN] = {"fmi2SetBoolean", PH_CONFIGURE},
    [FMU_F_SET_STRING] = {"fmi2SetString", PH_CONFIGURE},
    [FMU_F_GET_FMU_STATE] = {"fmi2GetFMUstate", PH_ALIVE},
    [FMU_F_SET_FMU_STATE] = {"fmi2SetFMUstate", PH_ALIVE},
    [FMU_F_FREE_FMU_STATE] = {"fmi2FreeFMUstate", PH_ALIVE},
    [FMU_F_SERIALIZED_SIZE] = {"fmi2SerializedFMUstateSize", PH_ALIVE},
    [FMU_F_SERIALIZE] = {"fmi2SerializeFMUstate", PH_ALIVE},
    [FMU_F_DESERIALIZE] = {"fmi2DeSerializeFMUstate", PH_ALIVE},
    [FMU_F_DIRECTIONAL_DERIVATIVE] = {"fmi2GetDirectionalDerivative", PH_READ},
    [FMU_F_SET_INPUT_DERIVATIVES] = {"fmi2SetRealInputDerivatives", PH_CONFIGURE},
    [FMU_F_GET_OUTPUT_DERIVATIVES] = {"fmi2GetRealOutputDerivatives", PH_AFTER_INIT},
    [FMU_F_DO_STEP] = {"fmi2DoStep", FMU_PH_STEP},
    [FMU_F_CANCEL_STEP] = {"fmi2CancelStep", 0}, /* stepInProgress only */
    [FMU_F_GET_STATUS] = {"fmi2GetStatus", PH_STATUS},
    [FMU_F_GET_REAL_STATUS] = {"fmi2GetRealStatus", PH_STATUS},
    [FMU_F_GET_INTEGER_STATUS] = {"fmi2GetIntegerStatus", PH_STATUS},
    [FMU_F_GET_BOOLEAN_STATUS] = {"fmi2GetBooleanStatus", PH_STATUS},
    [FMU_F_GET_STRING_STATUS] = {"fmi2GetStringStatus", PH_STATUS},
};

const char *fmu_function_name(fmu_function f) { return fmu_calls[f].name; }

int fmu_enter(fmu_instance *in, fmu_function f)
{
    int phase;
    if (!in) return 0;
    phase = (in->sim.phase == FMU_PH_STEP && in->sim.discarded) ? FMU_PH_STEP_FAILED
                                                                : in->sim.phase;
    if (!(phase & fmu_calls[f].allowed)) {
        fmu_fail(in, fmu_calls[f].name, "not allowed in state '%s'", fmu_phase_name(phase));
        return 0;
    }
    fmu_log(in, fmi2OK, FMU_CAT_CALLS, "%s", fmu_calls[f].name);
    return 1;
}

/* Checks the call and its arrays; returns 1 when it may proceed. */
static int fmu_enter_access(fmu_instance *in, fmu_function f, size_t n, const void *vr,
                            const void *value)
{
    if (!fmu_enter(in, f)) return 0;
    if (n > 0 && (vr == NULL || value == NULL)) {
        fmu_fail(in, fmu_calls[f].name,
                 "NULL value reference or value array for %lu variables", (unsigned long)n);
        return 0;
    }
    return 1;
}

/* ---------------------------------------------------------------- values in the state */

static double *fmu_real_at(fmu_instance *in, const fmu_variable *v)
{
    return (double *)(void *)((unsigned char *)in->state + v->offset);
}

/* The value of stored variable v as a double, whatever its type and storage. */
static double fmu_stored_value(const void *state, const fmu_variable *v)
{
    const unsigned char *at = (const unsigned char *)state + v->offset;
    if (v->type == FMU_REAL || v->storage == FMU_STORE_DOUBLE) {
        double d;
        memcpy(&d, at, sizeof(d));
        return d;
    } else {
        int i;
        memcpy(&i, at, sizeof(i));
        return (double)i;
    }
}

/* Writes value (exact for an Integer) into the state slot of stored variable v. */
static void fmu_store_value(void *state, const fmu_variable *v, double value)
{
    unsigned char *at = (unsigned char *)state + v->offset;
    if (v->type == FMU_REAL || v->storage == FMU_STORE_DOUBLE) {
        memcpy(at, &value, sizeof(value));
    } else {
        const int i = (int)value;
        memcpy(at, &i, sizeof(i));
    }
}

/* An Integer variable's value; one kept as a double is truncated, saturated at the int range. */
static fmi2Integer fmu_integer_value(const fmu_instance *in, const fmu_variable *v)
{
    const double d = fmu_stored_value(in->state, v);
    if (!(d > (double)INT_MIN)) return INT_MIN; /* NaN too */
    if (d >= (double)INT_MAX) return INT_MAX;
    return (fmi2Integer)d;
}

/* Zeroes the state, writes the start values of the table, lets the model complete it. */
static void fmu_defaults(fmu_instance *in)
{
    size_t k;
    memset(&in->sim, 0, sizeof(in->sim));
    in->sim.phase = FMU_PH_INSTANTIATED;
    memset(in->state, 0, fmu_model_state_size());
    for (k = 0; k < fmu_n_variables; k++) {
        const fmu_variable *v = &fmu_variables[k];
        if (v->computed >= 0 || !v->has_start) continue;
        fmu_store_value(in->state, v, v->start);
    }
    fmu_model_defaults(in);
}

/* "must be > 0", "must be in 0..20" ... */
static fmi2Status fmu_range_error(fmu_instance *in, const char *fn, const fmu_variable *v,
                                  double value)
{
    const char *what = v->causality == FMU_PARAMETER ? "parameter " : "";
    if ((v->range & FMU_HAS_MIN) && (v->range & FMU_HAS_MAX)) {
        return fmu_fail(in, fn, "%s%s = %g must be in %g..%g", what, v->name, value, v->min,
                        v->max);
    }
    /* min 0: non-negative; min DBL_MIN, the smallest positive normal double: positive */
    if ((v->range & FMU_HAS_MIN) && (v->min == 0.0 || v->min == DBL_MIN)) {
        return fmu_fail(in, fn, "%s%s = %g must be %s", what, v->name, value,
                        v->min == 0.0 ? "non-negative" : "positive");
    }
    if (v->range & FMU_HAS_MIN) {
        return fmu_fail(in, fn, "%s%s = %g must be >= %g", what, v->name, value, v->min);
    }
    return fmu_fail(in, fn, "%s%s = %g must be <= %g", what, v->name, value, v->max);
}

/* Every parameter finite and inside its range. */
static fmi2Status fmu_check_parameters(fmu_instance *in, const char *fn)
{
    size_t k;
    for (k = 0; k < fmu_n_variables; k++) {
        const fmu_variable *v = &fmu_variables[k];
        double value;
        if (v->causality != FMU_PARAMETER || v->computed >= 0) continue;
        value = fmu_stored_value(in->state, v);
        if (!isfinite(value)) {
            return fmu_fail(in, fn, "parameter %s = %g is not finite", v->name, value);
        }
        if (!fmu_in_range(v, value)) return fmu_range_error(in, fn, v, value);
    }
    return fmi2OK;
}

const char *fmu_check_table_values(const void *state, int check_ranges, char *buf, size_t n)
{
    size_t k;
    for (k = 0; k < fmu_n_variables; k++) {
        const fmu_variable *v = &fmu_variables[k];
        double value;
        if (v->computed >= 0) continue;
        value = fmu_stored_value(state, v);
        if (!isfinite(value)) {
            snprintf(buf, n, "%s = %g is not finite", v->name, value);
            return buf;
        }
        if (check_ranges && v->causality == FMU_PARAMETER && !fmu_in_range(v, value)) {
            snprintf(buf, n, "parameter %s = %g is outside its range", v->name, value);
            return buf;
        }
    }
    return NULL;
}

/* ---------------------------------------------------------------- common functions */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    fmu_instance *in = (fmu_instance *)c;
    const char *fn = fmu_function_name(FMU_F_SET_DEBUG_LOGGING);
    size_t i;
    int k;
    if (!fmu_enter(in, FMU_F_SET_DEBUG_LOGGING)) return fmi2Error;
    if (nCategories > 0 && categories == NULL) return fmu_fail(in, fn, "categories is NULL");
    in->logging_on = loggingOn;
    if (nCategories == 0) {
        in->cats = loggingOn ? FMU_CAT_ALL : 0u;
        return fmi2OK;
    }
    for (i = 0; i < nCategories; i++) {
        int found = 0;
        if (categories[i] == NULL) {
            return fmu_fail(in, fn, "category %lu is NULL", (unsigned long)i);
        }
        for (k = 0; k < FMU_N_CATEGORIES; k++) {
            if (strcmp(categories[i], fmu_log_categories[k]) == 0) {
                if (loggingOn) in->cats |= (1u << k);
                else in->cats &= ~(1u << k);
                found = 1;
            }
        }
        if (!found) return fmu_fail(in, fn, "unknown log category '%s'", categories[i]);
    }
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn)
{
    fmu_instance *in;
    const char *name = (instanceName && instanceName[0]) ? instanceName : "?";
    (void)fmuResourceLocation;
    (void)visible;
    if (!functions || !functions->allocateMemory || !functions->freeMemory) {
        fmu_log_early(functions, name,
                      "fmi2Instantiate: allocateMemory and freeMemory callbacks are required");
        return NULL;
    }
    if (!instanceName || !instanceName[0]) {
        fmu_log_early(functions, name, "fmi2Instantiate: missing instance name");
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        fmu_log_early(functions, name, "fmi2Instantiate: %s supports co-simulation only",
                      FMU_MODEL_IDENTIFIER);
        return NULL;
    }
    if (!fmuGUID || strcmp(fmuGUID, FMU_GUID) != 0) {
        fmu_log_early(functions, name,
                      "fmi2Instantiate: wrong GUID '%s' (this binary is %s): "
                      "modelDescription.xml and binary do not belong together",
                      fmuGUID ? fmuGUID : "(null)", FMU_GUID);
        return NULL;
    }
    in = (fmu_instance *)functions->allocateMemory(1, sizeof(fmu_instance));
    if (!in) {
        fmu_log_early(functions, name, "fmi2Instantiate: out of memory");
        return NULL;
    }
    memset(in, 0, sizeof(*in));
    in->cb = *functions;
    strncpy(in->name, instanceName, FMU_NAMELEN - 1);
    in->name[FMU_NAMELEN - 1] = '\0';
    in->logging_on = loggingOn;
    in->cats = loggingOn ? FMU_CAT_ALL : 0u;
    in->state = functions->allocateMemory(1, fmu_model_state_size());
    if (!in->state || fmu_model_create(in) != 0) {
        fmu_log_early(functions, name, "fmi2Instantiate: out of memory for the model state");
        if (in->state) functions->freeMemory(in->state);
        functions->freeMemory(in);
        return NULL;
    }
    fmu_defaults(in);
    fmu_log(in, fmi2OK, FMU_CAT_CALLS, "fmi2Instantiate: %s", FMU_MODEL_IDENTIFIER);
    return (fmi2Component)in;
}

void fmi2FreeInstance(fmi2Component c)
{
    fmu_instance *in = (fmu_instance *)c;
    fmi2CallbackFreeMemory fr;
    if (!in) return;
    fmu_log(in, fmi2OK, FMU_CAT_CALLS, "fmi2FreeInstance");
    fr = in->cb.freeMemory;
    fmu_model_destroy(in);
    fr(in->state);
    fr(in);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    fmu_instance *in = (fmu_instance *)c;
    const char *fn = fmu_function_name(FMU_F_SETUP_EXPERIMENT);
    if (!fmu_enter(in, FMU_F_SETUP_EXPERIMENT)) return fmi2Error;
    if (!isfinite(startTime)) return fmu_fail(in, fn, "startTime %g is not finite", startTime);
    if (stopTimeDefined && (!isfinite(stopTime) || stopTime < startTime)) {
        return fmu_fail(in, fn, "stopTime %g is invalid (startTime %g)", stopTime, startTime);
    }
    if (toleranceDefined) {
        fmu_log(in, fmi2OK, FMU_CAT_CALLS,
                "%s: tolerance %g ignored, the integrator is set by its parameters", fn,
                tolerance);
    }
    in->sim.start_time = startTime;
    in->sim.time = startTime;
    in->sim.stop_time_defined = stopTimeDefined ? 1 : 0;
    in->sim.stop_time = stopTimeDefined ? stopTime : 0.0;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    fmu_instance *in = (fmu_instance *)c;
    if (!fmu_enter(in, FMU_F_ENTER_INIT)) return fmi2Error;
    in->sim.phase = FMU_PH_INIT;
    fmu_model_sync(in);
    in->sim.has_values = 1;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    fmu_instance *in = (fmu_instance *)c;
    const char *fn = fmu_function_name(FMU_F_EXIT_INIT);
    if (!fmu_enter(in, FMU_F_EXIT_INIT)) return fmi2Error;
    if (fmu_check_parameters(in, fn) != fmi2OK) return fmi2Error;
    if (fmu_model_validate(in, fn) != fmi2OK) return fmi2Error;
    fmu_model_sync(in);
    fmu_model_parameters_changed(in);
    in->sim.time = in->sim.start_time;
    in->sim.last_successful_time = in->sim.time;
    in->sim.discarded = 0;
    in->sim.phase = FMU_PH_STEP;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c)
{
    fmu_instance *in = (fmu_instance *)c;
    if (!fmu_enter(in, FMU_F_TERMINATE)) return fmi2Error;
    in->sim.phase = FMU_PH_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c)
{
    fmu_instance *in = (fmu_instance *)c;
    if (!fmu_enter(in, FMU_F_RESET)) return fmi2Error;
    fmu_defaults(in);
    return fmi2OK;
}

/* ---------------------------------------------------------------- get / set */

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[])
{
    fmu_instance *in = (fmu_instance *)c;
    const char *fn = fmu_function_name(FMU_F_GET_REAL);
    size_t i;
    if (!fmu_enter_access(in, FMU_F_GET_REAL, nvr, vr, value)) return fmi2Error;
    if (!in->sim.has_values && nvr > 0) {
        /* the error state of an instance that never reached initialization mode: its state
         * holds no values (refused rather than answered with zeros that look valid) */
        return fmu_refuse(in, fn,
                          "no values to return: the instance failed before initialization "
                          "(reset it or restore an FMU state)");
    }
    if (in->sim.phase == FMU_PH_INIT) fmu_model_sync(in);
    for (i = 0; i < nvr; i++) {
        const fmu_variable *v = fmu_find_variable(FMU_REAL, vr[i]);
        if (!v) return fmu_fail(in, fn, "unknown Real value reference %u", vr[i]);
        if (v->computed < 0) {
            value[i] = *fmu_real_at(in, v);
        } else if (fmu_model_get_computed(in, v->computed, &value[i]) != 0 ||
                   !isfinite(value[i])) {
            return fmu_fail(in, fn,
                            "%s (value reference %u) cannot be evaluated (non-finite result; "
                            "check lengths and start pose)",
                            v->name, vr[i]);
        }
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[])
{
    fmu_instance *in = (fmu_instance *)c;
    const char *fn = fmu_function_name(FMU_F_GET_INTEGER);
    size_t i;
    if (!fmu_enter_access(in, FMU_F_GET_INTEGER, nvr, vr, value)) return fmi2Error;
    for (i = 0; i < nvr; i++) {
        const fmu_variable *v = fmu_find_variable(FMU_INTEGER, vr[i]);
        if (!v || v->computed >= 0) {
            return fmu_fail(in, fn, "unknown Integer value reference %u", vr[i]);
        }
        value[i] = fmu_integer_value(in, v);
    }
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[])
{
    fmu_instance *in = (fmu_instance *)c;
    if (!fmu_enter_access(in, FMU_F_GET_BOOLEAN, nvr, vr, value)) return fmi2Error;
    if (nvr > 0) {
        return fmu_fail(in, fmu_function_name(FMU_F_GET_BOOLEAN),
                        "unknown Boolean value reference %u", vr[0]);
    }
    return fmi2OK;
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[])
{
    fmu_instance *in = (fmu_instance *)c;
    if (!fmu_enter_access(in, FMU_F_GET_STRING, nvr, vr, value)) return fmi2Error;
    if (nvr > 0) {
        return fmu_fail(in, fmu_function_name(FMU_F_GET_STRING),
                        "unknown String value reference %u", vr[0]);
    }
    return fmi2OK;
}

/* Whether variable v may be set now to value (logs why not). */
static int fmu_settable(fmu_instance *in, const char *fn, const fmu_variable *v, double value)
{
    if (v->causality == FMU_INPUT) {
        if (!isfinite(value)) {
            fmu_fail(in, fn, "input %s = %g is not finite", v->name, value);
            return 0;
        }
        return 1;
    }
    if (v->causality != FMU_PARAMETER || v->computed >= 0) {
        fmu_fail(in, fn, "%s (value reference %u) is an output or state and cannot be set",
                 v->name, v->vr);
        return 0;
    }
    if (in->sim.phase == FMU_PH_STEP) {
        fmu_fail(in, fn,
                 "%s (value reference %u) is a fixed parameter and cannot be set after "
                 "initialization",
                 v->name, v->vr);
        return 0;
    }
    if (!isfinite(value)) {
        fmu_fail(in, fn, "parameter %s = %g is not finite", v->name, value);
        return 0;
    }
    /* Integers are checked at once (no later correction can make an enumeration valid);
     * Real parameters at fmi2ExitInitializationMode, once all of them are set. */
    if (v->type == FMU_INTEGER && !fmu_in_range(v, value)) {
        fmu_range_error(in, fn, v, value);
        return 0;
    }
    return 1;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[])
{
    fmu_instance *in = (fmu_instance *)c;
    const char *fn = fmu_function_name(FMU_F_SET_REAL);
    size_t i;
    int params = 0;
    if (!fmu_enter_access(in, FMU_F_SET_REAL, nvr, vr, value)) return fmi2Error;
    /* check everything first so that a rejected call changes nothing */
    for (i = 0; i < nvr; i++) {
        const fmu_variable *v = fmu_find_variable(FMU_REAL, vr[i]);
        if (!v) return fmu_fail(in, fn, "unknown Real value reference %u", vr[i]);
        if (!fmu_settable(in, fn, v, value[i])) return fmi2Error;
    }
    for (i = 0; i < nvr; i++) {
        const fmu_variable *v = fmu_find_variable(FMU_REAL, vr[i]);
        *fmu_real_at(in, v) = value[i];
        if (v->causality == FMU_PARAMETER) params = 1;
    }
    if (params) fmu_model_parameters_changed(in);
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[])
{
    fmu_instance *in = (fmu_instance *)c;
    const char *fn = fmu_function_name(FMU_F_SET_INTEGER);
    size_t i;
    if (!fmu_enter_access(in, FMU_F_SET_INTEGER, nvr, vr, value)) return fmi2Error;
    for (i = 0; i < nvr; i++) {
        const fmu_variable *v = fmu_find_variable(FMU_INTEGER, vr[i]);
        if (!v) return fmu_fail(in, fn, "unknown Integer value reference %u", vr[i]);
        if (!fmu_settable(in, fn, v, (double)value[i])) return fmi2Error;
    }
    for (i = 0; i < nvr; i++) {
        fmu_store_value(in->state, fmu_find_variable(FMU_INTEGER, vr[i]), (double)value[i]);
    }
    if (nvr > 0) fmu_model_parameters_changed(in);
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[])
{
    fmu_instance *in = (fmu_instance *)c;
    if (!fmu_enter_access(in, FMU_F_SET_BOOLEAN, nvr, vr, value)) return fmi2Error;
    if (nvr > 0) {
        return fmu_fail(in, fmu_function_name(FMU_F_SET_BOOLEAN),
                        "unknown Boolean value reference %u", vr[0]);
    }
    return fmi2OK;
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[])
{
    fmu_instance *in = (fmu_instance *)c;
    if (!fmu_enter_access(in, FMU_F_SET_STRING, nvr, vr, value)) return fmi2Error;
    if (nvr > 0) {
        return fmu_fail(in, fmu_function_name(FMU_F_SET_STRING),
                        "unknown String value reference %u", vr[0]);
    }
    return fmi2OK;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown[],
                                        size_t nUnknown, const fmi2ValueReference vKnown[],
                                        size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[])
{
    fmu_instance *in = (fmu_instance *)c;
    (void)vUnknown;
    (void)nUnknown;
    (void)vKnown;
    (void)nKnown;
    (void)dvKnown;
    (void)dvUnknown;
    if (!fmu_enter(in, FMU_F_DIRECTIONAL_DERIVATIVE)) return fmi2Error;
    return fmu_fail(in, fmu_function_name(FMU_F_DIRECTIONAL_DERIVATIVE),
                    "not supported (providesDirectionalDerivative = false)");
}

/* ---------------------------------------------------------------- co-simulation */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                       size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[])
{
    fmu_instance *in = (fmu_instance *)c;
    (void)vr;
    (void)order;
    (void)value;
    if (!fmu_enter(in, FMU_F_SET_INPUT_DERIVATIVES)) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    return fmu_fail(in, fmu_function_name(FMU_F_SET_INPUT_DERIVATIVES),
                    "not supported (canInterpolateInputs = false)");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[],
                                        fmi2Real value[])
{
    fmu_instance *in = (fmu_instance *)c;
    (void)vr;
    (void)order;
    (void)value;
    if (!fmu_enter(in, FMU_F_GET_OUTPUT_DERIVATIVES)) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    return fmu_fail(in, fmu_function_name(FMU_F_GET_OUTPUT_DERIVATIVES),
                    "not supported (maxOutputDerivativeOrder = 0)");
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    fmu_instance *in = (fmu_instance *)c;
    const char *fn = fmu_function_name(FMU_F_DO_STEP);
    fmu_sim *s;
    double t_done = 0.0, tol;
    char msg[FMU_MSGLEN];
    fmi2Status st;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!fmu_enter(in, FMU_F_DO_STEP)) return fmi2Error;
    s = &in->sim;
    if (s->discarded) {
        return fmu_fail(in, fn,
                        "a previous step was discarded at t = %.17g; reset the FMU or restore "
                        "an FMU state",
                        s->last_successful_time);
    }
    if (!isfinite(currentCommunicationPoint) || !isfinite(communicationStepSize)) {
        return fmu_fail(in, fn, "non-finite communication point %g or step size %g",
                        currentCommunicationPoint, communicationStepSize);
    }
    if (!(communicationStepSize > 0.0)) {
        return fmu_fail(in, fn, "communicationStepSize = %g must be > 0", communicationStepSize);
    }
    tol = 1e-9 * (1.0 + fabs(s->time));
    if (fabs(currentCommunicationPoint - s->time) > tol) {
        return fmu_fail(in, fn, "wrong communication point %.17g: the FMU is at t = %.17g",
                        currentCommunicationPoint, s->time);
    }
    if (s->stop_time_defined &&
        currentCommunicationPoint + communicationStepSize > s->stop_time + tol) {
        return fmu_fail(in, fn, "step to %.17g goes beyond the stop time %.17g",
                        currentCommunicationPoint + communicationStepSize, s->stop_time);
    }
    msg[0] = '\0';
    st = fmu_model_do_step(in, communicationStepSize, &t_done, msg, sizeof(msg));
    if (st == fmi2Error) return fmu_fail(in, fn, "%s", msg);
    if (st != fmi2OK) {
        s->time = currentCommunicationPoint + t_done;
        s->last_successful_time = s->time;
        s->discarded = 1;
        fmu_log(in, fmi2Discard, FMU_CAT_DISCARD,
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
    fmu_instance *in = (fmu_instance *)c;
    if (!fmu_enter(in, FMU_F_CANCEL_STEP)) return fmi2Error;
    return fmu_fail(in, fmu_function_name(FMU_F_CANCEL_STEP),
                    "fmi2DoStep never returns fmi2Pending: nothing to cancel");
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{
    fmu_instance *in = (fmu_instance *)c;
    if (!fmu_enter(in, FMU_F_GET_STATUS)) return fmi2Error;
    if (!value) return fmu_fail(in, fmu_function_name(FMU_F_GET_STATUS), "value pointer is NULL");
    if (s == fmi2DoStepStatus) {
        *value = in->sim.discarded ? fmi2Discard : fmi2OK;
        return fmi2OK;
    }
    return fmi2Discard;
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    fmu_instance *in = (fmu_instance *)c;
    if (!fmu_enter(in, FMU_F_GET_REAL_STATUS)) return fmi2Error;
    if (!value) {
        return fmu_fail(in, fmu_function_name(FMU_F_GET_REAL_STATUS), "value pointer is NULL");
    }
    if (s == fmi2LastSuccessfulTime) {
        *value = in->sim.last_successful_time;
        return fmi2OK;
    }
    return fmi2Discard;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)
{
    fmu_instance *in = (fmu_instance *)c;
    (void)s;
    if (!fmu_enter(in, FMU_F_GET_INTEGER_STATUS)) return fmi2Error;
    if (!value) {
        return fmu_fail(in, fmu_function_name(FMU_F_GET_INTEGER_STATUS),
                        "value pointer is NULL");
    }
    return fmi2Discard;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{
    fmu_instance *in = (fmu_instance *)c;
    if (!fmu_enter(in, FMU_F_GET_BOOLEAN_STATUS)) return fmi2Error;
    if (!value) {
        return fmu_fail(in, fmu_function_name(FMU_F_GET_BOOLEAN_STATUS),
                        "value pointer is NULL");
    }
    if (s == fmi2Terminated) {
        *value = in->sim.discarded ? fmi2True : fmi2False;
        return fmi2OK;
    }
    return fmi2Discard;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value)
{
    fmu_instance *in = (fmu_instance *)c;
    (void)s;
    if (!fmu_enter(in, FMU_F_GET_STRING_STATUS)) return fmi2Error;
    if (!value) {
        return fmu_fail(in, fmu_function_name(FMU_F_GET_STRING_STATUS),
                        "value pointer is NULL");
    }
    return fmi2Discard;
}
