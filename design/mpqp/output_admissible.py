"""LQR terminal ingredients and the maximal output-admissible set (Gilbert & Tan 1991).

Used for the eMPC terminal set of Sec. 2.4 / eq. (5.42): the terminal cost is the DARE solution P
of (A, B, Q, R) and the terminal set X_t is the maximal output-admissible set of the LQR closed loop
x+ = (A - B K) x under the state constraints H_x x <= h_x and the input constraints H_u (-K x) <= h_u.

The thesis prints the Riccati equation and the terminal law of Sec. 2.4 with typos (a misplaced
inverse and the continuous-time gain R^-1 B'P); the project's reading (notes/thesis-readings.md,
"K is the discrete LQR gain") is K = (R + B'PB)^-1 B'PA with u = -K x, used here.
"""
from __future__ import annotations

import numpy as np
from scipy.optimize import linprog

from design.geometry.polyhedra import normalize_rows, remove_redundant_lp
from design.mpqp import refine


def lqr_terminal(A, B, Q, R):
    """DARE solution P and discrete LQR gain K = (R + B'PB)^-1 B'PA (control law u = -K x),
    refined in longdouble (design/mpqp/refine.py: the same bits on every BLAS kernel)."""
    P, K = refine.dare(A, B, Q, R)
    return refine.rounded(P), refine.rounded(K)


_MEMO = {}                  # (data bytes) -> (H, h): O_inf is a pure function of its data
_MEMO_SIZE = 64


def maximal_output_admissible_set(A_cl, Y, y, max_steps=1000, tol=1e-9):
    """O_inf of (A_cl, Y, y), memoized in this process on the exact bytes of the data (the
    one-axis problem's terminal set is asked for many times with the same data, e.g. by the
    normalized table and by every test building the problem): a fresh copy of the one result."""
    A_cl, Y = np.atleast_2d(np.asarray(A_cl, float)), np.atleast_2d(np.asarray(Y, float))
    y = np.asarray(y, float).ravel()
    key = (A_cl.shape, Y.shape, A_cl.tobytes(), Y.tobytes(), y.tobytes(), int(max_steps), float(tol))
    if key not in _MEMO:
        if len(_MEMO) >= _MEMO_SIZE:
            _MEMO.pop(next(iter(_MEMO)))
        _MEMO[key] = _maximal_output_admissible_set(A_cl, Y, y, max_steps, tol)
    H, h = _MEMO[key]
    return H.copy(), h.copy()


def _maximal_output_admissible_set(A_cl, Y, y, max_steps, tol):
    """O_inf = {x : Y A_cl^k x <= y for all k >= 0} as a non-redundant H-polytope (H, h).

    Gilbert & Tan (1991), Algorithm 3.2: O_t = {x : Y A_cl^k x <= y, k = 0..t}; stop at the first t
    with O_{t+1} = O_t, i.e. when every row of Y A_cl^(t+1) is redundant on O_t (one LP per row).
    Finite determination needs A_cl Schur stable, (A_cl, Y) observable and 0 in the interior of
    {Y x <= y}; a ValueError is raised if it does not terminate within `max_steps`.
    """
    if np.max(np.abs(np.linalg.eigvals(A_cl))) >= 1.0:
        raise ValueError("closed loop is not Schur stable")
    if np.any(y <= 0):
        raise ValueError("origin must lie in the interior of the constraint set")
    H, h = Y.copy(), y.copy()
    Ak = np.eye(A_cl.shape[0], dtype=refine.LD)    # powers in longdouble: kernel-independent rows
    for _ in range(max_steps):
        Ak = Ak @ A_cl.astype(refine.LD)
        new = refine.rounded(Y.astype(refine.LD) @ Ak)
        if all(_row_max(H, h, row) <= yi + tol for row, yi in zip(new, y)):
            H, h, _, _ = normalize_rows(H, h)
            keep = remove_redundant_lp(H, h)
            return H[keep], h[keep]
        H, h = np.vstack([H, new]), np.concatenate([h, y])
    raise ValueError("output-admissible set not finitely determined within max_steps")


def _row_max(H, h, row):
    """max row.x over {H x <= h}; +inf when unbounded."""
    res = linprog(-row, A_ub=H, b_ub=h, bounds=[(None, None)] * H.shape[1], method="highs")
    return -res.fun if res.status == 0 else np.inf


def lqr_output_admissible_set(A, B, K, state_constraints, input_constraints):
    """Maximal output-admissible set of x+ = (A - B K) x with H_x x <= h_x and H_u (-K x) <= h_u."""
    Hx, hx = (np.asarray(v, float) for v in state_constraints)
    Hu, hu = (np.asarray(v, float) for v in input_constraints)
    A, B, K = (np.atleast_2d(np.asarray(M, float)) for M in (A, B, K))
    Y = np.vstack([Hx, refine.rounded(-refine.ld(Hu) @ K)])
    y = np.concatenate([hx.ravel(), hu.ravel()])
    return maximal_output_admissible_set(refine.rounded(A - refine.ld(B) @ K), Y, y)
