/*
 * fmu_model.h - what a model provides to the generic FMI 2.0 glue (fmu_glue.h).
 *
 * The model's state is one block of plain data (copied by fmi2GetFMUstate and serialized byte for
 * byte); its scratch memory is private to the instance. Stored variables are read and written
 * by the glue through the generated variable table; the hooks below do the rest.
 */
#ifndef FMU_MODEL_H
#define FMU_MODEL_H

#include <stddef.h>

#include "fmu_glue.h"

/* Size in bytes of the model's plain-data state. */
size_t fmu_model_state_size(void);

/* Allocates in->model (with in->cb) and fills in->state with the defaults the variable table
 * does not give. Returns 0 on success. */
int fmu_model_create(fmu_instance *in);
void fmu_model_destroy(fmu_instance *in);

/* Called after the glue wrote the table's start values into a zeroed state (instantiate and
 * fmi2Reset): the model completes its own defaults. */
void fmu_model_defaults(fmu_instance *in);

/* Brings the values read in initialization mode up to date with the start values. */
void fmu_model_sync(fmu_instance *in);

/* A parameter was set (the model drops what it derived from the old values). */
void fmu_model_parameters_changed(fmu_instance *in);

/* The checks beyond the ranges of the variable table, at fmi2ExitInitializationMode (the glue
 * checked every range before). Logs and returns fmi2Error on failure. */
fmi2Status fmu_model_validate(fmu_instance *in, const char *fn);

/* Evaluates computed variable k. Returns 0 on success, nonzero when it cannot be evaluated. */
int fmu_model_get_computed(fmu_instance *in, int k, double *value);

/* Advances the model state over h with the inputs held. Returns fmi2OK (done), fmi2Discard
 * (the state is the last good point, *t_done the time advanced, msg why) or fmi2Error (msg). */
fmi2Status fmu_model_do_step(fmu_instance *in, double h, double *t_done, char *msg,
                             size_t msg_len);

/* Checks a state block restored from serialized bytes (after the header, the glue's state and
 * the table's values were checked; phase is the restored instance state). Returns NULL when
 * every field is valid, else a description (in buf). in gives the scratch memory only: the
 * instance is not changed. */
const char *fmu_model_state_check(fmu_instance *in, const void *state, int phase, char *buf,
                                  size_t n);

#endif /* FMU_MODEL_H */
