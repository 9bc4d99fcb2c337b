/*
 * ffb_fmu_model.h - the flexible five-bar as a model of the generic FMI glue (fmu_model.h):
 * its plain-data state, which the generated variable table (ffb_variable_table.c) addresses
 * by offset, and its scratch memory.
 */
#ifndef FFB_FMU_MODEL_H
#define FFB_FMU_MODEL_H

#include "ffb_integrator.h"
#include "ffb_model_glue.h"
#include "ffb_model_info.h"
#include "ffb_vr.h"

/* Everything that makes up the simulation state of the model (plain data). */
typedef struct {
    double x[FFB_N_X]; /* x = [udot; qdot; u; q], offsets FFB_X_* */
    double tau[FFB_N_Q];
    double p[FFB_NP];
    double q_start[FFB_N_Q];
    double qd_start[FFB_N_Q];
    int formulation;
    ffb_integ_state integ;
    /* parameters of the interface table that the model does not read (FFB_N_SPARE_* from the
     * generated ffb_vr.h); one more element each so that the arrays are never empty */
    double spare_real[FFB_N_SPARE_REAL + 1];
    int spare_int[FFB_N_SPARE_INT + 1];
} ffb_state;

/* Scratch memory of one instance (not part of the state). */
typedef struct {
    ffb_integ_scratch sc;
    ffb_model_work mw;
    double Ms[FFB_N_Z * FFB_N_Z];
    double acc[FFB_N_Z];
} ffb_scratch;

#endif /* FFB_FMU_MODEL_H */
