/* core.h - version-neutral FMU instance: lifecycle state machine, variable access,
 * stepping. fmi2_shell.c and fmi3_shell.c are thin adapters over it. */
#ifndef HILBENCH_CORE_H
#define HILBENCH_CORE_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "model.h"

/* Lifecycle states as bit flags, so each function declares a mask of allowed states. */
typedef enum {
    ST_INSTANTIATED = 1 << 0,
    ST_INIT = 1 << 1,
    ST_STEP = 1 << 2,
    ST_TERMINATED = 1 << 3,
    ST_ERROR = 1 << 4
} CoreState;

#define ST_ANY (ST_INSTANTIATED | ST_INIT | ST_STEP | ST_TERMINATED | ST_ERROR)

/* Same numbering as fmi2Status and fmi3Status. */
typedef enum { CS_OK = 0, CS_WARNING = 1, CS_DISCARD = 2, CS_ERROR = 3, CS_FATAL = 4 } CoreStatus;

struct Instance;
typedef void (*CoreLogger)(const struct Instance *S, CoreStatus status, const char *category,
                           const char *message);

typedef struct Instance {
    char *name;
    void *env;      /* the importer's environment, for the logger adapter */
    const void *cb; /* the importer's callbacks, for the logger adapter */
    CoreLogger log;
    bool logging_on;
    CoreState state;
    double v[N_VARIABLES];
    double t0;     /* start time */
    int64_t k;     /* number of internal steps of h_int since t0 */
    double rem;    /* time since the last h_int grid point, in [0, h_int) */
} Instance;

Instance *core_new(const char *name, const char *token, CoreLogger log, const void *cb,
                   void *env, bool logging_on);
void core_free(Instance *S);
void core_reset(Instance *S);
void core_log(const Instance *S, CoreStatus status, const char *fmt, ...);
bool core_allowed(Instance *S, const char *fn, unsigned mask);

CoreStatus core_enter_init(Instance *S, double start_time);
CoreStatus core_exit_init(Instance *S);
CoreStatus core_get(Instance *S, const unsigned vr[], size_t n, double value[]);
CoreStatus core_set(Instance *S, const unsigned vr[], size_t n, const double value[]);
CoreStatus core_do_step(Instance *S, double t_comm, double h);

/* solver.c */
double solver_time(const Instance *S);
void solver_load_initial_state(Instance *S);
void solver_advance(Instance *S, double h);
void solver_update_locals(Instance *S);
bool solver_state_finite(const Instance *S);

#endif
