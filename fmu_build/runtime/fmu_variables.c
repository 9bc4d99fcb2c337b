/*
 * fmu_variables.c - lookup in the generated variable table (fmu_variables.h).
 */
#include "fmu_variables.h"

const fmu_variable *fmu_find_variable(fmu_type type, fmi2ValueReference vr)
{
    size_t lo = 0, hi = fmu_n_variables;
    /* the table is sorted by (type, vr): binary search */
    while (lo < hi) {
        const size_t mid = lo + (hi - lo) / 2;
        const fmu_variable *v = &fmu_variables[mid];
        if (v->type < (unsigned)type || (v->type == (unsigned)type && v->vr < vr)) {
            lo = mid + 1;
        } else {
            hi = mid;
        }
    }
    if (lo < fmu_n_variables && fmu_variables[lo].type == (unsigned)type &&
        fmu_variables[lo].vr == vr) {
        return &fmu_variables[lo];
    }
    return NULL;
}

int fmu_in_range(const fmu_variable *var, double v)
{
    if ((var->range & FMU_HAS_MIN) && !(v >= var->min)) return 0;
    if ((var->range & FMU_HAS_MAX) && !(v <= var->max)) return 0;
    return 1;
}
