/* The hovercraft plant with a fault on purpose: from t = crash_at, crash_kind
 *   1 writes through a NULL pointer (SIGSEGV), 2 calls abort() (SIGABRT),
 *   3 leaks 16 MiB per call (abort() once malloc fails), 4 calls exit(3),
 *   5 spins forever inside the FMU call.
 * Appended to a copy of fmus/hovercraft/model.c with its model_rhs renamed. */
#include <stdlib.h>
#include <string.h>

#define LEAK_BYTES (16u << 20)

static int *volatile nowhere = 0; /* volatile: the compiler cannot turn the write into a trap */
static volatile int spin = 1;

static void misbehave(const double v[], double t) {
    if (P(crash_kind) < 0.5 || t < P(crash_at)) {
        return;
    }
    switch ((int)P(crash_kind)) {
    case 1:
        *nowhere = 1;
        break;
    case 2:
        abort();
    case 3: {
        char *p = malloc(LEAK_BYTES);
        if (!p) {
            abort();
        }
        memset(p, 1, LEAK_BYTES);
        break;
    }
    case 4:
        exit(3);
    case 5:
        while (spin) {
        }
        break;
    default:
        break;
    }
}

void model_rhs(const double v[], double t, const double x[], double dx[], double *out) {
    misbehave(v, t);
    hovercraft_rhs(v, t, x, dx, out);
}
