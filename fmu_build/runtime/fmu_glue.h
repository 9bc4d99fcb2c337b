/*
 * fmu_glue.h - generic FMI 2.0 co-simulation glue: the instance, its state machine and logging.
 *
 * Nothing here knows the model. The model supplies (see fmu_model.h) its state as a block of
 * plain data, the variable table (fmu_variables.h, generated from the interface table) and a
 * few hooks (defaults, validation, computed variables, the step). The glue owns:
 *   - the state machine: one table of the states in which each FMI function may be called
 *     (fmi2_glue.c), checked on entry of every call;
 *   - instance lifecycle, variable access by value reference through the table, range checks;
 *   - logging through the master's callback (fmu_log.c);
 *   - FMU-state copies and their serialization (fmu_state.c).
 * No global mutable state: everything lives in the instance, allocated with the master's
 * allocateMemory callback.
 */
#ifndef FMU_GLUE_H
#define FMU_GLUE_H

#include <stdarg.h>
#include <stddef.h>

#include "fmi2Functions.h"

/* Instance states (FMI 2.0, section 4.2.4), one bit each so that a set of states is a mask. */
enum {
    FMU_PH_INSTANTIATED = 1 << 0,
    FMU_PH_INIT = 1 << 1,
    FMU_PH_STEP = 1 << 2,
    FMU_PH_TERMINATED = 1 << 3,
    FMU_PH_ERROR = 1 << 4,
    FMU_PH_FATAL = 1 << 5,
    /* stepFailed of the standard: FMU_PH_STEP after a discarded step (fmu_sim.discarded). Never
     * stored in fmu_sim.phase; used in the masks of allowed states. */
    FMU_PH_STEP_FAILED = 1 << 6
};

/* Log categories (bit k is fmu_log_categories[k]). */
enum {
    FMU_CAT_ERROR = 1u << 0,
    FMU_CAT_DISCARD = 1u << 1,
    FMU_CAT_WARNING = 1u << 2,
    FMU_CAT_CALLS = 1u << 3
};
#define FMU_N_CATEGORIES 4
#define FMU_CAT_ALL (FMU_CAT_ERROR | FMU_CAT_DISCARD | FMU_CAT_WARNING | FMU_CAT_CALLS)

#define FMU_NAMELEN 256
#define FMU_MSGLEN 512

/* The simulation state the glue keeps for every model (plain data; part of an FMU state).
 * Four ints, then doubles: no padding, every byte of it is validated on deserialization. */
typedef struct {
    int phase;             /* one FMU_PH_* bit */
    int stop_time_defined; /* 0 or 1 */
    int discarded;         /* 0 or 1: a step was discarded (stepFailed) */
    int has_values;        /* 0 or 1: the model state holds values a getter may return (set in
                            * initialization mode; 0 after instantiation and fmi2Reset) */
    double time;
    double start_time;
    double stop_time;
    double last_successful_time;
} fmu_sim;

typedef struct {
    fmi2CallbackFunctions cb;
    char name[FMU_NAMELEN];
    fmi2Boolean logging_on;
    unsigned cats;
    fmu_sim sim;
    void *state; /* the model's plain-data state (fmu_model_state_size() bytes) */
    void *model; /* the model's scratch memory (not part of an FMU state) */
} fmu_instance;

extern const char *const fmu_log_categories[FMU_N_CATEGORIES];

/* Logs through the callback: errors, fatal and discards always, others when enabled for cat. */
void fmu_log(fmu_instance *in, fmi2Status st, unsigned cat, const char *fmt, ...);
/* Logs before an instance exists (fmi2Instantiate failures): always an error. */
void fmu_log_early(const fmi2CallbackFunctions *cb, const char *name, const char *fmt, ...);
/* Logs "fn: message" as an error, puts the instance into the error state, returns fmi2Error. */
fmi2Status fmu_fail(fmu_instance *in, const char *fn, const char *fmt, ...);
/* Logs "fn: message" as an error and returns fmi2Error, leaving the instance as it was (for
 * refused input that did not touch the instance, e.g. a corrupt serialized state). */
fmi2Status fmu_refuse(fmu_instance *in, const char *fn, const char *fmt, ...);
/* The parameters and inputs of state (a model state block) against the variable table: every
 * value finite, and parameters inside their ranges when check_ranges. Returns NULL when they
 * are, else a description of the first offending variable (in buf). */
const char *fmu_check_table_values(const void *state, int check_ranges, char *buf, size_t n);
/* Name of an instance state, for messages. */
const char *fmu_phase_name(int phase);

/* FMI functions, indexing the table of allowed states (fmi2_glue.c). */
typedef enum {
    FMU_F_SET_DEBUG_LOGGING,
    FMU_F_SETUP_EXPERIMENT,
    FMU_F_ENTER_INIT,
    FMU_F_EXIT_INIT,
    FMU_F_TERMINATE,
    FMU_F_RESET,
    FMU_F_GET_REAL,
    FMU_F_GET_INTEGER,
    FMU_F_GET_BOOLEAN,
    FMU_F_GET_STRING,
    FMU_F_SET_REAL,
    FMU_F_SET_INTEGER,
    FMU_F_SET_BOOLEAN,
    FMU_F_SET_STRING,
    FMU_F_GET_FMU_STATE,
    FMU_F_SET_FMU_STATE,
    FMU_F_FREE_FMU_STATE,
    FMU_F_SERIALIZED_SIZE,
    FMU_F_SERIALIZE,
    FMU_F_DESERIALIZE,
    FMU_F_DIRECTIONAL_DERIVATIVE,
    FMU_F_SET_INPUT_DERIVATIVES,
    FMU_F_GET_OUTPUT_DERIVATIVES,
    FMU_F_DO_STEP,
    FMU_F_CANCEL_STEP,
    FMU_F_GET_STATUS,
    FMU_F_GET_REAL_STATUS,
    FMU_F_GET_INTEGER_STATUS,
    FMU_F_GET_BOOLEAN_STATUS,
    FMU_F_GET_STRING_STATUS,
    FMU_N_FUNCTIONS
} fmu_function;

/* Checks the instance pointer and that f may be called in its state (logs the call).
 * Returns 1 when the call may proceed. */
int fmu_enter(fmu_instance *in, fmu_function f);
/* Name of an FMI function ("fmi2DoStep"). */
const char *fmu_function_name(fmu_function f);

#endif /* FMU_GLUE_H */
