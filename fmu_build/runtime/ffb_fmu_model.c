/*
 * ffb_fmu_model.c - the flexible five-bar behind the generic FMI glue (fmu_model.h).
 *
 * The state and the parameters are read and written by the glue through the generated
 * variable table; this file adds what the table cannot say: the state from the start values,
 * the checks that need the model (error control needs a RODAS method, an assemblable start pose
 * in the elbow-out working mode, a positive definite mass matrix), the computed outputs and
 * the step, which the integrator (ffb_integrator.c) takes.
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "ffb_fmu_model.h"
#include "ffb_linalg.h"
#include "fmu_model.h"

static ffb_state *ffb_st(fmu_instance *in) { return (ffb_state *)in->state; }

static ffb_scratch *ffb_sc(fmu_instance *in) { return (ffb_scratch *)in->model; }

size_t fmu_model_state_size(void) { return sizeof(ffb_state); }

int fmu_model_create(fmu_instance *in)
{
    ffb_scratch *sc = (ffb_scratch *)in->cb.allocateMemory(1, sizeof(ffb_scratch));
    if (!sc) return -1;
    memset(sc, 0, sizeof(*sc));
    if (ffb_model_work_init(&sc->mw, in->cb.allocateMemory, in->cb.freeMemory) != 0) {
        in->cb.freeMemory(sc);
        return -1;
    }
    sc->sc.tab_method = -1;
    in->model = sc;
    return 0;
}

void fmu_model_destroy(fmu_instance *in)
{
    ffb_scratch *sc = ffb_sc(in);
    if (!sc) return;
    ffb_model_work_free(&sc->mw);
    in->cb.freeMemory(sc);
    in->model = NULL;
}

void fmu_model_defaults(fmu_instance *in)
{
    /* the glue zeroed the state and wrote the table's start values (the integrator settings
     * among them): the integrator starts with no Jacobian, at rest, with zero statistics */
    ffb_integ_invalidate(&ffb_st(in)->integ);
    ffb_sc(in)->sc.tab_method = -1;
}

void fmu_model_sync(fmu_instance *in)
{
    ffb_state *s = ffb_st(in);
    int k;
    memset(s->x, 0, sizeof(s->x));
    for (k = 0; k < FFB_N_Q; k++) {
        s->x[FFB_X_QD + k] = s->qd_start[k];
        s->x[FFB_X_Q + k] = s->q_start[k];
    }
}

void fmu_model_parameters_changed(fmu_instance *in) { ffb_integ_invalidate(&ffb_st(in)->integ); }

fmi2Status fmu_model_validate(fmu_instance *in, const char *fn)
{
    ffb_state *s = ffb_st(in);
    ffb_scratch *sc = ffb_sc(in);
    double chk[3];
    int rc;
    if (s->integ.error_control && !ffb_method_has_error_estimate(s->integ.method)) {
        return fmu_fail(in, fn,
                        "integrator_error_control = 1 (error control with integrator_tol) "
                        "needs a RODAS method; set it to 0 for fixed substeps");
    }
    if (ffb_eval_assembly(&sc->mw, s->q_start, s->p, chk) != 0 || !ffb_all_finite(chk, 3)) {
        return fmu_fail(in, fn, "assembly check failed for q_start = (%g, %g)", s->q_start[0],
                        s->q_start[1]);
    }
    if (!(chk[0] > 0.0)) {
        return fmu_fail(in, fn,
                        "the mechanism cannot be assembled at q1_start = %g rad, q2_start = %g "
                        "rad with the given lengths (L2^2 - a^2 = %g m^2 <= 0)",
                        s->q_start[0], s->q_start[1], chk[0]);
    }
    if (!(chk[1] > 0.0) || !(chk[2] < 0.0)) {
        return fmu_fail(in, fn,
                        "start pose q1_start = %g rad, q2_start = %g rad is outside the "
                        "elbow-out working mode (sB = %g must be > 0, sD = %g must be < 0)",
                        s->q_start[0], s->q_start[1], chk[1], chk[2]);
    }
    fmu_model_sync(in);
    rc = ffb_accelerations(&sc->mw, s->formulation, s->x, s->tau, s->p, sc->Ms, sc->acc);
    if (rc == FFB_INTEG_MASS_NOT_SPD) {
        return fmu_fail(in, fn, "mass matrix not positive definite at the start pose");
    }
    if (rc != FFB_INTEG_OK) {
        return fmu_fail(in, fn, "model evaluation at the start pose failed (code %d)", rc);
    }
    return fmi2OK;
}

int fmu_model_get_computed(fmu_instance *in, int k, double *value)
{
    ffb_state *s = ffb_st(in);
    ffb_scratch *sc = ffb_sc(in);
    switch (k) {
    case FFB_COMPUTED_XC:
    case FFB_COMPUTED_YC: {
        double xy[2];
        if (ffb_eval_outputs(&sc->mw, s->x, s->p, xy) != 0) return -1;
        *value = xy[k == FFB_COMPUTED_XC ? 0 : 1];
        return 0;
    }
    case FFB_COMPUTED_ENERGY: return ffb_eval_energy(&sc->mw, s->formulation, s->x, s->p, value);
    default: return -1;
    }
}

fmi2Status fmu_model_do_step(fmu_instance *in, double h, double *t_done, char *msg,
                             size_t msg_len)
{
    ffb_state *s = ffb_st(in);
    ffb_scratch *sc = ffb_sc(in);
    const int rc = ffb_integ_advance(&s->integ, &sc->sc, &sc->mw, s->formulation, s->p, s->tau,
                                     s->x, h, t_done, msg, msg_len);
    if (rc == FFB_INTEG_OK) return fmi2OK;
    return rc == FFB_INTEG_BAD_SETTINGS ? fmi2Error : fmi2Discard;
}

/* The state has no padding (every byte of a serialized state is a field that
 * fmu_model_state_check validates): its size is the sum of its members'. */
typedef char ffb_integ_state_has_no_padding
    [sizeof(ffb_integ_state) == 8 * sizeof(int) + (9 + 4 * FFB_N_Z * FFB_N_Z + 6) * sizeof(double) +
                                    (FFB_N_Z + FFB_N_Z % 2) * sizeof(int)
         ? 1
         : -1];
typedef char ffb_state_has_no_padding
    [sizeof(ffb_state) ==
             sizeof(ffb_integ_state) +
                 (FFB_N_X + 3 * FFB_N_Q + FFB_NP + FFB_N_SPARE_REAL + 1) * sizeof(double) +
                 (2 + FFB_N_SPARE_INT + 1 + (FFB_N_SPARE_INT + 1) % 2) * sizeof(int)
         ? 1
         : -1];

const char *fmu_model_state_check(fmu_instance *in, const void *state, int phase, char *buf,
                                  size_t n)
{
    const ffb_state *s = (const ffb_state *)state;
    const char *bad;
    size_t k;
    if (!ffb_all_finite(s->x, FFB_N_X) || !ffb_all_finite(s->tau, FFB_N_Q) ||
        !ffb_all_finite(s->p, FFB_NP) || !ffb_all_finite(s->q_start, FFB_N_Q) ||
        !ffb_all_finite(s->qd_start, FFB_N_Q) ||
        !ffb_all_finite(s->spare_real, FFB_N_SPARE_REAL + 1)) {
        snprintf(buf, n, "a state value, input or parameter is not finite");
        return buf;
    }
    if (!ffb_form_valid(s->formulation) || !ffb_method_name(s->integ.method)) {
        snprintf(buf, n, "formulation %d or integrator method %d unknown", s->formulation,
                 s->integ.method);
        return buf;
    }
    for (k = 0; k < sizeof(s->reserved) / sizeof(s->reserved[0]); k++) {
        if (s->reserved[k] != 0) {
            snprintf(buf, n, "reserved slot %d is %d, not 0", (int)k, s->reserved[k]);
            return buf;
        }
    }
    if (s->spare_int[FFB_N_SPARE_INT] != 0 || s->spare_real[FFB_N_SPARE_REAL] != 0.0) {
        snprintf(buf, n, "the unused spare slots are not 0");
        return buf;
    }
    bad = ffb_integ_state_check(&s->integ, buf, n);
    if (bad) return bad;
    for (k = 0; k < FFB_N_U; k++) {
        if (fabs(s->x[FFB_X_U + k]) > FFB_U_LIMIT) {
            snprintf(buf, n, "elastic DOF %d = %g is beyond the model's validity", (int)k + 1,
                     s->x[FFB_X_U + k]);
            return buf;
        }
    }
    if (phase & (FMU_PH_STEP | FMU_PH_TERMINATED)) {
        /* a running state: settings as fmi2ExitInitializationMode accepts them, the cranks in
         * the elbow-out working mode */
        double chk[3];
        if (s->integ.error_control && !ffb_method_has_error_estimate(s->integ.method)) {
            snprintf(buf, n, "error control with a method without an error estimate");
            return buf;
        }
        if (ffb_eval_assembly(&ffb_sc(in)->mw, s->x + FFB_X_Q, s->p, chk) != 0 ||
            !(chk[0] > 0.0) || !(chk[1] > 0.0) || !(chk[2] < 0.0)) {
            snprintf(buf, n, "the crank angles (%g, %g) are outside the elbow-out working mode",
                     s->x[FFB_X_Q], s->x[FFB_X_Q + 1]);
            return buf;
        }
    }
    return NULL;
}
