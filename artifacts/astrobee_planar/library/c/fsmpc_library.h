/**
 * @file fsmpc_library.h
 * @brief Fault-library dispatch runtime (fixed, hand-written; issue 13, READINGS L2).
 *
 * A robot's fault library holds one design per congruence class of fault scenarios (at most K
 * failed thrusters, each stuck at 0 or at f_max). fsmpc_lib_dispatch() maps a detected fault
 * (failed-thruster bit mask + stuck forces) onto its class' entry and the group element
 * g = (perm, Q, det Q) that maps the scenario onto the entry's representative. The handle's
 * controllers take the robot's OWN state and return its OWN thruster forces:
 *
 *   state in     (x1, y1) -> W (x1, y1), (x2, y2) -> W (x2, y2), alpha -> det*alpha + psi,
 *                omega -> det*omega, W = I (rotation) or diag(1, -1) (reflection), R(psi) = W Q^T
 *   forces out   thrust_own[i] = thrust_rep[perm[i]]
 *
 * Reflections reverse the orbit sense (the robot then orbits at -omega0; READINGS L2).
 *
 * Stuck forces: a failed thruster's force f counts as 0 when |f| <= FSMPC_LIB_STUCK_TOL * f_max
 * and as f_max when |f - f_max| <= FSMPC_LIB_STUCK_TOL * f_max; anything else is
 * FSMPC_LIB_NOT_IN_LIBRARY (the library designs only these extremes).
 *
 * The library data (entries, elements, dispatch rows) is generated (fsmpc_<robot>_library.c);
 * this file and fsmpc_library.c are the same for every robot. No allocation, no global state,
 * every loop bounded by FSMPC_LIB_MAX_THRUSTERS or by the table sizes; outputs are written only
 * on FSMPC_LIB_OK.
 */
#ifndef FSMPC_LIBRARY_H
#define FSMPC_LIBRARY_H

#include <stdint.h>
#include "fsmpc_runtime.h"

#ifdef __FAST_MATH__
#error "fsmpc_library: do not compile with -ffast-math (NaN checks and rounding are part of the contract)"
#endif

#ifdef __cplusplus
extern "C" {
#endif

#define FSMPC_LIB_MAX_THRUSTERS 32          /**< bit mask width: thrusters per robot, at most */
#define FSMPC_LIB_NX 6                      /**< robot state (x1, y1, alpha, x2, y2, omega) */
#define FSMPC_LIB_STUCK_TOL 1e-9            /**< stuck-force classification, relative to f_max */

/** Status of the library functions: the runtime's fsmpc_status codes (FSMPC_OK, ...) passed
 *  through, plus the library's own. */
typedef fsmpc_status fsmpc_lib_status;
#define FSMPC_LIB_OK FSMPC_OK
#define FSMPC_LIB_OUTSIDE_PARTITION FSMPC_OUTSIDE_PARTITION   /**< state outside the entry's eMPC partition */
#define FSMPC_LIB_NONFINITE_INPUT FSMPC_NONFINITE_INPUT       /**< NaN/inf state or stuck force */
#define FSMPC_LIB_INFEASIBLE_DEMAND FSMPC_INFEASIBLE_DEMAND   /**< the allocator cannot realise the demand */
#define FSMPC_LIB_NULL_ARGUMENT FSMPC_NULL_ARGUMENT
#define FSMPC_LIB_CORRUPT_TABLE FSMPC_CORRUPT_TABLE           /**< inconsistent library data (sizes, indices, det, perm) */
#define FSMPC_LIB_NOT_IN_LIBRARY ((fsmpc_status)16)  /**< more than K failures, unknown thruster bits, or a stuck
                                                          force that is neither 0 nor f_max (FSMPC_LIB_STUCK_TOL) */
#define FSMPC_LIB_NOT_MICRO_ORBIT ((fsmpc_status)17) /**< the entry is nominal or uncontrollable: no controllers */
#define FSMPC_LIB_NOT_AVAILABLE ((fsmpc_status)19)   /**< the entry was generated without this part (allocator, eMPC) */

/** Kind of a library entry (READINGS L1). */
enum { FSMPC_LIB_MICRO_ORBIT = 0, FSMPC_LIB_NOMINAL = 1, FSMPC_LIB_UNCONTROLLABLE = 2 };

/** One entry: the representative's generated scenario data (design/codegen; NULL unless micro_orbit)
 *  and kappa2's terminal-controller constants. */
typedef struct {
    int32_t kind;                           /**< FSMPC_LIB_MICRO_ORBIT, _NOMINAL or _UNCONTROLLABLE */
    const fsmpc_scenario *scenario;         /**< fsmpc_<case>_scenario of the representative */
    fsmpc_real k_w;                         /**< per-step e5 gain of (5.43) */
    fsmpc_real delta;                       /**< sampling time, s */
} fsmpc_lib_entry;

/** One group element: L = blkdiag(Q, det Q), thruster i -> perm[i]. */
typedef struct {
    fsmpc_real Q[4];                        /**< row-major 2x2 */
    fsmpc_real psi;                         /**< R(psi) = W Q^T (rad) */
    int32_t det;                            /**< +1 rotation, -1 reflection */
    uint8_t perm[FSMPC_LIB_MAX_THRUSTERS];
} fsmpc_lib_element;

/** One scenario: failed bit mask, bits of the failed thrusters stuck at f_max, entry, element. */
typedef struct {
    uint32_t mask;
    uint32_t at_max;
    uint16_t entry;
    uint16_t element;
} fsmpc_lib_row;

/** A robot's library (generated data). Rows sorted by (mask, at_max). */
typedef struct {
    uint32_t n_thrusters, max_failures, n_entries, n_elements, n_rows;
    const fsmpc_real *f_max;                /**< n_thrusters */
    const fsmpc_lib_entry *entries;
    const fsmpc_lib_element *elements;
    const fsmpc_lib_row *rows;
} fsmpc_lib;

/** Result of a dispatch (caller-owned; valid as long as the library data). */
typedef struct {
    const fsmpc_lib *lib;
    const fsmpc_lib_entry *entry;
    const fsmpc_lib_element *element;
    uint32_t entry_index, element_index;
    int32_t kind;
} fsmpc_lib_handle;

/**
 * @brief Map a detected fault onto its library entry and group element.
 * @param[in]  lib          the robot's library
 * @param[in]  failed_mask  bit i set = thruster i (robot file order) failed
 * @param[in]  stuck        n_thrusters stuck forces (N); only the failed thrusters' are read
 * @param[out] out          handle (written on FSMPC_LIB_OK only)
 * @return FSMPC_LIB_OK, FSMPC_LIB_NOT_IN_LIBRARY, FSMPC_LIB_NONFINITE_INPUT, FSMPC_LIB_NULL_ARGUMENT
 *         or FSMPC_LIB_CORRUPT_TABLE
 */
fsmpc_lib_status fsmpc_lib_dispatch(const fsmpc_lib *lib, uint32_t failed_mask, const fsmpc_real *stuck,
                                    fsmpc_lib_handle *out);

/** @brief The robot's own state mapped into the representative's (READINGS L2). */
fsmpc_lib_status fsmpc_lib_state_in(const fsmpc_lib_handle *h, const fsmpc_real x[FSMPC_LIB_NX],
                                    fsmpc_real x_rep[FSMPC_LIB_NX]);

/**
 * @brief kappa_fb (5.2) of the entry for the robot's own state; thrust = the robot's own n_thrusters
 *        forces (N), stuck thrusters at their stuck force. Point stabilisation at the origin.
 */
fsmpc_lib_status fsmpc_lib_kappa_fb(const fsmpc_lib_handle *h, const fsmpc_real x[FSMPC_LIB_NX],
                                    fsmpc_real *thrust);

/**
 * @brief kappa2's terminal controller (5.43) with the entry's eMPC law, own state in, own thrust out:
 *        F = M^-1 (R(a)^-1 (mu, 0) + (0, f(e5), -k_w e5 / delta)). FSMPC_LIB_OUTSIDE_PARTITION
 *        outside the eMPC partition.
 */
fsmpc_lib_status fsmpc_lib_empc_terminal(const fsmpc_lib_handle *h, const fsmpc_real x[FSMPC_LIB_NX],
                                         fsmpc_real *thrust);

#ifdef __cplusplus
}
#endif
#endif /* FSMPC_LIBRARY_H */
