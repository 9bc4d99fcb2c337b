/*
 * fmu_log.c - logging of the FMI 2.0 glue through the master's logger callback (fmu_glue.h).
 */
#include <stdio.h>

#include "fmu_glue.h"

const char *const fmu_log_categories[FMU_N_CATEGORIES] = {"logStatusError", "logStatusDiscard",
                                                          "logStatusWarning", "logCalls"};

/* Formats the message and hands it to the logger as the format itself with '%' doubled:
 * printf-style loggers print it unchanged, and loggers that cannot read C varargs (e.g. Python
 * ctypes callbacks) still receive the full text. */
static void fmu_emit(const fmi2CallbackFunctions *cb, const char *name, fmi2Status st,
                     const char *cat, const char *fmt, va_list ap)
{
    char buf[FMU_MSGLEN];
    char esc[2 * FMU_MSGLEN];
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

void fmu_log_early(const fmi2CallbackFunctions *cb, const char *name, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    fmu_emit(cb, name, fmi2Error, fmu_log_categories[0], fmt, ap);
    va_end(ap);
}

void fmu_log(fmu_instance *in, fmi2Status st, unsigned cat, const char *fmt, ...)
{
    va_list ap;
    const char *cname;
    int always = (st == fmi2Error || st == fmi2Fatal || st == fmi2Discard);
    if (!in || !in->cb.logger) return;
    if (!always && !(in->logging_on && (in->cats & cat))) return;
    switch (cat) {
    case FMU_CAT_ERROR: cname = fmu_log_categories[0]; break;
    case FMU_CAT_DISCARD: cname = fmu_log_categories[1]; break;
    case FMU_CAT_WARNING: cname = fmu_log_categories[2]; break;
    default: cname = fmu_log_categories[3]; break;
    }
    va_start(ap, fmt);
    fmu_emit(&in->cb, in->name, st, cname, fmt, ap);
    va_end(ap);
}

/* "fn: message" logged as an error */
static void fmu_log_error(fmu_instance *in, const char *fn, const char *fmt, va_list ap)
{
    char buf[FMU_MSGLEN];
    vsnprintf(buf, sizeof(buf), fmt, ap);
    fmu_log(in, fmi2Error, FMU_CAT_ERROR, "%s: %s", fn, buf);
}

fmi2Status fmu_fail(fmu_instance *in, const char *fn, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    fmu_log_error(in, fn, fmt, ap);
    va_end(ap);
    if (in->sim.phase != FMU_PH_FATAL) in->sim.phase = FMU_PH_ERROR;
    return fmi2Error;
}

fmi2Status fmu_refuse(fmu_instance *in, const char *fn, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    fmu_log_error(in, fn, fmt, ap);
    va_end(ap);
    return fmi2Error;
}

const char *fmu_phase_name(int phase)
{
    switch (phase) {
    case FMU_PH_STEP_FAILED:
        return "stepFailed (a step was discarded: reset the FMU or restore an FMU state)";
    case FMU_PH_INSTANTIATED: return "instantiated";
    case FMU_PH_INIT: return "initializationMode";
    case FMU_PH_STEP: return "slaveInitialized";
    case FMU_PH_TERMINATED: return "terminated";
    case FMU_PH_ERROR: return "error";
    case FMU_PH_FATAL: return "fatal";
    default: return "unknown";
    }
}
