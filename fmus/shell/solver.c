/* solver.c - fixed-step RK4 with internal step h_int (a parameter of every model).
 *
 * doStep(h) runs floor(h / h_int) full steps and one partial step for the remainder.
 * Time is t0 + k * h_int + rem with an integer step index k, so it does not drift.
 */
#include <math.h>

#include "core.h"

static const unsigned state_vrs[N_STATES] = STATE_VRS;
static const unsigned state_start_vrs[N_STATES] = STATE_START_VRS;
static const unsigned derivative_vrs[N_STATES] = DERIVATIVE_VRS;

/* Relative tolerance for deciding that a step is a whole number of h_int. */
#define GRID_TOL 1e-9

double solver_time(const Instance *S) {
    return S->t0 + (double)S->k * S->v[VR_H_INT] + S->rem;
}

static void gather(const Instance *S, double x[]) {
    for (int i = 0; i < N_STATES; i++) x[i] = S->v[state_vrs[i]];
}

static void scatter(Instance *S, const double x[]) {
    for (int i = 0; i < N_STATES; i++) S->v[state_vrs[i]] = x[i];
}

void solver_load_initial_state(Instance *S) {
    for (int i = 0; i < N_STATES; i++) S->v[state_vrs[i]] = S->v[state_start_vrs[i]];
}

static void rk4(const double v[], double t, double x[], double h) {
    double k1[N_STATES], k2[N_STATES], k3[N_STATES], k4[N_STATES], xt[N_STATES];
    int i;
    model_rhs(v, t, x, k1, NULL);
    for (i = 0; i < N_STATES; i++) xt[i] = x[i] + 0.5 * h * k1[i];
    model_rhs(v, t + 0.5 * h, xt, k2, NULL);
    for (i = 0; i < N_STATES; i++) xt[i] = x[i] + 0.5 * h * k2[i];
    model_rhs(v, t + 0.5 * h, xt, k3, NULL);
    for (i = 0; i < N_STATES; i++) xt[i] = x[i] + h * k3[i];
    model_rhs(v, t + h, xt, k4, NULL);
    for (i = 0; i < N_STATES; i++) x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
}

/* Move the accumulated partial-step time onto the grid when it reaches h_int. */
static void normalize(Instance *S, double h_int) {
    if (S->rem >= h_int * (1.0 - GRID_TOL)) {
        S->k += 1;
        S->rem -= h_int;
    }
    if (S->rem < h_int * GRID_TOL) S->rem = 0.0;
}

void solver_advance(Instance *S, double h) {
    const double h_int = S->v[VR_H_INT];
    const double n_real = floor(h / h_int + GRID_TOL);
    const int64_t n = (int64_t)n_real;
    const double partial = h - n_real * h_int;
    double x[N_STATES];
    gather(S, x);
    for (int64_t i = 0; i < n; i++) {
        rk4(S->v, solver_time(S), x, h_int);
        S->k += 1;
    }
    if (partial > h_int * GRID_TOL) {
        rk4(S->v, solver_time(S), x, partial);
        S->rem += partial;
        normalize(S, h_int);
    }
    scatter(S, x);
}

void solver_update_locals(Instance *S) {
    double x[N_STATES], dx[N_STATES];
    gather(S, x);
    model_rhs(S->v, solver_time(S), x, dx, S->v);
    for (int i = 0; i < N_STATES; i++) S->v[derivative_vrs[i]] = dx[i];
}

bool solver_state_finite(const Instance *S) {
    for (int i = 0; i < N_STATES; i++)
        if (!isfinite(S->v[state_vrs[i]])) return false;
    return true;
}
