/* Issue 13: exercise a generated fault library under valgrind and the sanitizers.
 * Every dispatch row is dispatched with its stuck forces (0 or f_max) and must return its own
 * entry and element; the controllers of every available entry are evaluated at a few states near
 * the orbit; bad inputs must give their statuses. Compile with -DLIB=fsmpc_<robot>_library.
 * Prints "fails N" and exits with N != 0 on any mismatch. */
#include <math.h>
#include <stdio.h>
#include "fsmpc_library.h"

extern const fsmpc_lib LIB;

int main(void)
{
    const fsmpc_lib *lib = &LIB;
    fsmpc_real stuck[FSMPC_LIB_MAX_THRUSTERS] = {0};
    fsmpc_real thrust[FSMPC_LIB_MAX_THRUSTERS];
    fsmpc_lib_handle h;
    uint32_t r, i;
    int fails = 0, evaluated = 0;
    for (r = 0u; r < lib->n_rows; ++r) {
        const fsmpc_lib_row *row = &lib->rows[r];
        fsmpc_lib_status st;
        for (i = 0u; i < lib->n_thrusters; ++i) {
            stuck[i] = ((row->at_max >> i) & 1u) ? lib->f_max[i] : (fsmpc_real)0;
        }
        st = fsmpc_lib_dispatch(lib, row->mask, stuck, &h);
        if (st != FSMPC_LIB_OK || h.entry_index != row->entry || h.element_index != row->element) {
            printf("row %u: status %d entry %u element %u\n", (unsigned)r, (int)st, (unsigned)h.entry_index,
                   (unsigned)h.element_index);
            ++fails;
            continue;
        }
        if (h.kind == FSMPC_LIB_MICRO_ORBIT && h.entry->scenario != NULL &&
            (h.entry->scenario->pairs != NULL || h.entry->scenario->qp != NULL)) {
            int k;
            for (k = 0; k < 3; ++k) {
                /* near the origin, in the robot's own frame */
                fsmpc_real x[FSMPC_LIB_NX] = {(fsmpc_real)0.01 * (fsmpc_real)k, (fsmpc_real)-0.02, (fsmpc_real)0.3 * (fsmpc_real)k,
                                              (fsmpc_real)0.0, (fsmpc_real)0.01, (fsmpc_real)0.45};
                fsmpc_lib_status a = fsmpc_lib_kappa_fb(&h, x, thrust);
                fsmpc_lib_status b = fsmpc_lib_empc_terminal(&h, x, thrust);
                if ((a != FSMPC_LIB_OK && a != FSMPC_LIB_INFEASIBLE_DEMAND) ||
                    (b != FSMPC_LIB_OK && b != FSMPC_LIB_OUTSIDE_PARTITION && b != FSMPC_LIB_INFEASIBLE_DEMAND &&
                     b != FSMPC_LIB_NOT_AVAILABLE)) {
                    printf("row %u: controller statuses %d %d\n", (unsigned)r, (int)a, (int)b);
                    ++fails;
                }
                if (a == FSMPC_LIB_OK) {
                    for (i = 0u; i < lib->n_thrusters; ++i) {
                        if (!isfinite(thrust[i])) {
                            ++fails;
                        }
                    }
                    ++evaluated;
                }
            }
        } else if (h.kind != FSMPC_LIB_MICRO_ORBIT) {
            fsmpc_real x[FSMPC_LIB_NX] = {0};
            if (fsmpc_lib_kappa_fb(&h, x, thrust) != FSMPC_LIB_NOT_MICRO_ORBIT) {
                ++fails;
            }
        }
    }
    /* bad inputs */
    for (i = 0u; i < lib->n_thrusters; ++i) {
        stuck[i] = lib->f_max[i];
    }
    stuck[0] = (fsmpc_real)0.5 * lib->f_max[0];
    if (fsmpc_lib_dispatch(lib, 1u, stuck, &h) != FSMPC_LIB_NOT_IN_LIBRARY) ++fails;
    stuck[0] = (fsmpc_real)NAN;
    if (fsmpc_lib_dispatch(lib, 1u, stuck, &h) != FSMPC_LIB_NONFINITE_INPUT) ++fails;
    stuck[0] = lib->f_max[0] * (fsmpc_real)(1.0 - 0.5 * FSMPC_LIB_STUCK_TOL);
    if (fsmpc_lib_dispatch(lib, 1u, stuck, &h) != FSMPC_LIB_OK) ++fails;
    if (fsmpc_lib_dispatch(lib, (1u << (lib->max_failures + 1u)) - 1u, stuck, &h) != FSMPC_LIB_NOT_IN_LIBRARY) ++fails;
    if (lib->n_thrusters < 32u && fsmpc_lib_dispatch(lib, 1u << lib->n_thrusters, stuck, &h) != FSMPC_LIB_NOT_IN_LIBRARY) ++fails;
    if (fsmpc_lib_dispatch(NULL, 1u, stuck, &h) != FSMPC_LIB_NULL_ARGUMENT) ++fails;
    if (fsmpc_lib_dispatch(lib, 1u, NULL, &h) != FSMPC_LIB_NULL_ARGUMENT) ++fails;
    printf("rows %u evaluated %d fails %d\n", (unsigned)lib->n_rows, evaluated, fails);
    return fails != 0;
}
