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

/* Everything that makes up the simulation state of the model (plain data). Ordered without
 * padding (the integrator memory, the doubles, then an even number of ints; ffb_fmu_model.c
 * checks the size), so that every byte of a serialized state is a field that is validated. */
typedef struct {
    ffb_integ_state integ;
    double x[FFB_N_X]; /* x = [udot; qdot; u; q], offsets FFB_X_* */
    double tau[FFB_N_Q];
    double p[FFB_NP];
    double q_start[FFB_N_Q];
    double qd_start[FFB_N_Q];
    /* parameters of the interface table that the model does not read (FFB_N_SPARE_* from the
     * generated ffb_vr.h); one more element each so that the arrays are never empty (it
     * stays 0) */
    double spare_real[FFB_N_SPARE_REAL + 1];
    int formulation;
    int spare_int[FFB_N_SPARE_INT + 1];
    int reserved[1 + (FFB_N_SPARE_INT + 1) % 2]; /* 0; makes the number of ints even */
} ffb_state;

/* Scratch memory of one instance (not part of the state). */
typedef struct {
    ffb_integ_scratch sc;
    ffb_model_work mw;
    double Ms[FFB_N_Z * FFB_N_Z];
    double acc[FFB_N_Z];
} ffb_scratch;

#endif /* FFB_FMU_MODEL_H */
