/*
 * ffb_model_glue.c - see ffb_model_glue.h.
 */
#include <stddef.h>

#include "ffb_model_glue.h"
#include "ffb_model.h"

typedef int (*ffb_cas_fn)(const casadi_real **arg, casadi_real **res, casadi_int *iw,
                          casadi_real *w, int mem);
typedef int (*ffb_cas_work_fn)(casadi_int *sz_arg, casadi_int *sz_res, casadi_int *sz_iw,
                               casadi_int *sz_w);

/* One entry per formulation of the registry (FFB_FORMULATIONS(X) in the generated ffb_enums.h
 * expands X(name) for each, in id order). */
#define FFB_WORK_FNS(F)                                                                       \
    ffb_##F##_mass_work, ffb_##F##_force_work, ffb_##F##_resjac_work, ffb_##F##_energy_work,    \
        ffb_##F##_residual_work,
static const ffb_cas_work_fn ffb_work_fns[] = {FFB_FORMULATIONS(FFB_WORK_FNS) ffb_outputs_work,
                                               ffb_assembly_work};

#define FFB_FN(F, what) ffb_##F##_##what,
#define FFB_MASS_FN(F) FFB_FN(F, mass)
#define FFB_FORCE_FN(F) FFB_FN(F, force)
#define FFB_RESJAC_FN(F) FFB_FN(F, resjac)
#define FFB_ENERGY_FN(F) FFB_FN(F, energy)
#define FFB_RESIDUAL_FN(F) FFB_FN(F, residual)
static const ffb_cas_fn ffb_mass_fns[FFB_N_FORMS] = {FFB_FORMULATIONS(FFB_MASS_FN)};
static const ffb_cas_fn ffb_force_fns[FFB_N_FORMS] = {FFB_FORMULATIONS(FFB_FORCE_FN)};
static const ffb_cas_fn ffb_resjac_fns[FFB_N_FORMS] = {FFB_FORMULATIONS(FFB_RESJAC_FN)};
static const ffb_cas_fn ffb_energy_fns[FFB_N_FORMS] = {FFB_FORMULATIONS(FFB_ENERGY_FN)};
static const ffb_cas_fn ffb_residual_fns[FFB_N_FORMS] = {FFB_FORMULATIONS(FFB_RESIDUAL_FN)};

int ffb_model_work_init(ffb_model_work *mw, ffb_alloc_fn alloc_fn, ffb_free_fn free_fn)
{
    casadi_int n_arg = 0, n_res = 0, n_iw = 0, n_w = 0;
    size_t k;
    mw->arg = NULL;
    mw->res = NULL;
    mw->iw = NULL;
    mw->w = NULL;
    mw->free_fn = free_fn;
    for (k = 0; k < sizeof(ffb_work_fns) / sizeof(ffb_work_fns[0]); k++) {
        casadi_int a = 0, r = 0, i = 0, w = 0;
        if (ffb_work_fns[k](&a, &r, &i, &w) != 0) {
            return -1;
        }
        if (a > n_arg) n_arg = a;
        if (r > n_res) n_res = r;
        if (i > n_iw) n_iw = i;
        if (w > n_w) n_w = w;
    }
    /* at least one element each so that the pointers are valid */
    mw->arg = (const double **)alloc_fn((size_t)n_arg + 1, sizeof(const double *));
    mw->res = (double **)alloc_fn((size_t)n_res + 1, sizeof(double *));
    mw->iw = alloc_fn((size_t)n_iw + 1, sizeof(casadi_int));
    mw->w = (double *)alloc_fn((size_t)n_w + 1, sizeof(double));
    if (!mw->arg || !mw->res || !mw->iw || !mw->w) {
        ffb_model_work_free(mw);
        return -1;
    }
    return 0;
}

void ffb_model_work_free(ffb_model_work *mw)
{
    if (mw->free_fn) {
        if (mw->arg) mw->free_fn((void *)mw->arg);
        if (mw->res) mw->free_fn(mw->res);
        if (mw->iw) mw->free_fn(mw->iw);
        if (mw->w) mw->free_fn(mw->w);
    }
    mw->arg = NULL;
    mw->res = NULL;
    mw->iw = NULL;
    mw->w = NULL;
}

static int ffb_call(ffb_model_work *mw, ffb_cas_fn fn)
{
    return fn(mw->arg, mw->res, (casadi_int *)mw->iw, mw->w, 0);
}

int ffb_form_valid(int form) { return form >= 0 && form < FFB_N_FORMS; }

int ffb_eval_mass(ffb_model_work *mw, int form, const double *x, const double *p, double *M)
{
    if (!ffb_form_valid(form)) return -1;
    mw->arg[0] = x;
    mw->arg[1] = p;
    mw->res[0] = M;
    return ffb_call(mw, ffb_mass_fns[form]);
}

int ffb_eval_force(ffb_model_work *mw, int form, const double *x, const double *tau,
                   const double *p, double *f)
{
    if (!ffb_form_valid(form)) return -1;
    mw->arg[0] = x;
    mw->arg[1] = tau;
    mw->arg[2] = p;
    mw->res[0] = f;
    return ffb_call(mw, ffb_force_fns[form]);
}

int ffb_eval_resjac(ffb_model_work *mw, int form, const double *x, const double *tau,
                    const double *a, const double *p, double *J)
{
    if (!ffb_form_valid(form)) return -1;
    mw->arg[0] = x;
    mw->arg[1] = tau;
    mw->arg[2] = a;
    mw->arg[3] = p;
    mw->res[0] = J;
    return ffb_call(mw, ffb_resjac_fns[form]);
}

int ffb_eval_residual(ffb_model_work *mw, int form, const double *x, const double *tau,
                      const double *a, const double *p, double *r)
{
    if (!ffb_form_valid(form)) return -1;
    mw->arg[0] = x;
    mw->arg[1] = tau;
    mw->arg[2] = a;
    mw->arg[3] = p;
    mw->res[0] = r;
    return ffb_call(mw, ffb_residual_fns[form]);
}

int ffb_eval_energy(ffb_model_work *mw, int form, const double *x, const double *p, double *E)
{
    if (!ffb_form_valid(form)) return -1;
    mw->arg[0] = x;
    mw->arg[1] = p;
    mw->res[0] = E;
    return ffb_call(mw, ffb_energy_fns[form]);
}

int ffb_eval_outputs(ffb_model_work *mw, const double *x, const double *p, double *xy)
{
    mw->arg[0] = x;
    mw->arg[1] = p;
    mw->res[0] = xy;
    return ffb_call(mw, ffb_outputs);
}

int ffb_eval_assembly(ffb_model_work *mw, const double *q, const double *p, double *chk)
{
    mw->arg[0] = q;
    mw->arg[1] = p;
    mw->res[0] = chk;
    return ffb_call(mw, ffb_assembly);
}
