/*
 * fmu_state.c - FMU-state copies (fmi2GetFMUstate ...) and their serialization, generic over
 * the model: a copy holds the glue's fmu_sim and the model's plain-data state block.
 *
 * Serialized layout: tag (16 bytes, zero padded), format version, size of fmu_sim, size of the
 * model state (uint32 little endian each), GUID (64 bytes, zero padded), then fmu_sim and the
 * model state as raw bytes (neither has padding: every byte is a field). Deserialization
 * compares the header byte for byte with the one this FMU writes, then validates every field
 * of fmu_sim (state, flags, times), every value of the variable table (finite; parameters in
 * range once initialized) and the rest of the model state (fmu_model_state_check). Anything
 * else is refused with fmi2Error and a message, and the instance and the FMUstate being
 * overwritten stay as they were.
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "ffb_fmu_config.h"
#include "fmu_glue.h"
#include "fmu_model.h"

#define FMU_STATE_MAGIC 0x464d5553u /* "FMUS" */
#define FMU_SERIAL_VERSION 4u
#define FMU_SERIAL_TAG "FMI2-FMU-STATE"
#define FMU_SER_TAGLEN 16
#define FMU_SER_GUIDLEN 64
#define FMU_SER_HEADER (FMU_SER_TAGLEN + 3 * 4 + FMU_SER_GUIDLEN)

#define PH_STATE_OK                                                                           \
    (FMU_PH_INSTANTIATED | FMU_PH_INIT | FMU_PH_STEP | FMU_PH_TERMINATED | FMU_PH_ERROR)

/* A copy of the instance state; the model state block follows the struct. */
typedef struct {
    unsigned magic;
    fmu_sim sim;
} fmu_saved;

static unsigned char *fmu_saved_model(fmu_saved *st) { return (unsigned char *)(st + 1); }

static size_t fmu_serialized_size(void)
{
    return FMU_SER_HEADER + sizeof(fmu_sim) + fmu_model_state_size();
}

/* The copy to write into: *FMUstate when it is one of ours, a new one when NULL. */
static fmu_saved *fmu_target(fmu_instance *in, const char *fn, fmi2FMUstate *FMUstate)
{
    fmu_saved *st = (fmu_saved *)*FMUstate;
    if (st == NULL) {
        st = (fmu_saved *)in->cb.allocateMemory(1, sizeof(fmu_saved) + fmu_model_state_size());
        if (!st) fmu_fail(in, fn, "out of memory");
    } else if (st->magic != FMU_STATE_MAGIC) {
        fmu_fail(in, fn, "the FMUstate to overwrite was not created by this FMU");
        return NULL;
    }
    return st;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    fmu_instance *in = (fmu_instance *)c;
    const char *fn = fmu_function_name(FMU_F_GET_FMU_STATE);
    fmu_saved *st;
    if (!fmu_enter(in, FMU_F_GET_FMU_STATE)) return fmi2Error;
    if (!FMUstate) return fmu_fail(in, fn, "FMUstate pointer is NULL");
    st = fmu_target(in, fn, FMUstate);
    if (!st) return fmi2Error;
    st->magic = FMU_STATE_MAGIC;
    st->sim = in->sim;
    memcpy(fmu_saved_model(st), in->state, fmu_model_state_size());
    *FMUstate = (fmi2FMUstate)st;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate)
{
    fmu_instance *in = (fmu_instance *)c;
    const char *fn = fmu_function_name(FMU_F_SET_FMU_STATE);
    fmu_saved *st = (fmu_saved *)FMUstate;
    if (!fmu_enter(in, FMU_F_SET_FMU_STATE)) return fmi2Error;
    if (!st) return fmu_fail(in, fn, "FMUstate is NULL");
    if (st->magic != FMU_STATE_MAGIC) return fmu_fail(in, fn, "FMUstate was not created by this FMU");
    in->sim = st->sim;
    memcpy(in->state, fmu_saved_model(st), fmu_model_state_size());
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    fmu_instance *in = (fmu_instance *)c;
    const char *fn = fmu_function_name(FMU_F_FREE_FMU_STATE);
    fmu_saved *st;
    if (!fmu_enter(in, FMU_F_FREE_FMU_STATE)) return fmi2Error;
    if (!FMUstate) return fmu_fail(in, fn, "FMUstate pointer is NULL");
    st = (fmu_saved *)*FMUstate;
    if (st == NULL) return fmi2OK;
    if (st->magic != FMU_STATE_MAGIC) return fmu_fail(in, fn, "FMUstate was not created by this FMU");
    st->magic = 0u;
    in->cb.freeMemory(st);
    *FMUstate = NULL;
    return fmi2OK;
}

static void fmu_put_u32(fmi2Byte *p, unsigned long v)
{
    p[0] = (fmi2Byte)(v & 0xffu);
    p[1] = (fmi2Byte)((v >> 8) & 0xffu);
    p[2] = (fmi2Byte)((v >> 16) & 0xffu);
    p[3] = (fmi2Byte)((v >> 24) & 0xffu);
}

static unsigned long fmu_get_u32(const fmi2Byte *p)
{
    const unsigned char *u = (const unsigned char *)p;
    return (unsigned long)u[0] | ((unsigned long)u[1] << 8) | ((unsigned long)u[2] << 16) |
           ((unsigned long)u[3] << 24);
}

/* The header of a serialized state of this FMU (FMU_SER_HEADER bytes). */
static void fmu_header(fmi2Byte *p)
{
    memset(p, 0, FMU_SER_HEADER);
    memcpy(p, FMU_SERIAL_TAG, strlen(FMU_SERIAL_TAG));
    p += FMU_SER_TAGLEN;
    fmu_put_u32(p, FMU_SERIAL_VERSION);
    fmu_put_u32(p + 4, (unsigned long)sizeof(fmu_sim));
    fmu_put_u32(p + 8, (unsigned long)fmu_model_state_size());
    p += 12;
    strncpy((char *)p, FMU_GUID, FMU_SER_GUIDLEN - 1);
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size)
{
    fmu_instance *in = (fmu_instance *)c;
    const char *fn = fmu_function_name(FMU_F_SERIALIZED_SIZE);
    const fmu_saved *st = (const fmu_saved *)FMUstate;
    if (!fmu_enter(in, FMU_F_SERIALIZED_SIZE)) return fmi2Error;
    if (!st || st->magic != FMU_STATE_MAGIC) {
        return fmu_fail(in, fn, "FMUstate is NULL or was not created by this FMU");
    }
    if (!size) return fmu_fail(in, fn, "size pointer is NULL");
    *size = fmu_serialized_size();
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate,
                                 fmi2Byte serializedState[], size_t size)
{
    fmu_instance *in = (fmu_instance *)c;
    const char *fn = fmu_function_name(FMU_F_SERIALIZE);
    fmu_saved *st = (fmu_saved *)FMUstate;
    fmi2Byte *p = serializedState;
    if (!fmu_enter(in, FMU_F_SERIALIZE)) return fmi2Error;
    if (!st || st->magic != FMU_STATE_MAGIC) {
        return fmu_fail(in, fn, "FMUstate is NULL or was not created by this FMU");
    }
    if (!serializedState) return fmu_fail(in, fn, "serializedState is NULL");
    if (size < fmu_serialized_size()) {
        return fmu_fail(in, fn, "buffer of %lu bytes is too small (%lu needed)",
                        (unsigned long)size, (unsigned long)fmu_serialized_size());
    }
    fmu_header(p);
    p += FMU_SER_HEADER;
    memcpy(p, &st->sim, sizeof(fmu_sim));
    p += sizeof(fmu_sim);
    memcpy(p, fmu_saved_model(st), fmu_model_state_size());
    return fmi2OK;
}

/* Printable form of untrusted bytes for a message: printable ASCII kept, anything else (and
 * the backslash) as \xNN; stops at the first zero byte. */
static void fmu_sanitize(const fmi2Byte *bytes, size_t n, char *out, size_t out_len)
{
    static const char hex[] = "0123456789abcdef";
    size_t i, j = 0;
    for (i = 0; i < n && bytes[i] != 0 && j + 5 < out_len; i++) {
        const unsigned char ch = (unsigned char)bytes[i];
        if (ch >= 0x20 && ch < 0x7f && ch != '\\') {
            out[j++] = (char)ch;
        } else {
            out[j++] = '\\';
            out[j++] = 'x';
            out[j++] = hex[ch >> 4];
            out[j++] = hex[ch & 15u];
        }
    }
    out[j] = '\0';
}

/* The restored fmu_sim: every field in range and consistent. Returns NULL or why not. */
static const char *fmu_check_sim(const fmu_sim *s, char *buf, size_t n)
{
    const double tol = 1e-9 * (1.0 + fabs(s->time));
    if (!(s->phase & PH_STATE_OK) || (s->phase & (s->phase - 1)) != 0) {
        snprintf(buf, n, "instance state %d is not one of the FMU's states", s->phase);
        return buf;
    }
    if ((s->stop_time_defined != 0 && s->stop_time_defined != 1) ||
        (s->discarded != 0 && s->discarded != 1) || (s->has_values != 0 && s->has_values != 1)) {
        snprintf(buf, n, "flags out of range (stop time defined %d, discarded %d, values %d)",
                 s->stop_time_defined, s->discarded, s->has_values);
        return buf;
    }
    if (!isfinite(s->time) || !isfinite(s->start_time) || !isfinite(s->stop_time) ||
        !isfinite(s->last_successful_time)) {
        snprintf(buf, n, "a time is not finite");
        return buf;
    }
    if (s->stop_time_defined && !(s->stop_time >= s->start_time)) {
        snprintf(buf, n, "stop time %.17g before the start time %.17g", s->stop_time,
                 s->start_time);
        return buf;
    }
    if (s->phase & (FMU_PH_INIT | FMU_PH_STEP | FMU_PH_TERMINATED)) {
        if (!s->has_values) {
            snprintf(buf, n, "state '%s' without values", fmu_phase_name(s->phase));
            return buf;
        }
    }
    if (s->phase & (FMU_PH_STEP | FMU_PH_TERMINATED)) {
        if (s->time < s->start_time - tol ||
            (s->stop_time_defined && s->time > s->stop_time + tol) ||
            s->last_successful_time != s->time) {
            snprintf(buf, n,
                     "time %.17g inconsistent with the start time %.17g, the stop time %.17g "
                     "or the last successful time %.17g",
                     s->time, s->start_time, s->stop_time, s->last_successful_time);
            return buf;
        }
    } else if (s->discarded) {
        snprintf(buf, n, "a discarded step in state '%s'", fmu_phase_name(s->phase));
        return buf;
    }
    return NULL;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[],
                                   size_t size, fmi2FMUstate *FMUstate)
{
    fmu_instance *in = (fmu_instance *)c;
    const char *fn = fmu_function_name(FMU_F_DESERIALIZE);
    const fmi2Byte *p = serializedState;
    fmu_saved *st, *fresh;
    fmu_sim sim;
    fmi2Byte expect[FMU_SER_HEADER];
    char why[FMU_MSGLEN];
    const char *bad;
    /* Every refusal below leaves the instance and *FMUstate as they were (fmu_refuse). */
    if (!fmu_enter(in, FMU_F_DESERIALIZE)) return fmi2Error;
    if (!serializedState || !FMUstate) {
        return fmu_refuse(in, fn, "serializedState or FMUstate pointer is NULL");
    }
    if (*FMUstate != NULL && ((fmu_saved *)*FMUstate)->magic != FMU_STATE_MAGIC) {
        return fmu_refuse(in, fn, "the FMUstate to overwrite was not created by this FMU");
    }
    if (size != fmu_serialized_size()) {
        return fmu_refuse(in, fn, "serialized state has %lu bytes, expected %lu",
                          (unsigned long)size, (unsigned long)fmu_serialized_size());
    }
    /* the header as this FMU writes it, compared byte for byte (zero padding included) */
    fmu_header(expect);
    if (memcmp(p, expect, FMU_SER_TAGLEN) != 0) {
        return fmu_refuse(in, fn, "not a serialized %s state", FMU_MODEL_IDENTIFIER);
    }
    if (memcmp(p + FMU_SER_TAGLEN, expect + FMU_SER_TAGLEN, 4) != 0) {
        return fmu_refuse(in, fn, "serialization version %lu is not supported (expected %u)",
                          fmu_get_u32(p + FMU_SER_TAGLEN), FMU_SERIAL_VERSION);
    }
    if (memcmp(p + FMU_SER_TAGLEN + 4, expect + FMU_SER_TAGLEN + 4, 8) != 0) {
        return fmu_refuse(in, fn, "serialized state has incompatible sizes (%lu + %lu bytes)",
                          fmu_get_u32(p + FMU_SER_TAGLEN + 4),
                          fmu_get_u32(p + FMU_SER_TAGLEN + 8));
    }
    p += FMU_SER_TAGLEN + 12;
    if (memcmp(p, expect + FMU_SER_TAGLEN + 12, FMU_SER_GUIDLEN) != 0) {
        char shown[4 * FMU_SER_GUIDLEN + 1];
        fmu_sanitize(p, FMU_SER_GUIDLEN, shown, sizeof(shown));
        return fmu_refuse(in, fn, "serialized state belongs to another FMU (GUID '%s', this is %s)",
                          shown, FMU_GUID);
    }
    p += FMU_SER_GUIDLEN;
    memcpy(&sim, p, sizeof(fmu_sim));
    p += sizeof(fmu_sim);
    bad = fmu_check_sim(&sim, why, sizeof(why));
    if (bad) return fmu_refuse(in, fn, "serialized state is corrupt: %s", bad);
    /* restore into a fresh copy first: a corrupt state leaves *FMUstate untouched */
    fresh = (fmu_saved *)in->cb.allocateMemory(1, sizeof(fmu_saved) + fmu_model_state_size());
    if (!fresh) return fmu_refuse(in, fn, "out of memory");
    memcpy(fmu_saved_model(fresh), p, fmu_model_state_size());
    bad = fmu_check_table_values(fmu_saved_model(fresh),
                                 (sim.phase & (FMU_PH_STEP | FMU_PH_TERMINATED)) != 0, why,
                                 sizeof(why));
    if (!bad) bad = fmu_model_state_check(in, fmu_saved_model(fresh), sim.phase, why, sizeof(why));
    if (bad) {
        in->cb.freeMemory(fresh);
        return fmu_refuse(in, fn, "serialized state is corrupt: %s", bad);
    }
    fresh->magic = FMU_STATE_MAGIC;
    fresh->sim = sim;
    st = (fmu_saved *)*FMUstate;
    if (st != NULL) {
        memcpy(st, fresh, sizeof(fmu_saved) + fmu_model_state_size());
        in->cb.freeMemory(fresh);
    } else {
        st = fresh;
    }
    *FMUstate = (fmi2FMUstate)st;
    return fmi2OK;
}
