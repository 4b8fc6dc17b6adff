/* core.c - version-neutral FMU instance (see core.h). */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "core.h"

static const double start_values[N_VARIABLES] = START_VALUES;
static const unsigned char variable_kinds[N_VARIABLES] = VARIABLE_KINDS;
static const char *const variable_names[N_VARIABLES] = VARIABLE_NAMES;

static char *copy_string(const char *text) {
    size_t n = strlen(text) + 1;
    char *copy = malloc(n);
    if (copy) memcpy(copy, text, n);
    return copy;
}

void core_log(const Instance *S, CoreStatus status, const char *fmt, ...) {
    char message[1024];
    va_list args;
    if (!S || !S->log) return;
    if (status == CS_OK && !S->logging_on) return;
    va_start(args, fmt);
    vsnprintf(message, sizeof message, fmt, args);
    va_end(args);
    S->log(S, status, status >= CS_ERROR ? "logStatusError" : "logEvents", message);
}

Instance *core_new(const char *name, const char *token, CoreLogger log, const void *cb,
                   void *env, bool logging_on) {
    Instance *S = calloc(1, sizeof *S);
    if (!S) return NULL;
    S->log = log;
    S->cb = cb;
    S->env = env;
    S->logging_on = logging_on;
    S->name = copy_string(name ? name : MODEL_IDENTIFIER_STR);
    if (token && strcmp(token, INSTANTIATION_TOKEN) != 0) {
        core_log(S, CS_ERROR, "Instantiation token '%s' does not match '%s'.", token,
                 INSTANTIATION_TOKEN);
        core_free(S);
        return NULL;
    }
    core_reset(S);
    return S;
}

void core_free(Instance *S) {
    if (!S) return;
    free(S->name);
    free(S);
}

void core_reset(Instance *S) {
    memcpy(S->v, start_values, sizeof S->v);
    S->t0 = 0.0;
    S->k = 0;
    S->rem = 0.0;
    S->state = ST_INSTANTIATED;
    solver_load_initial_state(S);
}

bool core_allowed(Instance *S, const char *fn, unsigned mask) {
    if (!S) return false;
    if (S->state & mask) return true;
    core_log(S, CS_ERROR, "%s: Illegal call sequence.", fn);
    return false;
}

CoreStatus core_enter_init(Instance *S, double start_time) {
    if (!isfinite(start_time)) {
        core_log(S, CS_ERROR, "Start time must be finite.");
        return CS_ERROR;
    }
    S->t0 = start_time;
    S->k = 0;
    S->rem = 0.0;
    S->state = ST_INIT;
    return CS_OK;
}

CoreStatus core_exit_init(Instance *S) {
    const char *why = NULL;
    const double h_int = S->v[VR_H_INT];
    if (!(h_int > 0.0) || !isfinite(h_int)) {
        core_log(S, CS_ERROR, "h_int must be positive and finite, got %g.", h_int);
        return CS_ERROR;
    }
    if (model_validate(S->v, &why) != 0) {
        core_log(S, CS_ERROR, "Invalid parameters: %s", why ? why : "(no reason given)");
        return CS_ERROR;
    }
    solver_load_initial_state(S);
    S->state = ST_STEP;
    return CS_OK;
}

static bool valid_vrs(Instance *S, const unsigned vr[], size_t n, const char *what) {
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= N_VARIABLES) {
            core_log(S, CS_ERROR, "%s: unknown value reference %u.", what, vr[i]);
            return false;
        }
    }
    return true;
}

static bool any_local(const unsigned vr[], size_t n) {
    for (size_t i = 0; i < n; i++)
        if (variable_kinds[vr[i]] == VK_LOCAL) return true;
    return false;
}

CoreStatus core_get(Instance *S, const unsigned vr[], size_t n, double value[]) {
    if (n > 0 && (!vr || !value)) return CS_ERROR;
    if (!valid_vrs(S, vr, n, "get")) return CS_ERROR;
    if (S->state & (ST_INSTANTIATED | ST_INIT)) solver_load_initial_state(S);
    if (any_local(vr, n)) solver_update_locals(S);
    for (size_t i = 0; i < n; i++)
        value[i] = variable_kinds[vr[i]] == VK_INDEPENDENT ? solver_time(S) : S->v[vr[i]];
    return CS_OK;
}

/* Whether a variable of the given kind may be set in the instance's current state. */
static bool settable(const Instance *S, unsigned kind) {
    switch (kind) {
        case VK_INPUT:
        case VK_TUNABLE:
            return (S->state & (ST_INSTANTIATED | ST_INIT | ST_STEP)) != 0;
        case VK_FIXED:
            return (S->state & (ST_INSTANTIATED | ST_INIT)) != 0;
        default:
            return false;
    }
}

CoreStatus core_set(Instance *S, const unsigned vr[], size_t n, const double value[]) {
    if (n > 0 && (!vr || !value)) return CS_ERROR;
    if (!valid_vrs(S, vr, n, "set")) return CS_ERROR;
    for (size_t i = 0; i < n; i++) {
        if (!settable(S, variable_kinds[vr[i]])) {
            core_log(S, CS_ERROR, "Variable '%s' (vr %u) cannot be set in this state.",
                     variable_names[vr[i]], vr[i]);
            return CS_ERROR;
        }
    }
    for (size_t i = 0; i < n; i++) S->v[vr[i]] = value[i];
    return CS_OK;
}

CoreStatus core_do_step(Instance *S, double t_comm, double h) {
    const double t = solver_time(S);
    if (!isfinite(h) || h < 0.0) {
        core_log(S, CS_ERROR, "Communication step size must be >= 0, got %g.", h);
        return CS_ERROR;
    }
    if (fabs(t_comm - t) > 1e-8 * fmax(1.0, fabs(t))) {
        core_log(S, CS_ERROR, "Expected currentCommunicationPoint = %.16g, got %.16g.", t, t_comm);
        return CS_ERROR;
    }
    if (h == 0.0) return CS_OK;
    solver_advance(S, h);
    if (!solver_state_finite(S)) {
        core_log(S, CS_ERROR, "State became non-finite at t = %g.", solver_time(S));
        S->state = ST_ERROR;
        return CS_ERROR;
    }
    return CS_OK;
}
