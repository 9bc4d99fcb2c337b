/*
 * ffb_fuzz.c - hostile-input drivers for the FMU's C runtime, linked statically with the FMU
 * sources and built with AddressSanitizer + UndefinedBehaviorSanitizer by
 * tests/test_fmu_hostile.py. Exit code 0 = every expectation met.
 *
 *   ffb_fuzz state N SEED   N corruptions of valid serialized FMU states (bit flips, byte
 *                           overwrites, truncations, extensions, crafted integers and reals,
 *                           crafted header fields), each deserialized into an initialized
 *                           instance and, when accepted, set, re-serialized, read and stepped.
 *   ffb_fuzz calls N SEED   N random sequences of FMI 2.0 calls, legal and illegal, with random
 *                           arguments, checked against the co-simulation state machine of the
 *                           FMI 2.0 standard (section 4.2.4); each sequence ends with a reset and
 *                           a short run that must equal a fresh instance's run bit for bit.
 *   ffb_fuzz bounds         doStep(t, 1e16), integrator_hmax = 1e-300, a subnormal step, a step
 *                           over the work limit, integrator_tol out of range: each refused or
 *                           discarded promptly with its message.
 *
 * Every message the FMU logs must be printable ASCII (no raw bytes of a corrupted buffer reach
 * the importer's logger).
 */
#include <float.h>
#include <limits.h>
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#include "ffb_enums.h"
#include "ffb_fmu_config.h"
#include "ffb_fmu_model.h"
#include "ffb_model_info.h"
#include "ffb_vr.h"
#include "fmu_glue.h"
#include "fmu_variables.h"

/* ---------------------------------------------------------------- logging and checks */

typedef struct {
    int n_errors;  /* messages with status fmi2Error or fmi2Discard */
    int n_bad_text; /* messages with bytes outside printable ASCII */
    char last[1024];
} log_record;

static log_record g_log; /* the driver is single-threaded; the FMU itself has no globals */
static int g_failures = 0;
static int g_verbose = 0;

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...)
{
    size_t i;
    (void)env;
    (void)name;
    (void)category;
    for (i = 0; message[i] != '\0'; i++) {
        const unsigned char ch = (unsigned char)message[i];
        if (ch < 0x20 || ch > 0x7e) {
            g_log.n_bad_text++;
            break;
        }
    }
    if (status == fmi2Error || status == fmi2Discard || status == fmi2Fatal) {
        g_log.n_errors++;
        /* the runtime hands over the formatted text with '%' doubled: print it as a format */
        snprintf(g_log.last, sizeof(g_log.last), "%s", message);
    }
    if (g_verbose) fprintf(stderr, "[%d|%s] %s\n", (int)status, category, message);
}

static const fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};

/* Default (start value) of a variable, from the generated variable table. */
static double start_of(fmu_type type, fmi2ValueReference vr)
{
    const fmu_variable *v = fmu_find_variable(type, vr);
    return v ? v->start : NAN;
}

#define EXPECT(cond, ...)                                                                     \
    do {                                                                                      \
        if (!(cond)) {                                                                        \
            fprintf(stderr, "FAILED (%s:%d): ", __FILE__, __LINE__);                         \
            fprintf(stderr, __VA_ARGS__);                                                     \
            fprintf(stderr, " [last message: %s]\n", g_log.last);                             \
            g_failures++;                                                                     \
        }                                                                                     \
    } while (0)

/* xorshift64* */
static uint64_t g_rng = 88172645463325252ull;
static uint64_t rnd(void)
{
    g_rng ^= g_rng >> 12;
    g_rng ^= g_rng << 25;
    g_rng ^= g_rng >> 27;
    return g_rng * 2685821657736338717ull;
}
static int rndi(int n) { return (int)(rnd() % (uint64_t)n); }
static double rndu(void) { return (double)(rnd() >> 11) * (1.0 / 9007199254740992.0); }

static const fmi2ValueReference out_vr[6] = {FFB_VR_Q1, FFB_VR_Q2, FFB_VR_U1, FFB_VR_U18,
                                             FFB_VR_XC, FFB_VR_YC};

static fmi2Component instantiate(const char *name)
{
    return fmi2Instantiate(name, fmi2CoSimulation, FMU_GUID, "", &callbacks, fmi2False,
                           fmi2False);
}

static int initialize(fmi2Component c)
{
    if (fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) != fmi2OK) return -1;
    if (fmi2EnterInitializationMode(c) != fmi2OK) return -1;
    if (fmi2ExitInitializationMode(c) != fmi2OK) return -1;
    return 0;
}

static void impulse(double t, double *tau)
{
    tau[0] = (t < 0.010 - 1e-12) ? 0.5 : 0.0;
    tau[1] = (t >= 0.020 - 1e-12 && t < 0.030 - 1e-12) ? -0.5 : 0.0;
}

/* Steps k0..k1-1 of the impulse test (1 ms); outputs after the last step into out[6]. */
static int run_steps(fmi2Component c, int k0, int k1, double *out)
{
    const fmi2ValueReference tvr[2] = {FFB_VR_TAU1, FFB_VR_TAU2};
    int k;
    for (k = k0; k < k1; k++) {
        double tau[2];
        const double t = k * 1e-3;
        impulse(t, tau);
        if (fmi2SetReal(c, tvr, 2, tau) != fmi2OK) return -1;
        if (fmi2DoStep(c, t, (k + 1) * 1e-3 - t, fmi2True) != fmi2OK) return -1;
    }
    if (out && fmi2GetReal(c, out_vr, 6, out) != fmi2OK) return -1;
    return 0;
}

static int all_finite(const double *v, int n)
{
    int i;
    for (i = 0; i < n; i++) {
        if (!isfinite(v[i])) return 0;
    }
    return 1;
}

/* ---------------------------------------------------------------- state fuzzing */

/* The documented header of a serialized state (docs/fmu.md): tag (16 bytes), version, the
 * sizes of the instance state and of the model state (uint32 little-endian each), GUID (64
 * bytes, zero padded), then the body: fmu_sim and ffb_state (fmu_glue.h, ffb_fmu_model.h). */
#define SER_HEADER (16 + 12 + 64)
#define SER_SIM SER_HEADER
#define SER_STATE (SER_HEADER + sizeof(fmu_sim))

typedef struct {
    fmi2Byte *buf;
    size_t size;
    double t;          /* time of the state */
    int k;             /* step index of the state */
    double cont[6];    /* outputs after 3 more impulse steps from the state */
} valid_state;

static int make_valid_state(valid_state *v, int jac_interval, int method, int error_control,
                            int k)
{
    fmi2Component c = instantiate("source");
    fmi2FMUstate s = NULL;
    const fmi2ValueReference ivr[3] = {FFB_VRI_JACOBIAN_INTERVAL, FFB_VRI_INTEGRATOR_METHOD,
                                       FFB_VRI_INTEGRATOR_ERROR_CONTROL};
    const fmi2Integer iv[3] = {jac_interval, method, error_control};
    int rc = -1;
    if (!c) return -1;
    if (fmi2SetInteger(c, ivr, 3, iv) != fmi2OK) goto done;
    if (initialize(c) != 0 || run_steps(c, 0, k, NULL) != 0) goto done;
    if (fmi2GetFMUstate(c, &s) != fmi2OK) goto done;
    if (fmi2SerializedFMUstateSize(c, s, &v->size) != fmi2OK) goto done;
    v->buf = (fmi2Byte *)malloc(v->size);
    if (fmi2SerializeFMUstate(c, s, v->buf, v->size) != fmi2OK) goto done;
    if (run_steps(c, k, k + 3, v->cont) != 0) goto done;
    v->t = k * 1e-3;
    v->k = k;
    rc = 0;
done:
    if (s) fmi2FreeFMUstate(c, &s);
    fmi2FreeInstance(c);
    return rc;
}

static void put_u32(fmi2Byte *p, uint32_t v)
{
    p[0] = (fmi2Byte)(v & 0xffu);
    p[1] = (fmi2Byte)((v >> 8) & 0xffu);
    p[2] = (fmi2Byte)((v >> 16) & 0xffu);
    p[3] = (fmi2Byte)((v >> 24) & 0xffu);
}

enum {
    MUT_BITFLIP,
    MUT_BYTES,
    MUT_TRUNCATE,
    MUT_EXTEND,
    MUT_INT32,
    MUT_REAL,
    MUT_HEADER,
    MUT_SWAP,
    MUT_FIELD, /* a crafted value in one named field of the body (layout from the runtime) */
    N_MUT
};

static const char *const mut_names[N_MUT] = {"bit flips", "byte overwrite", "truncation",
                                             "extension", "crafted int32", "crafted real",
                                             "crafted header", "window swap", "crafted field"};


static void put_int(fmi2Byte *buf, size_t off, int v) { memcpy(buf + off, &v, sizeof(v)); }
static void put_dbl(fmi2Byte *buf, size_t off, double v) { memcpy(buf + off, &v, sizeof(v)); }
static int get_int(const fmi2Byte *buf, size_t off)
{
    int v;
    memcpy(&v, buf + off, sizeof(v));
    return v;
}

#define SIM_AT(member) (SER_SIM + offsetof(fmu_sim, member))
#define ST_AT(member) (SER_STATE + offsetof(ffb_state, member))

/* A crafted value in one named field (offsets from the runtime's own headers). Returns 1 when
 * the result is certainly invalid (by this driver's reading of the fields), -1 when it is
 * certainly valid (it must be accepted), 0 when either may be. */
static int g_field_case = -1;

static int mutate_field(fmi2Byte *out)
{
    static const double non_finite[3] = {NAN, INFINITY, -INFINITY};
    const double nf = non_finite[rndi(3)];
    const int w_valid = get_int(out, ST_AT(integ.w_valid));
    const int k = rndi(FFB_N_Z);
    g_field_case = rndi(22);
    switch (g_field_case) {
    case 0: {
        static const int bad[] = {0, 3, 6, 64, 128, -1, 1 << 20};
        put_int(out, SIM_AT(phase), bad[rndi(7)]);
        return 1;
    }
    case 1: put_int(out, SIM_AT(stop_time_defined), rndi(2) ? 2 : -1); return 1;
    case 2: put_int(out, SIM_AT(discarded), rndi(2) ? 2 : -7); return 1;
    case 3: put_int(out, SIM_AT(has_values), rndi(2) ? 2 : -1); return 1;
    case 4: {
        const size_t offs[4] = {SIM_AT(time), SIM_AT(start_time), SIM_AT(stop_time),
                                SIM_AT(last_successful_time)};
        put_dbl(out, offs[rndi(4)], nf);
        return 1;
    }
    case 5: {
        /* a stop time before the current time */
        double t;
        memcpy(&t, out + SIM_AT(time), sizeof(t));
        put_int(out, SIM_AT(stop_time_defined), 1);
        put_dbl(out, SIM_AT(stop_time), rndi(2) ? 0.5 * t : -1.0);
        return 1;
    }
    case 6: {
        /* a pivot out of range: beyond N_Z, negative, or below its row while W is valid */
        const int vals[4] = {FFB_N_Z, -1, 100000000, k - 1};
        const int which = rndi(w_valid && k > 0 ? 4 : 3);
        put_int(out, ST_AT(integ.piv) + sizeof(int) * (size_t)k, vals[which]);
        return 1;
    }
    case 7: {
        /* the identity interchange sequence: valid (a wrong factorization is harmless) */
        int j;
        for (j = 0; j < FFB_N_Z; j++) put_int(out, ST_AT(integ.piv) + sizeof(int) * j, j);
        return -1;
    }
    case 8:
        put_int(out, rndi(2) ? ST_AT(integ.jac_valid) : ST_AT(integ.w_valid), rndi(2) ? 2 : -1);
        return 1;
    case 9: put_int(out, ST_AT(integ.jac_age), -1 - rndi(1000)); return 1;
    case 10: {
        static const int bad[] = {-1, FFB_N_METHODS, 1000, INT_MIN};
        put_int(out, ST_AT(integ.method), bad[rndi(4)]);
        return 1;
    }
    case 11:
        if (rndi(2)) {
            put_int(out, ST_AT(integ.error_norm), rndi(2) ? -1 : FFB_N_ERRNORMS);
        } else {
            put_int(out, ST_AT(integ.restart_levels), rndi(2) ? -1 : 21);
        }
        return 1;
    case 12: put_int(out, ST_AT(formulation), rndi(2) ? FFB_N_FORMS : -1); return 1;
    case 13: {
        /* a non-finite real anywhere in the integrator memory */
        const size_t offs[7] = {ST_AT(integ.hmax),   ST_AT(integ.tol), ST_AT(integ.h_next),
                                ST_AT(integ.h_jump), ST_AT(integ.w_h), ST_AT(integ.M0),
                                ST_AT(integ.n_steps)};
        size_t off = offs[rndi(7)];
        if (off == ST_AT(integ.M0)) off += sizeof(double) * (size_t)rndi(4 * FFB_N_Z * FFB_N_Z);
        put_dbl(out, off, nf);
        return 1;
    }
    case 14: put_dbl(out, ST_AT(x) + sizeof(double) * (size_t)rndi(FFB_N_X), nf); return 1;
    case 15: put_dbl(out, ST_AT(p) + sizeof(double) * (size_t)rndi(FFB_NP), nf); return 1;
    case 16:
        /* an elastic DOF beyond the model's validity */
        put_dbl(out, ST_AT(x) + sizeof(double) * (size_t)(FFB_X_U + rndi(FFB_N_U)), 2.0);
        return 1;
    case 17:
        /* the cranks in the elbow-in pose (outside the working mode) */
        put_dbl(out, ST_AT(x) + sizeof(double) * FFB_X_Q, 0.45);
        return 1;
    case 18: {
        /* a degenerate setting in a running state */
        const size_t offs[3] = {ST_AT(integ.hmax), ST_AT(integ.hmin), ST_AT(integ.tol)};
        put_dbl(out, offs[rndi(3)], rndi(2) ? -1.0 : 1e300);
        return 1;
    }
    case 19: put_dbl(out, ST_AT(p), -1.0); return 1; /* E < 0 */
    case 20: put_int(out, ST_AT(reserved), 1 + rndi(100)); return 1;
    default: {
        /* small changes of values and counters: valid */
        double d;
        const size_t off = ST_AT(x) + sizeof(double) * (size_t)(FFB_X_U + rndi(FFB_N_U));
        memcpy(&d, out + off, sizeof(d));
        put_dbl(out, off, d + 1e-9);
        memcpy(&d, out + ST_AT(integ.n_steps), sizeof(d));
        put_dbl(out, ST_AT(integ.n_steps), d + 1.0);
        return -1;
    }
    }
}

/* Applies a random mutation of class m to a copy of v into out (capacity cap); returns the new
 * size. *must_refuse is set when the mutation certainly makes the state invalid. */
static size_t mutate(const valid_state *v, int m, fmi2Byte *out, size_t cap, int *must_refuse)
{
    size_t n = v->size, i, off;
    memcpy(out, v->buf, n);
    *must_refuse = 0;
    switch (m) {
    case MUT_BITFLIP: {
        const int nb = 1 + rndi(8);
        for (i = 0; i < (size_t)nb; i++) {
            off = (size_t)rnd() % n;
            out[off] = (fmi2Byte)(out[off] ^ (1 << rndi(8)));
        }
        break;
    }
    case MUT_BYTES: {
        const size_t len = 1 + (size_t)rndi(32);
        off = (size_t)rnd() % n;
        for (i = off; i < off + len && i < n; i++) out[i] = (fmi2Byte)rnd();
        break;
    }
    case MUT_TRUNCATE:
        n = (size_t)rnd() % v->size;
        *must_refuse = 1;
        break;
    case MUT_EXTEND: {
        const size_t len = 1 + (size_t)rndi(64);
        for (i = n; i < n + len && i < cap; i++) out[i] = (fmi2Byte)rnd();
        n += len;
        *must_refuse = 1;
        break;
    }
    case MUT_INT32: {
        static const int32_t vals[] = {-1, 0, 1, FFB_N_Z, FFB_N_Z - 1, FFB_N_X, 100000000,
                                       INT32_MIN, INT32_MAX, 64, 3};
        off = SER_HEADER + 4 * ((size_t)rnd() % ((n - SER_HEADER) / 4));
        put_u32(out + off, (uint32_t)vals[rndi((int)(sizeof(vals) / sizeof(vals[0])))]);
        break;
    }
    case MUT_REAL: {
        const double vals[] = {NAN, INFINITY, -INFINITY, 1e308, -1e308, DBL_MIN / 4.0,
                               -0.0, 1e16, -1.0, 5e-324};
        const double d = vals[rndi((int)(sizeof(vals) / sizeof(vals[0])))];
        off = SER_HEADER + 8 * ((size_t)rnd() % ((n - SER_HEADER) / 8));
        memcpy(out + off, &d, 8);
        break;
    }
    case MUT_HEADER: {
        const int which = rndi(6);
        if (which == 0) {
            out[rndi(16)] ^= (fmi2Byte)(1 + rndi(255)); /* tag, its zero padding too */
        } else if (which <= 3) {
            static const uint32_t vals[] = {0, 2, 0xffffffffu, 40, 14, 1u << 31, 7};
            put_u32(out + 16 + 4 * (which - 1), vals[rndi(7)] ^ (uint32_t)rndi(2));
            if (memcmp(out, v->buf, n) == 0) out[16 + 4 * (which - 1)] ^= 1; /* a change */
        } else if (which == 4) {
            /* the GUID replaced by bytes that are not text (not valid UTF-8 either) */
            const int len = 1 + rndi(63);
            for (i = 0; i < (size_t)len; i++) out[28 + i] = (fmi2Byte)(0x80 + rndi(128));
        } else {
            out[28 + rndi(64)] ^= (fmi2Byte)(1 + rndi(255)); /* any GUID byte, padding too */
        }
        *must_refuse = 1;
        break;
    }
    case MUT_SWAP: {
        const size_t len = 8 * (1 + (size_t)rndi(8));
        const size_t a = SER_HEADER + 8 * ((size_t)rnd() % ((n - SER_HEADER - len) / 8));
        const size_t b = SER_HEADER + 8 * ((size_t)rnd() % ((n - SER_HEADER - len) / 8));
        fmi2Byte tmp[64];
        memcpy(tmp, out + a, len);
        memmove(out + a, out + b, len);
        memcpy(out + b, tmp, len);
        break;
    }
    case MUT_FIELD: *must_refuse = mutate_field(out); break;
    default: break;
    }
    return n;
}

static int fuzz_states(int n_cases, uint64_t seed)
{
    valid_state vs[3];
    fmi2Component T = instantiate("target");
    fmi2FMUstate sT = NULL, keep = NULL;
    fmi2Byte *mut, *reser;
    size_t cap;
    int counts[N_MUT][2] = {{0}};
    int i, n_accepted = 0;
    const fmi2ValueReference tvr[1] = {FFB_VR_TAU1};
    const fmi2Real tau0 = 0.0;
    double out[6];

    const int def_method = (int)start_of(FMU_INTEGER, FFB_VRI_INTEGRATOR_METHOD);
    const int def_jac = (int)start_of(FMU_INTEGER, FFB_VRI_JACOBIAN_INTERVAL);

    g_rng = seed ? seed : 1;
    memset(vs, 0, sizeof(vs));
    /* frozen Jacobian with its LU and pivots in the state; the default; the W-method */
    if (make_valid_state(&vs[0], 1, def_method, 1, 25) != 0 ||
        make_valid_state(&vs[1], def_jac, def_method, 1, 12) != 0 ||
        make_valid_state(&vs[2], 3, 0, 0, 40) != 0 || !T || initialize(T) != 0 ||
        run_steps(T, 0, 5, NULL) != 0 || fmi2GetFMUstate(T, &sT) != fmi2OK ||
        fmi2GetFMUstate(T, &keep) != fmi2OK) {
        fprintf(stderr, "FAILED: setting up the valid states\n");
        return 1;
    }
    cap = vs[0].size + 128;
    mut = (fmi2Byte *)malloc(cap);
    reser = (fmi2Byte *)malloc(cap);

    /* the valid states themselves: accepted, and they continue like the original run */
    for (i = 0; i < 3; i++) {
        fmi2FMUstate s = NULL;
        EXPECT(fmi2DeSerializeFMUstate(T, vs[i].buf, vs[i].size, &s) == fmi2OK,
               "valid state %d refused", i);
        EXPECT(fmi2SetFMUstate(T, s) == fmi2OK, "valid state %d not set", i);
        EXPECT(run_steps(T, vs[i].k, vs[i].k + 3, out) == 0 && memcmp(out, vs[i].cont,
                                                                       sizeof(out)) == 0,
               "valid state %d does not continue bit for bit", i);
        fmi2FreeFMUstate(T, &s);
    }

    for (i = 0; i < n_cases; i++) {
        const valid_state *v = &vs[rndi(3)];
        const int m = rndi(N_MUT);
        int must_refuse, e0, bad0, overwrite = rndi(4) == 0;
        fmi2FMUstate s = NULL;
        fmi2Status rc;
        size_t n = mutate(v, m, mut, cap, &must_refuse);
        if (overwrite) {
            /* deserialize over an existing state: on refusal it must stay intact */
            s = keep;
        }
        e0 = g_log.n_errors;
        bad0 = g_log.n_bad_text;
        rc = fmi2DeSerializeFMUstate(T, mut, n, &s);
        EXPECT(g_log.n_bad_text == bad0, "case %d (%s): a logged message is not printable text",
               i, mut_names[m]);
        if (rc != fmi2OK) {
            counts[m][0]++;
            EXPECT(must_refuse != -1, "case %d (%s): a valid state was refused", i,
                   mut_names[m]);
            EXPECT(rc == fmi2Error, "case %d (%s): refused with status %d, not fmi2Error", i,
                   mut_names[m], (int)rc);
            EXPECT(g_log.n_errors > e0, "case %d (%s): refused without a message", i,
                   mut_names[m]);
            EXPECT(overwrite ? s == keep : s == NULL,
                   "case %d (%s): the FMUstate pointer changed on refusal", i, mut_names[m]);
            /* the instance is as it was: still in step mode (fmi2SetReal of an input is
             * allowed there only), and every 64 cases a step from its own saved state */
            EXPECT(fmi2SetReal(T, tvr, 1, &tau0) == fmi2OK,
                   "case %d (%s): the instance left step mode after a refused state", i,
                   mut_names[m]);
            if (overwrite || i % 64 == 0) {
                EXPECT(fmi2SetFMUstate(T, keep) == fmi2OK && run_steps(T, 5, 6, out) == 0,
                       "case %d (%s): the kept state is unusable after a refused "
                       "deserialization",
                       i, mut_names[m]);
            }
            continue;
        }
        counts[m][1]++;
        n_accepted++;
        EXPECT(must_refuse != 1, "case %d (%s, field case %d): a certainly invalid state was "
               "accepted", i, mut_names[m], m == MUT_FIELD ? g_field_case : -1);
        EXPECT(fmi2SetFMUstate(T, s) == fmi2OK, "case %d (%s): accepted state cannot be set", i,
               mut_names[m]);
        {
            /* canonical: what was accepted serializes to the same bytes */
            size_t sz = 0;
            EXPECT(fmi2SerializedFMUstateSize(T, s, &sz) == fmi2OK && sz == n &&
                       fmi2SerializeFMUstate(T, s, reser, sz) == fmi2OK &&
                       memcmp(reser, mut, n) == 0,
                   "case %d (%s): accepted state does not serialize to the same bytes", i,
                   mut_names[m]);
        }
        {
            /* getters: finite values or a refusal with a message; then a step */
            double vals[6];
            const fmi2Status g = fmi2GetReal(T, out_vr, 6, vals);
            EXPECT((g == fmi2OK && all_finite(vals, 6)) || (g == fmi2Error),
                   "case %d (%s): getReal gave status %d or non-finite values", i,
                   mut_names[m], (int)g);
            rc = fmi2DoStep(T, v->t, 1e-3, fmi2True);
            EXPECT(rc == fmi2OK || rc == fmi2Discard || rc == fmi2Error,
                   "case %d (%s): doStep status %d", i, mut_names[m], (int)rc);
            if (rc == fmi2OK) {
                EXPECT(fmi2GetReal(T, out_vr, 6, vals) == fmi2OK && all_finite(vals, 6),
                       "case %d (%s): outputs after a step", i, mut_names[m]);
            }
        }
        if (s != keep) fmi2FreeFMUstate(T, &s);
        EXPECT(fmi2SetFMUstate(T, sT) == fmi2OK, "restoring the target instance");
        if (s == keep) {
            /* keep was overwritten by the accepted state: overwrite it again with T's */
            EXPECT(fmi2GetFMUstate(T, &keep) == fmi2OK, "re-creating the kept state");
        }
    }
    fflush(stderr);
    printf("state fuzz: %d cases, %d accepted, %d failures\n", n_cases, n_accepted, g_failures);
    for (i = 0; i < N_MUT; i++) {
        printf("  %-16s refused %5d accepted %5d\n", mut_names[i], counts[i][0], counts[i][1]);
    }
    fmi2FreeFMUstate(T, &sT);
    fmi2FreeFMUstate(T, &keep);
    fmi2FreeInstance(T);
    for (i = 0; i < 3; i++) free(vs[i].buf);
    free(mut);
    free(reser);
    return g_failures == 0 ? 0 : 1;
}


/* ---------------------------------------------------------------- call sequences */

/* States of the FMI 2.0 co-simulation state machine (section 4.2.4) that a master can reach
 * with this FMU (fmi2DoStep never returns fmi2Pending: no stepInProgress/stepCanceled). */
enum { S_INST = 1, S_INIT = 2, S_STEP = 4, S_FAILED = 8, S_TERM = 16, S_ERROR = 32 };
#define S_ALL (S_INST | S_INIT | S_STEP | S_FAILED | S_TERM | S_ERROR)
#define S_GET (S_INIT | S_STEP | S_FAILED | S_TERM | S_ERROR)
#define S_SET (S_INST | S_INIT | S_STEP)

enum {
    C_SETDEBUG, C_SETUP, C_ENTER, C_EXIT, C_TERMINATE, C_RESET, C_GETREAL, C_GETINT,
    C_GETBOOL, C_GETSTRING, C_SETREAL, C_SETINT, C_SETBOOL, C_SETSTRING, C_GETSTATE,
    C_SETSTATE, C_FREESTATE, C_SERIALIZE, C_DIRDER, C_SETINDER, C_GETOUTDER, C_DOSTEP,
    C_CANCEL, C_STATUS, C_REALSTATUS, C_INTSTATUS, C_BOOLSTATUS, C_STRINGSTATUS, N_CALLS
};

/* The standard's table: in which states each function may be called. */
static const struct {
    const char *name;
    int allowed;
} call_table[N_CALLS] = {
    {"fmi2SetDebugLogging", S_ALL},
    {"fmi2SetupExperiment", S_INST},
    {"fmi2EnterInitializationMode", S_INST},
    {"fmi2ExitInitializationMode", S_INIT},
    {"fmi2Terminate", S_STEP | S_FAILED},
    {"fmi2Reset", S_ALL},
    {"fmi2GetReal", S_GET},
    {"fmi2GetInteger", S_GET},
    {"fmi2GetBoolean", S_GET},
    {"fmi2GetString", S_GET},
    {"fmi2SetReal", S_SET},
    {"fmi2SetInteger", S_SET},
    {"fmi2SetBoolean", S_SET},
    {"fmi2SetString", S_SET},
    {"fmi2GetFMUstate", S_ALL},
    {"fmi2SetFMUstate", S_ALL},
    {"fmi2FreeFMUstate", S_ALL},
    {"fmi2SerializeFMUstate", S_ALL},
    {"fmi2GetDirectionalDerivative", S_GET},
    {"fmi2SetRealInputDerivatives", S_SET},
    {"fmi2GetRealOutputDerivatives", S_STEP | S_FAILED | S_TERM | S_ERROR},
    {"fmi2DoStep", S_STEP},
    {"fmi2CancelStep", 0}, /* only in stepInProgress, which this FMU never enters */
    {"fmi2GetStatus", S_STEP | S_FAILED | S_TERM},
    {"fmi2GetRealStatus", S_STEP | S_FAILED | S_TERM},
    {"fmi2GetIntegerStatus", S_STEP | S_FAILED | S_TERM},
    {"fmi2GetBooleanStatus", S_STEP | S_FAILED | S_TERM},
    {"fmi2GetStringStatus", S_STEP | S_FAILED | S_TERM},
};

#define MAX_SAVED 3

/* What the driver knows of the instance (its model of the state machine). */
typedef struct {
    int state;
    double time;        /* current time (S_STEP, S_FAILED, S_TERM) */
    int stop_defined;
    double stop_time;
    double q[2];        /* last crank angles read in a valid state */
    int q_known;
} model_state;

typedef struct {
    fmi2FMUstate s;
    model_state m;
} saved_state;

static const char *state_name(int st)
{
    switch (st) {
    case S_INST: return "instantiated";
    case S_INIT: return "initializationMode";
    case S_STEP: return "stepComplete";
    case S_FAILED: return "stepFailed";
    case S_TERM: return "terminated";
    case S_ERROR: return "error";
    default: return "?";
    }
}

/* Reads q1, q2 in a state where getters are allowed and the values are valid. */
static void refresh_q(fmi2Component c, model_state *m)
{
    const fmi2ValueReference qvr[2] = {FFB_VR_Q1, FFB_VR_Q2};
    double q[2];
    EXPECT(fmi2GetReal(c, qvr, 2, q) == fmi2OK && all_finite(q, 2),
           "reading q in state %s", state_name(m->state));
    memcpy(m->q, q, sizeof(q));
    m->q_known = 1;
}

static const fmi2ValueReference real_readable[] = {
    FFB_VR_Q1, FFB_VR_Q2, FFB_VR_U1, FFB_VR_U18, FFB_VR_XC, FFB_VR_YC, FFB_VR_QD1, FFB_VR_QD2,
    FFB_VR_ENERGY, FFB_VR_TAU1, FFB_VR_TAU2, FFB_VR_INTEGRATOR_HMAX, FFB_VR_INTEGRATOR_TOL,
    FFB_VR_E, FFB_VR_Q1_START, FFB_VR_U_BASE, FFB_VR_UD_BASE + FFB_N_U - 1};
#define N_READABLE ((int)(sizeof(real_readable) / sizeof(real_readable[0])))

/* One random call; returns 0, or -1 when the sequence cannot continue (instance freed). */
static void random_call(fmi2Component c, model_state *m, saved_state *saved, int *n_saved,
                        int *n_illegal, int *n_legal)
{
    const int call = rndi(N_CALLS);
    const int legal = (call_table[call].allowed & m->state) != 0;
    const int good = rndi(4) != 0; /* arguments valid for the call */
    const int e0 = g_log.n_errors;
    fmi2Status rc = fmi2OK;
    int expect_ok = legal && good; /* otherwise fmi2Error, unless noted */
    int new_state = m->state;
    int may_discard = 0;
    fmi2ValueReference vr[3];
    double rv[3];
    fmi2Integer iv[3];
    size_t nvr = (size_t)rndi(3);
    int k;

    switch (call) {
    case C_SETDEBUG: {
        static const fmi2String cats[2] = {"logStatusError", "noSuchCategory"};
        if (good) rc = fmi2SetDebugLogging(c, (fmi2Boolean)rndi(2), (size_t)rndi(2), cats);
        else if (rndi(2)) rc = fmi2SetDebugLogging(c, fmi2True, 2, cats);
        else rc = fmi2SetDebugLogging(c, fmi2True, 1, NULL);
        break;
    }
    case C_SETUP: {
        const int stop = rndi(4) == 0;
        const double t_stop = good ? 0.004 : -1.0;
        rc = fmi2SetupExperiment(c, (fmi2Boolean)rndi(2), 1e-6, good ? 0.0 : NAN,
                                 (fmi2Boolean)(stop || !good), t_stop);
        if (legal && good) {
            m->stop_defined = stop;
            m->stop_time = t_stop;
        }
        break;
    }
    case C_ENTER:
        expect_ok = legal;
        rc = fmi2EnterInitializationMode(c);
        if (legal) new_state = S_INIT;
        break;
    case C_EXIT:
        expect_ok = legal;
        rc = fmi2ExitInitializationMode(c);
        if (legal) {
            new_state = S_STEP;
            m->time = 0.0;
        }
        break;
    case C_TERMINATE:
        expect_ok = legal;
        rc = fmi2Terminate(c);
        if (legal) new_state = S_TERM;
        break;
    case C_RESET:
        expect_ok = legal;
        rc = fmi2Reset(c);
        if (legal) {
            new_state = S_INST;
            m->stop_defined = 0;
            m->q_known = 0;
        }
        break;
    case C_GETREAL: {
        const int null_array = good && nvr > 0 && rndi(8) == 0;
        for (k = 0; k < (int)nvr; k++) vr[k] = real_readable[rndi(N_READABLE)];
        if (!good) {
            if (nvr == 0) nvr = 1;
            vr[rndi((int)nvr)] = 99999u; /* unknown */
        }
        if (null_array) expect_ok = 0;
        rc = fmi2GetReal(c, null_array ? NULL : vr, nvr, rv);
        if (legal && good && !null_array && nvr > 0 && m->state == S_ERROR) {
            /* after an error: the last valid values, or a refusal; never a zeroed state */
            expect_ok = -1;
            if (rc == fmi2OK) {
                const fmi2ValueReference qvr[2] = {FFB_VR_Q1, FFB_VR_Q2};
                double q[2];
                EXPECT(m->q_known, "fmi2GetReal answered in the error state of an instance "
                                   "that never had a valid state");
                if (m->q_known) {
                    EXPECT(fmi2GetReal(c, qvr, 2, q) == fmi2OK && q[0] == m->q[0] &&
                               q[1] == m->q[1],
                           "fmi2GetReal in the error state: q = (%g, %g), last valid (%g, %g)",
                           q[0], q[1], m->q[0], m->q[1]);
                }
            }
        }
        if (legal && rc == fmi2OK) {
            EXPECT(all_finite(rv, (int)nvr), "fmi2GetReal gave non-finite values");
        }
        break;
    }
    case C_GETINT: {
        /* the parameters and a counter the runtime keeps as a double */
        static const fmi2ValueReference ivrs[5] = {
            FFB_VRI_FORMULATION, FFB_VRI_INTEGRATOR_METHOD, FFB_VRI_JACOBIAN_INTERVAL,
            FFB_VRI_INTEGRATOR_RESTART_LEVELS, FFB_VRI_INTEGRATOR_SUBSTEPS};
        for (k = 0; k < (int)nvr; k++) vr[k] = ivrs[rndi(5)];
        if (!good) vr[0] = 77u, nvr = 1;
        rc = fmi2GetInteger(c, vr, nvr, iv);
        if (legal && good && m->state == S_ERROR && !m->q_known) expect_ok = -1;
        break;
    }
    case C_GETBOOL: {
        fmi2Boolean bv[3];
        vr[0] = 0u;
        nvr = good ? 0 : 1;
        rc = fmi2GetBoolean(c, vr, nvr, bv);
        break;
    }
    case C_GETSTRING: {
        fmi2String sv[3];
        vr[0] = 0u;
        nvr = good ? 0 : 1;
        rc = fmi2GetString(c, vr, nvr, sv);
        break;
    }
    case C_SETREAL: {
        /* good: inputs any time, parameters (their default values) before initialization */
        nvr = 1 + (size_t)rndi(2);
        for (k = 0; k < (int)nvr; k++) {
            if (m->state == S_STEP || rndi(2)) {
                vr[k] = rndi(2) ? FFB_VR_TAU1 : FFB_VR_TAU2;
                rv[k] = rndi(16) == 0 ? 1e6 : 2.0 * rndu() - 1.0; /* 1e6 N.m diverges */
            } else {
                const int ip = rndi(FFB_NP);
                vr[k] = (fmi2ValueReference)(FFB_VR_E + ip);
                rv[k] = start_of(FMU_REAL, vr[k]);
            }
        }
        if (!good) {
            switch (rndi(4)) {
            case 0: rv[0] = NAN; break;
            case 1: vr[0] = FFB_VR_Q1; break;        /* an output */
            case 2: vr[0] = 99999u; break;           /* unknown */
            default:
                vr[0] = FFB_VR_M;                   /* a parameter */
                rv[0] = start_of(FMU_REAL, FFB_VR_M);
                if (m->state != S_STEP) vr[0] = 99998u;
                break;
            }
        }
        rc = fmi2SetReal(c, vr, nvr, rv);
        break;
    }
    case C_SETINT: {
        static const fmi2ValueReference ivrs[4] = {
            FFB_VRI_FORMULATION, FFB_VRI_INTEGRATOR_METHOD, FFB_VRI_JACOBIAN_INTERVAL,
            FFB_VRI_INTEGRATOR_RESTART_LEVELS};
        const int which = rndi(4);
        vr[0] = ivrs[which];
        iv[0] = good ? (fmi2Integer)start_of(FMU_INTEGER, vr[0])
                     : (rndi(2) || which == 2 ? -5 : 1000);
        nvr = 1;
        if (m->state == S_STEP) expect_ok = 0; /* fixed parameters */
        rc = fmi2SetInteger(c, vr, nvr, iv);
        break;
    }
    case C_SETBOOL: {
        const fmi2Boolean bv[1] = {fmi2True};
        vr[0] = 0u;
        rc = fmi2SetBoolean(c, vr, good ? 0 : 1, bv);
        break;
    }
    case C_SETSTRING: {
        const fmi2String sv[1] = {"x"};
        vr[0] = 0u;
        rc = fmi2SetString(c, vr, good ? 0 : 1, sv);
        break;
    }
    case C_GETSTATE: {
        if (!good) {
            rc = fmi2GetFMUstate(c, NULL);
        } else {
            const int slot = rndi(MAX_SAVED);
            rc = fmi2GetFMUstate(c, &saved[slot].s);
            if (legal && rc == fmi2OK) {
                saved[slot].m = *m;
                if (slot >= *n_saved) *n_saved = slot + 1;
            }
        }
        break;
    }
    case C_SETSTATE: {
        const int slot = rndi(MAX_SAVED);
        if (!good || saved[slot].s == NULL) {
            expect_ok = 0;
            rc = fmi2SetFMUstate(c, NULL);
        } else {
            rc = fmi2SetFMUstate(c, saved[slot].s);
            if (legal) {
                const int st = m->state;
                *m = saved[slot].m;
                new_state = m->state;
                (void)st;
            }
        }
        break;
    }
    case C_FREESTATE: {
        const int slot = rndi(MAX_SAVED);
        rc = fmi2FreeFMUstate(c, good ? &saved[slot].s : NULL);
        break;
    }
    case C_SERIALIZE: {
        /* size, serialize, deserialize of a saved state (a round trip) */
        const int slot = rndi(MAX_SAVED);
        size_t sz = 0;
        if (!good || saved[slot].s == NULL) {
            expect_ok = 0;
            rc = fmi2SerializedFMUstateSize(c, NULL, &sz);
        } else {
            rc = fmi2SerializedFMUstateSize(c, saved[slot].s, &sz);
            if (rc == fmi2OK) {
                fmi2Byte *b = (fmi2Byte *)malloc(sz);
                rc = fmi2SerializeFMUstate(c, saved[slot].s, b, sz);
                if (rc == fmi2OK) rc = fmi2DeSerializeFMUstate(c, b, sz, &saved[slot].s);
                free(b);
            }
        }
        break;
    }
    case C_DIRDER: {
        const fmi2ValueReference u[1] = {FFB_VR_Q1}, z[1] = {FFB_VR_TAU1};
        const fmi2Real dz[1] = {1.0};
        fmi2Real du[1];
        expect_ok = 0; /* not supported: refused with a message */
        rc = fmi2GetDirectionalDerivative(c, u, 1, z, 1, dz, du);
        break;
    }
    case C_SETINDER: {
        const fmi2Integer order[1] = {1};
        vr[0] = FFB_VR_TAU1;
        rv[0] = 1.0;
        rc = fmi2SetRealInputDerivatives(c, vr, good ? 0 : 1, order, rv);
        break;
    }
    case C_GETOUTDER: {
        const fmi2Integer order[1] = {1};
        vr[0] = FFB_VR_Q1;
        rc = fmi2GetRealOutputDerivatives(c, vr, good ? 0 : 1, order, rv);
        break;
    }
    case C_DOSTEP: {
        double t = m->time, H = 1e-3;
        if (!good) {
            switch (rndi(6)) {
            case 0: t += 0.5; break;
            case 1: H = 0.0; break;
            case 2: H = NAN; break;
            case 3: H = 1e16; break;
            case 4: H = 5e-324; break;
            default: H = -1e-3; break;
            }
        }
        if (m->stop_defined && t + H > m->stop_time + 1e-9) expect_ok = 0;
        rc = fmi2DoStep(c, t, H, (fmi2Boolean)rndi(2));
        may_discard = legal && expect_ok;
        if (legal && expect_ok && rc == fmi2OK) m->time = t + H;
        if (legal && expect_ok && rc == fmi2Discard) new_state = S_FAILED;
        break;
    }
    case C_CANCEL:
        rc = fmi2CancelStep(c);
        break;
    default: {
        /* the status functions: with a NULL pointer (bad) or a kind */
        const fmi2StatusKind kind = (fmi2StatusKind)rndi(4);
        fmi2Status sv;
        fmi2Real r;
        fmi2Integer i;
        fmi2Boolean b;
        fmi2String str;
        switch (call) {
        case C_STATUS: rc = fmi2GetStatus(c, kind, good ? &sv : NULL); break;
        case C_REALSTATUS: rc = fmi2GetRealStatus(c, kind, good ? &r : NULL); break;
        case C_INTSTATUS: rc = fmi2GetIntegerStatus(c, kind, good ? &i : NULL); break;
        case C_BOOLSTATUS: rc = fmi2GetBooleanStatus(c, kind, good ? &b : NULL); break;
        default: rc = fmi2GetStringStatus(c, kind, good ? &str : NULL); break;
        }
        if (legal && good) {
            /* a status the FMU does not provide is fmi2Discard (no state change) */
            expect_ok = -1;
            EXPECT(rc == fmi2OK || rc == fmi2Discard, "%s(%d) returned %d",
                   call_table[call].name, (int)kind, (int)rc);
        }
        break;
    }
    }

    if (!legal) {
        (*n_illegal)++;
        EXPECT(rc == fmi2Error, "%s in state %s: status %d, expected fmi2Error",
               call_table[call].name, state_name(m->state), (int)rc);
        EXPECT(g_log.n_errors > e0 && strstr(g_log.last, call_table[call].name) != NULL,
               "%s in state %s: refused without a message naming the function",
               call_table[call].name, state_name(m->state));
        m->state = S_ERROR;
        return;
    }
    (*n_legal)++;
    if (expect_ok == 1) {
        if (may_discard) {
            EXPECT(rc == fmi2OK || rc == fmi2Discard, "%s in state %s: status %d",
                   call_table[call].name, state_name(m->state), (int)rc);
        } else {
            EXPECT(rc == fmi2OK, "%s in state %s with valid arguments: status %d",
                   call_table[call].name, state_name(m->state), (int)rc);
        }
    } else if (expect_ok == 0) {
        EXPECT(rc == fmi2Error, "%s in state %s with invalid arguments: status %d",
               call_table[call].name, state_name(m->state), (int)rc);
        EXPECT(g_log.n_errors > e0, "%s in state %s: refused without a message",
               call_table[call].name, state_name(m->state));
    } else if (rc == fmi2Error) {
        EXPECT(g_log.n_errors > e0, "%s in state %s: refused without a message",
               call_table[call].name, state_name(m->state));
    }
    if (rc == fmi2Error) {
        new_state = S_ERROR;
    } else if (rc == fmi2Discard && call == C_DOSTEP) {
        EXPECT(g_log.n_errors > e0, "a discarded step without a message");
    }
    m->state = new_state;
    if (rc == fmi2OK && (m->state & (S_INIT | S_STEP | S_TERM | S_FAILED)) &&
        (call == C_ENTER || call == C_EXIT || call == C_DOSTEP || call == C_SETSTATE ||
         call == C_SETREAL)) {
        refresh_q(c, m);
    }
    if (rc == fmi2Discard && call == C_DOSTEP) refresh_q(c, m);
}

static int fuzz_calls(int n_seq, uint64_t seed)
{
    double ref[6], out[6];
    int i, n_illegal = 0, n_legal = 0, n_calls_total = 0;
    fmi2Component c;

    g_rng = seed ? seed : 1;
    /* reference: a fresh instance, 5 impulse steps */
    c = instantiate("reference");
    if (!c || initialize(c) != 0 || run_steps(c, 0, 5, ref) != 0) {
        fprintf(stderr, "FAILED: reference run\n");
        return 1;
    }
    fmi2FreeInstance(c);
    {
        /* instantiation itself: wrong GUID, type, missing callbacks -> NULL with a message */
        const int e0 = g_log.n_errors;
        EXPECT(fmi2Instantiate("x", fmi2CoSimulation, "{00000000}", "", &callbacks, 0, 0) ==
                   NULL, "wrong GUID accepted");
        EXPECT(fmi2Instantiate("x", fmi2ModelExchange, FMU_GUID, "", &callbacks, 0, 0) == NULL,
               "model exchange accepted");
        EXPECT(fmi2Instantiate("x", fmi2CoSimulation, NULL, "", &callbacks, 0, 0) == NULL,
               "NULL GUID accepted");
        EXPECT(fmi2Instantiate("", fmi2CoSimulation, FMU_GUID, "", &callbacks, 0, 0) == NULL,
               "empty instance name accepted");
        EXPECT(g_log.n_errors == e0 + 4, "instantiation refusals not all logged");
    }
    for (i = 0; i < n_seq; i++) {
        model_state m;
        saved_state saved[MAX_SAVED];
        int n_saved = 0, j;
        const int len = 5 + rndi(40);
        c = instantiate("seq");
        if (!c) {
            EXPECT(0, "instantiate");
            break;
        }
        memset(&m, 0, sizeof(m));
        memset(saved, 0, sizeof(saved));
        m.state = S_INST;
        for (j = 0; j < len; j++) {
            /* bias towards progress: a legal lifecycle call now and then */
            if (m.state == S_ERROR && rndi(3) == 0) {
                EXPECT(fmi2Reset(c) == fmi2OK, "reset from the error state");
                m.state = S_INST;
                m.stop_defined = 0;
                m.q_known = 0;
            } else if (rndi(3) == 0) {
                if (m.state == S_INST) {
                    if (fmi2SetupExperiment(c, 0, 0, 0, 0, 0) == fmi2OK &&
                        fmi2EnterInitializationMode(c) == fmi2OK) {
                        m.state = S_INIT;
                        m.stop_defined = 0;
                        refresh_q(c, &m);
                    } else {
                        EXPECT(0, "setup and enter initialization from instantiated");
                    }
                } else if (m.state == S_INIT) {
                    EXPECT(fmi2ExitInitializationMode(c) == fmi2OK, "exit initialization");
                    m.state = S_STEP;
                    m.time = 0.0;
                    refresh_q(c, &m);
                }
            }
            random_call(c, &m, saved, &n_saved, &n_illegal, &n_legal);
            n_calls_total++;
        }
        /* a legal sequence after whatever happened: reset, initialize, 5 steps, equal to a
         * fresh instance bit for bit */
        EXPECT(fmi2Reset(c) == fmi2OK, "sequence %d: reset from state %s", i,
               state_name(m.state));
        EXPECT(initialize(c) == 0 && run_steps(c, 0, 5, out) == 0 &&
                   memcmp(out, ref, sizeof(out)) == 0,
               "sequence %d: the run after the sequence differs from a fresh instance", i);
        for (j = 0; j < MAX_SAVED; j++) {
            if (saved[j].s) EXPECT(fmi2FreeFMUstate(c, &saved[j].s) == fmi2OK, "free state");
        }
        fmi2FreeInstance(c);
    }
    printf("call sequences: %d sequences, %d calls (%d legal, %d illegal), %d failures\n",
           n_seq, n_calls_total, n_legal, n_illegal, g_failures);
    return g_failures == 0 ? 0 : 1;
}

/* ---------------------------------------------------------------- bounded work */

/* An initialized instance with one Real setting changed before initialization; NULL when the
 * setting or the initialization is refused (then *refused_msg holds the message). */
static fmi2Component with_setting(fmi2ValueReference r, double v, int *refused)
{
    fmi2Component c = instantiate("bounds");
    *refused = 0;
    if (!c) return NULL;
    if (fmi2SetReal(c, &r, 1, &v) != fmi2OK || initialize(c) != 0) {
        *refused = 1;
        fmi2FreeInstance(c);
        return NULL;
    }
    return c;
}

static int bounds(void)
{
    int refused, e0;
    fmi2Component c;
    fmi2Status rc;
    double q[6];

    /* a huge step: refused at once (the substep count does not fit, no cast overflow) */
    c = with_setting(FFB_VR_TAU1, 0.0, &refused);
    EXPECT(c != NULL, "default instance");
    e0 = g_log.n_errors;
    rc = fmi2DoStep(c, 0.0, 1e16, fmi2True);
    EXPECT(rc == fmi2Error && g_log.n_errors > e0 && strstr(g_log.last, "maximum"),
           "doStep(0, 1e16): status %d", (int)rc);
    EXPECT(fmi2GetReal(c, out_vr, 6, q) == fmi2OK && all_finite(q, 6) &&
               q[0] == start_of(FMU_REAL, FFB_VR_Q1_START),
           "after the refused huge step the state is the start state");
    fmi2FreeInstance(c);
    /* a legal but long step: more than the maximum work per call */
    c = with_setting(FFB_VR_TAU1, 0.0, &refused);
    e0 = g_log.n_errors;
    rc = fmi2DoStep(c, 0.0, 1e5, fmi2True);
    EXPECT(rc == fmi2Error && g_log.n_errors > e0 && strstr(g_log.last, "maximum"),
           "doStep(0, 1e5): status %d", (int)rc);
    fmi2FreeInstance(c);
    /* a subnormal step: its own message */
    c = with_setting(FFB_VR_TAU1, 0.0, &refused);
    e0 = g_log.n_errors;
    rc = fmi2DoStep(c, 0.0, 5e-324, fmi2True);
    EXPECT(rc == fmi2Error && g_log.n_errors > e0 && strstr(g_log.last, "subnormal") &&
               !strstr(g_log.last, "divergence"),
           "doStep(0, 5e-324): status %d", (int)rc);
    fmi2FreeInstance(c);
    /* degenerate integrator settings are refused before the run */
    {
        static const struct {
            fmi2ValueReference vr;
            double v;
            const char *name;
        } bad[] = {
            {FFB_VR_INTEGRATOR_HMAX, 1e-300, "integrator_hmax"},
            {FFB_VR_INTEGRATOR_HMAX, 0.0, "integrator_hmax"},
            {FFB_VR_INTEGRATOR_HMAX, 1e300, "integrator_hmax"},
            {FFB_VR_INTEGRATOR_TOL, 0.0, "integrator_tol"},
            {FFB_VR_INTEGRATOR_TOL, 1e-300, "integrator_tol"},
            {FFB_VR_INTEGRATOR_TOL, 10.0, "integrator_tol"},
            {FFB_VR_INTEGRATOR_HMIN, -1e-3, "integrator_hmin"},
            {FFB_VR_INTEGRATOR_HMIN, 1e300, "integrator_hmin"},
        };
        size_t i;
        for (i = 0; i < sizeof(bad) / sizeof(bad[0]); i++) {
            e0 = g_log.n_errors;
            c = with_setting(bad[i].vr, bad[i].v, &refused);
            EXPECT(c == NULL && refused && g_log.n_errors > e0 &&
                       strstr(g_log.last, bad[i].name),
                   "%s = %g accepted", bad[i].name, bad[i].v);
            if (c) fmi2FreeInstance(c);
        }
    }
    printf("bounds: %d failures\n", g_failures);
    return g_failures == 0 ? 0 : 1;
}

int main(int argc, char **argv)
{
    const char *v = getenv("FFB_FUZZ_VERBOSE");
    g_verbose = v && v[0] == '1';
    setvbuf(stdout, NULL, _IONBF, 0); /* the counts survive an exit by a sanitizer */
    if (argc >= 4 && strcmp(argv[1], "state") == 0) {
        return fuzz_states(atoi(argv[2]), (uint64_t)strtoull(argv[3], NULL, 10));
    }
    if (argc >= 4 && strcmp(argv[1], "calls") == 0) {
        return fuzz_calls(atoi(argv[2]), (uint64_t)strtoull(argv[3], NULL, 10));
    }
    if (argc >= 2 && strcmp(argv[1], "bounds") == 0) return bounds();
    fprintf(stderr, "usage: %s state N SEED | calls N SEED | bounds\n", argv[0]);
    return 2;
}
