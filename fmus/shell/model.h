/* model.h - the interface between the shared FMI layer (fmus/shell) and one model.
 *
 * A model folder provides model.c implementing the two functions below. The build
 * generates config.h with the value references (vr_<name>), the state indices
 * (ix_<state>), the start values and the variable kinds, so the model never
 * hard-codes a number from params.toml.
 */
#ifndef HILBENCH_MODEL_H
#define HILBENCH_MODEL_H

#include <stddef.h>

/* Variable kinds, used by config.h's VARIABLE_KINDS table. */
enum {
    VK_INDEPENDENT = 0, /* time */
    VK_STATE = 1,       /* continuous state, exposed as an output */
    VK_INPUT = 2,       /* input, settable in every mode */
    VK_FIXED = 3,       /* fixed parameter: settable before initialization ends */
    VK_TUNABLE = 4,     /* tunable parameter: settable between steps */
    VK_LOCAL = 5        /* calculated local, recomputed on get */
};

#include "config.h"

/* Read a parameter or input by name: P(m) is v[vr_m]. */
#define P(name) (v[vr_##name])

/* Right-hand side of the ODE.
 *   v   all variables indexed by value reference (parameters and inputs are read)
 *   t   time [s]
 *   x   the N_STATES states (index with ix_<state>)
 *   dx  out: the N_STATES derivatives
 *   out NULL, or the variable array to receive the model's locals (may alias v)
 */
void model_rhs(const double v[], double t, const double x[], double dx[], double *out);

/* Check parameter values at the end of initialization: 0 if valid, else nonzero and
 * *why set to a static message. */
int model_validate(const double v[], const char **why);

#endif
