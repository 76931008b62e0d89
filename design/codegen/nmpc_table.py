"""The constant data of one NMPC (5.12) for the C runtime (``fsmpc_nmpc_data`` of
templates/runtime/fsmpc_nmpc.h) as plain numbers: the codegen stage writes it as C, the ctypes
harness (design/sim/nmpc_c.py) builds it in memory (READINGS N1, N5).

The solver options are SOLVER (tolerance, iteration bounds); they are part of the generated
data, so the C code of a case states its own bounds.
"""
from pathlib import Path

import numpy as np

from design.errors import DesignError

RUNTIME = Path(__file__).resolve().parents[2] / "templates" / "runtime"
ELLIPSOID, POLYTOPE_INTERVAL = 0, 1
VERSION = 2               # FSMPC_NMPC_VERSION (2: the value term is the closed-loop eMPC cost)
MAX_REGION_SOLVES = 16    # READINGS N9: solves of one piece-consistent solve (<= FSMPC_NMPC_REGION_SOLVE_LIMIT)
PIECE_LEN = 6             # FSMPC_EMPC_PIECE_LEN(2): a one-axis piece (H upper triangle, f, c) per axis
NJ = 17                   # FSMPC_NMPC_NJ: reals of a stage's compact Jacobian of (5.10) (fsmpc_nmpc_model.h)
# READINGS N5: KKT tolerance 1e-9 (tighter than IPOPT's 1e-8, so that agreement measures
# IPOPT's error); a warm-started solve gets 60 iterations, a cold one 300.
SOLVER = {"double": {"tol": 1e-9, "max_iter": 60, "max_iter_cold": 300, "mu_warm": 1e-4},
          "float": {"tol": 2e-4, "max_iter": 60, "max_iter_cold": 300, "mu_warm": 1e-3}}


def nmpc_table(d, precision="double"):
    """fsmpc_nmpc_data of an ``NMPCData`` as a dict of numbers (field -> int, float or list)."""
    if d.state_box is not None:
        raise DesignError("the C NMPC runtime has no state constraint X (--state-box): "
                          "use --runtime python")
    ts, tc = d.terminal_set, d.terminal_cost
    kind = tc.get("kind", "quadratic")
    if not all(k in tc for k in ("W", "e5_abs", "e5_poly")) or kind not in ("quadratic", "empc_closed_loop_cost"):
        raise DesignError(f"the C NMPC runtime evaluates the terminal cost e'We + a1|e5| + a2 e5^2 + a3 e5^3 + "
                          f"a4 e5^4 (fsmpc_nmpc_terminal_cost); this design's terminal cost "
                          f"({tc.get('kind', sorted(tc))}) needs that one function extended")
    M = np.asarray(d.M, float)
    sym = lambda Q: (0.5 * (np.asarray(Q, float) + np.asarray(Q, float).T)).ravel().tolist()
    opts = SOLVER[precision]
    t = {"version": VERSION, "horizon": int(d.horizon), "u_rows": len(d.U_b),
         "max_iter": opts["max_iter"], "max_iter_cold": opts["max_iter_cold"],
         "delta": d.delta, "mass": d.mass, "omega0": d.omega0, "radius": d.radius,
         "M": M.ravel().tolist(), "M_inv": np.linalg.inv(M).ravel().tolist(),
         "Q_e": sym(np.diag(d.Q_e) if np.ndim(d.Q_e) == 1 else d.Q_e),
         "Q_u": sym(np.diag(d.Q_u) if np.ndim(d.Q_u) == 1 else d.Q_u),
         "kfb": [d.gains.k1, d.gains.k2, d.gains.k3],
         "U_A": np.asarray(d.U_A, float).ravel().tolist(), "U_b": np.asarray(d.U_b, float).tolist(),
         "W": sym(tc["W"]), "e5_abs": float(tc["e5_abs"]), "e5_poly": [float(v) for v in tc["e5_poly"]],
         "P": [0.0] * 25, "beta": 0.0, "T_A": [], "T_b": [], "e5_max": 0.0,
         "tol": opts["tol"], "mu_warm": opts["mu_warm"], "value": 0, "value_scale": 0.0, "max_region_solves": 1}
    if kind == "empc_closed_loop_cost":                  # design/empc/closed_loop.py, READINGS N9
        if precision == "float":
            raise DesignError("the C NMPC runtime supports the empc_closed_loop_cost terminal cost in double only "
                              "(READINGS N9: in float the interior point misses its tolerance on many cold "
                              "solves); set tuning.precision: double")
        v = d.terminal_value
        if v is None or [list(b) for b in v.blocks] != [[0, 2], [1, 3]]:
            raise DesignError("the C NMPC runtime evaluates the closed-loop cost on the separable one-axis "
                              "table ((e1, e3), (e2, e4)); this design's cost has other blocks")
        t.update(value=1, value_scale=float(tc["empc_cost_scale"]), max_region_solves=MAX_REGION_SOLVES)
    if ts["kind"] == "ellipsoid":
        t.update(terminal_kind=ELLIPSOID, terminal_rows=0, P=sym(ts["P"]), beta=float(ts["beta"]))
    elif ts["kind"] == "polytope_interval":
        A = np.asarray(ts["A"], float)
        t.update(terminal_kind=POLYTOPE_INTERVAL, terminal_rows=len(A), T_A=A.ravel().tolist(),
                 T_b=np.asarray(ts["b"], float).tolist(), e5_max=float(ts["e5_max"]))
    else:
        raise DesignError(f"the C NMPC runtime has no terminal set of kind {ts['kind']!r}")
    return t


def work_len(t):
    """Reals of the work array (mirrors fsmpc_nmpc_layout_of; tested against the C function)."""
    N, m = t["horizon"], t["u_rows"]
    mt = (1 if t["terminal_kind"] == ELLIPSOID else t["terminal_rows"] + 2) + (2 if t["e5_abs"] else 0)
    plan = 6 * (N + 1) + 3 * N + 1 + 6 * N + 2 * m * N + 2 * mt
    trial = 6 * (N + 1) + 3 * N + 1 + m * N + mt
    direction = 6 * (N + 1) + 3 * N + 1 + 6 * N + 2 * m * N + 2 * mt
    lin = NJ * N + 81 * N + 9 * N + 49 + 7 + 2 * m * N + mt + 7 * mt + 9 * N + 7 + 6 * N
    ric = 36 * (N + 1) + 6 * (N + 1) + 18 * N + 3 * N
    return plan + 3 * N + plan + trial + direction + lin + ric + (2 * PIECE_LEN + 2 if t["value"] else 0)
