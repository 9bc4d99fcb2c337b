/*
 * ffb_model_glue.h - typed access to the CasADi-generated model functions (see INTERFACE.md).
 *
 * The generated code (ffb_model.c/.h, ffb_model_info.h) is pure: every call gets its argument,
 * result and work arrays from the caller. This module owns one set of such work arrays per FMU
 * instance, sized for the largest generated function, so instances never share memory.
 */
#ifndef FFB_MODEL_GLUE_H
#define FFB_MODEL_GLUE_H

#include "ffb_model_info.h"

enum { FFB_FORM_ERLS = 0, FFB_FORM_CONSISTENT = 1, FFB_N_FORMS = 2 };

typedef void *(*ffb_alloc_fn)(size_t nobj, size_t size);
typedef void (*ffb_free_fn)(void *obj);

/* Work arrays for one instance. Opaque pointers: the CasADi integer type stays inside the glue. */
typedef struct {
    const double **arg;
    double **res;
    void *iw;
    double *w;
    ffb_free_fn free_fn;
} ffb_model_work;

/* Allocates the work arrays (zeroed) with alloc_fn. Returns 0 on success. */
int ffb_model_work_init(ffb_model_work *mw, ffb_alloc_fn alloc_fn, ffb_free_fn free_fn);
void ffb_model_work_free(ffb_model_work *mw);

/* Each returns the CasADi status (0 = success). form is FFB_FORM_ERLS or FFB_FORM_CONSISTENT.
 * Column-major dense outputs. */
int ffb_eval_mass(ffb_model_work *mw, int form, const double *x, const double *p, double *M);
int ffb_eval_force(ffb_model_work *mw, int form, const double *x, const double *tau,
                   const double *p, double *f);
int ffb_eval_resjac(ffb_model_work *mw, int form, const double *x, const double *tau,
                    const double *a, const double *p, double *J);
int ffb_eval_energy(ffb_model_work *mw, int form, const double *x, const double *p, double *E);
int ffb_eval_outputs(ffb_model_work *mw, const double *x, const double *p, double *xy);
int ffb_eval_assembly(ffb_model_work *mw, const double *q, const double *p, double *chk);

#endif /* FFB_MODEL_GLUE_H */
