"""Generic terminal ingredients of kappa1 and kappa2, as stored in the JSON artifacts
and consumed by the simulation (NMPC) and the C code generator.

terminal_cost  {"W": 5x5, "e5_abs": a1, "e5_poly": [a2, a3, a4]}  (kind "quadratic", or no kind)
    l_N(e) = e'We + a1 |e5| + a2 e5^2 + a3 e5^3 + a4 e5^4, e = (e1, .., e5)
    (kappa1: eq. 5.23 with a1 = 0; kappa2: eq. 5.48 with x'P_bar x for l_eMPC).
    kind "empc_closed_loop_cost" (kappa2 where no quadratic certifies (5.58), READINGS K2.7): the
    same generic part PLUS empc_cost_scale * sum_b J(e_b) over empc_cost_blocks, J the closed-loop
    cost of the eMPC law on its law table (design/empc/closed_loop.py); terminal_cost() here evaluates the
    generic part only.
terminal_set
    {"kind": "ellipsoid", "P": 5x5, "beta": b}            {e : e'Pe <= b}   (5.37)
    {"kind": "polytope_interval", "A": k x 4, "b": k, "e5_max": m}
                                  {e : A (e1..e4) <= b, |e5| <= m}           (5.57)
Functions take numpy vectors or casadi symbols; e may have 5 or 6 entries (alpha last).
"""

import warnings

import casadi as ca
import numpy as np


def _sym(e):
    return isinstance(e, (ca.SX, ca.MX))


def terminal_cost(tc, e):
    W = np.asarray(tc["W"], float)
    a1 = float(tc["e5_abs"])
    a2, a3, a4 = (float(v) for v in tc["e5_poly"])
    if _sym(e):
        x = e[:5]
        e5 = e[4]
        return ca.mtimes([x.T, ca.DM(W), x]) + a1 * ca.fabs(e5) + a2 * e5**2 + a3 * e5**3 + a4 * e5**4
    x = np.asarray(e, float)[:5]
    e5 = x[4]
    return float(x @ W @ x + a1 * abs(e5) + a2 * e5**2 + a3 * e5**3 + a4 * e5**4)


def terminal_set_constraints(ts, e):
    """g(e) with the set = {g(e) <= 0} (casadi or numpy)."""
    if ts["kind"] == "ellipsoid":
        P = np.asarray(ts["P"], float)
        if _sym(e):
            return ca.mtimes([e[:5].T, ca.DM(P), e[:5]]) - float(ts["beta"])
        x = np.asarray(e, float)[:5]
        return np.array([x @ P @ x - float(ts["beta"])])
    if ts["kind"] == "polytope_interval":
        A, b, m = np.asarray(ts["A"], float), np.asarray(ts["b"], float), float(ts["e5_max"])
        if _sym(e):
            return ca.vertcat(ca.mtimes(ca.DM(A), e[:4]) - ca.DM(b), e[4] - m, -e[4] - m)
        x = np.asarray(e, float)
        return np.concatenate([A @ x[:4] - b, [x[4] - m, -x[4] - m]])
    raise ValueError(f"unknown terminal set kind {ts['kind']!r}")


def in_terminal_set(ts, e, tol=0.0):
    return bool(np.max(terminal_set_constraints(ts, e)) <= tol)


TINY_FRACTION = 0.01     # a terminal set reaching less than 1 % of the position box is "tiny"


def warn_if_tiny(stage, e1_extent, position_box, tuning_hint):
    """Warn (stderr, not an error) when a terminal set's extent along e1 (m) is tiny relative to the
    position box (m): the design is valid, but the NMPC needs long horizons to reach it."""
    if e1_extent < TINY_FRACTION * position_box:
        warnings.warn(f"{stage}: the terminal set reaches only {e1_extent:.3g} m along e1, "
                      f"{100 * e1_extent / position_box:.2g} % of the {position_box:g} m position box: the "
                      f"tuning does not fit this robot; change {tuning_hint}", stacklevel=2)
