"""Closed-loop cost of the eMPC law, evaluated on the law table alone (issues 11, 14; READINGS
"Issue 11/14 (closed-loop terminal cost)").

    J(x) = sum_{k=0}^{T(x)-1} l(x_k, kappa(x_k)) + x_T' P x_T,   x_{k+1} = A x_k + B kappa(x_k),
    l(x, u) = x'Qx + u'Ru,   T(x) = first k with x_k in X_f = {Xf_A x <= Xf_b}

kappa is the law table's first-input law u0 = F_l x + g_l (design/empc/laws.py table_evaluate, the
Python reference of the C walk), P the DARE matrix of the mpQP's terminal cost and X_f its terminal
set (the LQR maximal output-admissible set, where kappa = -K x). T(x) <= T_max is certified at design
time (design/kappa2/closed_loop_cost.py); a path longer than T_max is an error (a corrupted table, the
C runtime's FSMPC_CORRUPT_TABLE), a path leaving the feasible set is "outside". A state on the
boundary of the feasible set may be "outside" for the tree (within its eps) or for the NMPC's
constraint tolerance: there the law of (1 - BOUNDARY_SHRINK) x is applied at x (the law is continuous).

Piece. Along the fixed law sequence l_0 .. l_{T-1} of the path through x the states are affine in x,
x_k = M_k x + m_k (M_0 = I, m_0 = 0, M_{k+1} = (A + B F_k) M_k, m_{k+1} = (A + B F_k) m_k + B g_k), so
J restricted to that sequence is the quadratic x'Hx + f'x + c with H, f, c accumulated along the path
(H PSD: a sum of PSD forms of affine maps). The NMPC freezes this piece during one solve, as it froze
the value pieces before (READINGS N9). The C runtime (templates/runtime/fsmpc_empc_path.c
fsmpc_rt_empc_path_cost) does the same arithmetic.
"""
from __future__ import annotations

import numpy as np

from design.empc.law_tree import StartGrid
from design.empc.laws import scale_of, table_evaluate
from design.errors import DesignError

BOUNDARY_SHRINK = 1e-7    # relative: a state this close outside the feasible set takes the law just inside
GRID_BATCH = 4096         # batches of at least this many states walk the law tree from a StartGrid


class ClosedLoopCost:
    """J of the module docstring on the law table ``table`` (the dict of design.empc.laws.law_table)
    for the problem ``problem`` = dict(A, B, Q, R, P, Xf_A, Xf_b) and the bound ``T_max``."""

    def __init__(self, table, problem, T_max):
        self.table = table
        g = {k: np.atleast_2d(np.asarray(problem[k], float)) for k in ("A", "B", "Q", "R", "P", "Xf_A")}
        self.A, self.B, self.Q, self.R, self.P, self.Xf_A = (g[k] for k in ("A", "B", "Q", "R", "P", "Xf_A"))
        self.Xf_b = np.asarray(problem["Xf_b"], float).ravel()
        self.T_max = int(T_max)
        self.nx, self.nu = self.B.shape
        if table["nx"] != self.nx or table["nu"] != self.nu:
            raise DesignError(f"closed-loop cost: law table is {table['nx']}x{table['nu']}, problem "
                              f"{self.nx}x{self.nu}")
        nu, nx = self.nu, self.nx
        self.F = np.asarray(table["law_F"], float).reshape(-1, nu, nx)
        self.g = float(table.get("scale_a", 1.0)) * np.asarray(table["law_g"], float).reshape(-1, nu)   # a g (S13.1)
        self._axis_rows, self._axis_bound = self._axis_prefilter()
        self._grid = None

    def in_terminal_set(self, X):
        """Xf_A x <= Xf_b row by row, as one product. States that violate one of the few rows bounding
        X_f along the axes by more than a margin (1e-9 of the data scale, far above rounding) are
        outside without the full product (the paths spend most steps far from X_f); the others
        get the full test."""
        X = np.atleast_2d(X)
        inside = np.zeros(len(X), dtype=bool)
        S = X @ self._axis_rows.T
        near = S[:, 0] <= self._axis_bound[0]
        for j in range(1, len(self._axis_bound)):
            near &= S[:, j] <= self._axis_bound[j]
        near = np.flatnonzero(near)
        inside[near] = np.all(X[near] @ self.Xf_A.T <= self.Xf_b, axis=1)
        return inside

    def _axis_prefilter(self):
        """Rows of X_f tightest along +-e_c (the prefilter of in_terminal_set) and their bound + margin."""
        with np.errstate(divide="ignore", invalid="ignore"):
            rows = sorted({int(np.nanargmax(sg * self.Xf_A[:, c] / np.abs(self.Xf_b)))
                           for c in range(self.nx) for sg in (1.0, -1.0)})
        margin = 1e-9 * max(1.0, float(np.abs(self.Xf_b).max()))
        return self.Xf_A[rows], self.Xf_b[rows] + margin

    def law(self, X):
        """Law index (-1 outside) and u0 = F x + g at the states X: the table's law at x or, where x
        is outside by at most BOUNDARY_SHRINK relative (on the boundary of the feasible set up to
        the tree's eps or the NMPC's constraint tolerance), the law at (1 - BOUNDARY_SHRINK) x."""
        law, u = self._evaluate_table(X)
        out = np.flatnonzero(law < 0)
        if out.size:
            law2 = self._evaluate_table((1.0 - BOUNDARY_SHRINK) * X[out])[0]
            law[out] = law2
            ok = out[law2 >= 0]
            u[ok] = np.einsum("kij,kj->ki", self.F[law[ok]], X[ok]) + self.g[law[ok]]
        return law, u

    def _evaluate_table(self, X):
        """table_evaluate (design/empc/laws.py), its walk from a StartGrid for large batches (the
        same labels; built at the first batch of GRID_BATCH states or more)."""
        if len(X) < GRID_BATCH and self._grid is None:
            return table_evaluate(self.table, X)
        if self._grid is None:
            self._grid = StartGrid(self.table["tree"], scale_of(self.table))
        return table_evaluate(self.table, X, walker=self._grid)

    def evaluate(self, X, pieces=True):
        """Per state of X (k x nx): J (NaN outside the feasible set), T (-1 outside), the piece
        (H (k x nx x nx), f (k x nx), c (k); None unless ``pieces``) and the status: 0 ok, 1 outside,
        2 T_max exceeded. The states still on their way are carried as compact arrays."""
        X = np.atleast_2d(np.asarray(X, float))
        k, n = X.shape
        J, T, status, x_T = np.zeros(k), np.zeros(k, dtype=np.int64), np.zeros(k, dtype=np.int64), X.copy()
        pc = _Piece(k, n) if pieces else None
        i = np.flatnonzero(~self.in_terminal_set(X))
        x, Ji = X[i], np.zeros(len(i))
        for step in range(self.T_max + 1):
            if not i.size:
                break
            if step == self.T_max:
                status[i] = 2
                break
            law, u = self.law(x)
            keep = law >= 0
            if not keep.all():
                status[i[~keep]] = 1
                i, x, Ji, law, u = i[keep], x[keep], Ji[keep], law[keep], u[keep]
            Ji += np.einsum("ka,ab,kb->k", x, self.Q, x) + np.einsum("ka,ab,kb->k", u, self.R, u)
            if pc is not None:
                pc.stage(self, i, law)
            x = x @ self.A.T + u @ self.B.T
            done = self.in_terminal_set(x)
            if done.any():
                J[i[done]], x_T[i[done]], T[i[done]] = Ji[done], x[done], step + 1
                i, x, Ji = i[~done], x[~done], Ji[~done]
        ok = status == 0
        J += np.einsum("ka,ab,kb->k", x_T, self.P, x_T)
        J[~ok], T[~ok] = np.nan, -1
        return J, T, (None if pc is None else pc.terminal(self.P)), status

    def cost(self, X):
        """J at the states X (NaN outside); DesignError when a path exceeds T_max."""
        J, T, _, status = self.evaluate(X, pieces=False)
        if np.any(status == 2):
            raise DesignError(f"closed-loop cost: a path exceeds T_max = {self.T_max} (corrupted table?)")
        return J


class _Piece:
    """The quadratic piece x'Hx + f'x + c of J along each state's law sequence (module docstring):
    x_k = M x + m, accumulated per stage; the terminal term x_T'P x_T added at the end."""

    def __init__(self, k, n):
        self.M = np.broadcast_to(np.eye(n), (k, n, n)).copy()
        self.m = np.zeros((k, n))
        self.H, self.f, self.c = np.zeros((k, n, n)), np.zeros((k, n)), np.zeros(k)

    def stage(self, cost, i, law):
        """Add l(x_k, u_k) of the states i (laws ``law``) to the piece; step M, m."""
        Q, R, A, B = cost.Q, cost.R, cost.A, cost.B
        F, g = cost.F[law], cost.g[law]
        Mi, mi = self.M[i], self.m[i]
        Gu = np.einsum("kua,kab->kub", F, Mi)             # u_k = Gu x + gu
        gu = np.einsum("kua,ka->ku", F, mi) + g
        self.H[i] += (np.einsum("kba,bc,kcd->kad", Mi, Q, Mi) + np.einsum("kua,uv,kvb->kab", Gu, R, Gu))
        self.f[i] += 2.0 * (np.einsum("kba,kb->ka", Mi, mi @ Q.T) + np.einsum("kua,kv,uv->ka", Gu, gu, R))
        self.c[i] += np.einsum("ka,ab,kb->k", mi, Q, mi) + np.einsum("ku,uv,kv->k", gu, R, gu)
        self.M[i] = np.einsum("ab,kbc->kac", A, Mi) + np.einsum("au,kub->kab", B, Gu)
        self.m[i] = mi @ A.T + gu @ B.T

    def terminal(self, P):
        """(H, f, c) with x_T'P x_T, x_T = M x + m, added."""
        M, m = self.M, self.m
        H = self.H + np.einsum("kba,kbc->kac", M, np.einsum("ab,kbc->kac", P, M))
        f = self.f + 2.0 * np.einsum("kba,kb->ka", M, m @ P.T)
        c = self.c + np.einsum("ka,ab,kb->k", m, P, m)
        return 0.5 * (H + H.transpose(0, 2, 1)), f, c


class ClosedLoopTerminal:
    """The closed-loop cost term of kappa2's l_N for the NMPC: sum over blocks of J(e_b) (separable:
    (e1, e3) and (e2, e4)). Same interface as the former value term: ``regions(e)`` names the frozen
    pieces (the piece data themselves: equal law sequences give equal data), ``quadratics(ids)``
    the NMPC's parameter vector (H.ravel(), f, c per block), ``value(e)``."""

    def __init__(self, cost, blocks):
        self.cost = cost
        self.blocks = tuple(tuple(int(i) for i in b) for b in blocks)
        if any(len(b) != cost.nx for b in self.blocks):
            raise DesignError(f"closed-loop cost: blocks {self.blocks} do not match the table's nx = {cost.nx}")

    def regions(self, e):
        """Piece per block at e (outside the feasible set: the LQR quadratic x'Px)."""
        e = np.asarray(e, float)
        X = np.array([e[list(b)] for b in self.blocks])
        _, _, (H, f, c), status = self.cost.evaluate(X)
        if np.any(status == 2):
            raise DesignError(f"closed-loop cost: a path exceeds T_max = {self.cost.T_max}")
        out = []
        for j in range(len(self.blocks)):
            if status[j] == 1:
                out.append(tuple(np.concatenate([self.cost.P.ravel(), np.zeros(self.cost.nx), [0.0]]).tolist()))
            else:
                out.append(tuple(np.concatenate([H[j].ravel(), f[j], [c[j]]]).tolist()))
        return tuple(out)

    @staticmethod
    def quadratics(ids):
        return np.concatenate([np.asarray(p, float) for p in ids])

    def value(self, e):
        return float(self.values(np.asarray(e, float)[None])[0])

    def values(self, E):
        """sum over blocks of J(e_b) for the states E (p x >= nx per block), in one batch."""
        E = np.atleast_2d(np.asarray(E, float))
        J = self.cost.cost(np.vstack([E[:, list(b)] for b in self.blocks]))
        return J.reshape(len(self.blocks), len(E)).sum(axis=0)


def closed_loop_terminal(tc, table, where="kappa2.json"):
    """The ClosedLoopTerminal of a published terminal cost ``tc`` (kind "empc_closed_loop_cost":
    closed_loop {A, B, Q, R, P, Xf_A, Xf_b}, T_max, empc_cost_blocks) on the law table ``table``."""
    try:
        cost = ClosedLoopCost(table, tc["closed_loop"], int(tc["T_max"]))
        return ClosedLoopTerminal(cost, tc["empc_cost_blocks"])
    except (KeyError, TypeError, ValueError) as exc:
        raise DesignError(f"{where}: terminal_cost closed_loop / T_max / empc_cost_blocks missing or "
                          f"malformed ({exc})") from exc
