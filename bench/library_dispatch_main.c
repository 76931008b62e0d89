/* bench/bench_library.py: every dispatch row REPS times through fsmpc_lib_dispatch, then kappa_fb
 * and the eMPC terminal controller once per micro_orbit row (callgrind counts per function). */
#include <stdio.h>
#include "fsmpc_library.h"

extern const fsmpc_lib LIB;

int main(void)
{
    const fsmpc_lib *lib = &LIB;
    fsmpc_real stuck[FSMPC_LIB_MAX_THRUSTERS] = {0};
    fsmpc_real thrust[FSMPC_LIB_MAX_THRUSTERS];
    fsmpc_real x[FSMPC_LIB_NX] = {0.01, -0.02, 0.3, 0.0, 0.01, 0.45};
    fsmpc_lib_handle h;
    uint32_t r, i, rep;
    unsigned long ok = 0ul;
    for (rep = 0u; rep < REPS; ++rep) {
        for (r = 0u; r < lib->n_rows; ++r) {
            for (i = 0u; i < lib->n_thrusters; ++i) {
                stuck[i] = ((lib->rows[r].at_max >> i) & 1u) ? lib->f_max[i] : (fsmpc_real)0;
            }
            ok += fsmpc_lib_dispatch(lib, lib->rows[r].mask, stuck, &h) == FSMPC_LIB_OK;
            if (rep == 0u && h.kind == FSMPC_LIB_MICRO_ORBIT) {
                ok += fsmpc_lib_kappa_fb(&h, x, thrust) == FSMPC_LIB_OK;
                ok += fsmpc_lib_empc_terminal(&h, x, thrust) == FSMPC_LIB_OK;
            }
        }
    }
    printf("ok %lu\n", ok);
    return 0;
}
