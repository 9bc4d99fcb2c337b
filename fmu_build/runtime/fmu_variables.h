/*
 * fmu_variables.h - the variable table through which the FMI glue reads and writes variables.
 *
 * The table itself (fmu_variables[], sorted by type then value reference) is generated from the
 * interface table of the Python side (fmu_build.interface) into the model's generated sources,
 * together with modelDescription.xml, so the two cannot disagree. A stored variable lives in
 * the model's plain-data state at `offset`; a computed one is evaluated by the model
 * (fmu_model_get_computed). Ranges are checked by the glue: on fmi2Set* for Integers, and for
 * every parameter at fmi2ExitInitializationMode; min and max are inclusive (as in FMI 2.0) and
 * are the numbers modelDescription.xml declares. An Integer may be kept as a double in the
 * state (storage FMU_STORE_DOUBLE: counters the integrator accumulates in doubles); the glue
 * converts it on fmi2GetInteger.
 */
#ifndef FMU_VARIABLES_H
#define FMU_VARIABLES_H

#include <stddef.h>

#include "fmi2Functions.h"

typedef enum { FMU_REAL = 0, FMU_INTEGER = 1 } fmu_type;
typedef enum { FMU_PARAMETER = 0, FMU_INPUT = 1, FMU_OUTPUT = 2, FMU_LOCAL = 3 } fmu_causality;
/* How a value is kept in the state: as its own type (double for Real, int for Integer), or as a
 * double whatever its type. */
typedef enum { FMU_STORE_NATIVE = 0, FMU_STORE_DOUBLE = 1 } fmu_storage;

/* Range flags. */
enum { FMU_HAS_MIN = 1u << 0, FMU_HAS_MAX = 1u << 1 };

typedef struct {
    const char *name;
    fmi2ValueReference vr;
    unsigned char type;      /* fmu_type */
    unsigned char causality; /* fmu_causality */
    unsigned char storage;   /* fmu_storage */
    int computed;            /* -1: stored at offset; k >= 0: fmu_model_get_computed(k) */
    size_t offset;           /* byte offset in the model state (double or int) */
    unsigned range;          /* FMU_HAS_MIN | FMU_HAS_MAX (inclusive bounds) */
    double min, max;
    double start;            /* default value (Integer start values are exact in a double) */
    int has_start;
} fmu_variable;

extern const fmu_variable fmu_variables[];
extern const size_t fmu_n_variables;

/* The entry of (type, vr), or NULL. */
const fmu_variable *fmu_find_variable(fmu_type type, fmi2ValueReference vr);

/* 1 when v is inside the variable's range (min <= v <= max). */
int fmu_in_range(const fmu_variable *var, double v);

#endif /* FMU_VARIABLES_H */
