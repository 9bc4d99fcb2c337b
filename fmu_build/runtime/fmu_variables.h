/*
 * fmu_variables.h - the variable table through which the FMI glue reads and writes variables.
 *
 * The table itself (fmu_variables[], sorted by type then value reference) is generated from the
 * interface table of the Python side (fmu_build.interface) into the model's generated sources,
 * together with modelDescription.xml, so the two cannot disagree. A stored variable lives in
 * the model's plain-data state at `offset`; a computed one is evaluated by the model
 * (fmu_model_get_computed). Ranges are checked by the glue: on fmi2Set* for Integers, and for
 * every parameter at fmi2ExitInitializationMode.
 */
#ifndef FMU_VARIABLES_H
#define FMU_VARIABLES_H

#include <stddef.h>

#include "fmi2Functions.h"

typedef enum { FMU_REAL = 0, FMU_INTEGER = 1 } fmu_type;
typedef enum { FMU_PARAMETER = 0, FMU_INPUT = 1, FMU_OUTPUT = 2, FMU_LOCAL = 3 } fmu_causality;

/* Range flags. */
enum { FMU_HAS_MIN = 1u << 0, FMU_HAS_MAX = 1u << 1, FMU_MIN_EXCLUSIVE = 1u << 2 };

typedef struct {
    const char *name;
    fmi2ValueReference vr;
    unsigned char type;      /* fmu_type */
    unsigned char causality; /* fmu_causality */
    int computed;            /* -1: stored at offset; k >= 0: fmu_model_get_computed(k) */
    size_t offset;           /* byte offset in the model state (double or int) */
    unsigned range;          /* FMU_HAS_MIN | FMU_HAS_MAX | FMU_MIN_EXCLUSIVE */
    double min, max;
    double start;            /* default value (Integer start values are exact in a double) */
    int has_start;
} fmu_variable;

extern const fmu_variable fmu_variables[];
extern const size_t fmu_n_variables;

/* The entry of (type, vr), or NULL. */
const fmu_variable *fmu_find_variable(fmu_type type, fmi2ValueReference vr);

/* 1 when v is inside the variable's range. */
int fmu_in_range(const fmu_variable *var, double v);

#endif /* FMU_VARIABLES_H */
