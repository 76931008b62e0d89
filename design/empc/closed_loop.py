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

from design.empc.laws import table_evaluate
from design.errors import DesignError

BOUNDARY_SHRINK = 1e-7    # relative: a state this close outside the feasible set takes the law just inside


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

    def in_terminal_set(self, X):
        return np.all(X @ self.Xf_A.T <= self.Xf_b, axis=1)

    def law(self, X):
        """Law index (-1 outside) and u0 = F x + g at the states X: the table's law at x or, where x
        is outside by at most BOUNDARY_SHRINK relative (on the boundary of the feasible set up to
        the tree's eps or the NMPC's constraint tolerance), the law at (1 - BOUNDARY_SHRINK) x."""
        law, u = table_evaluate(self.table, X)
        out = np.flatnonzero(law < 0)
        if out.size:
            law2 = table_evaluate(self.table, (1.0 - BOUNDARY_SHRINK) * X[out])[0]
            law[out] = law2
            ok = out[law2 >= 0]
            u[ok] = np.einsum("kij,kj->ki", self.F[law[ok]], X[ok]) + self.g[law[ok]]
        return law, u

    def evaluate(self, X):
        """Per state of X (k x nx): J (NaN outside the feasible set), T (-1 outside), the piece
        (H (k x nx x nx), f (k x nx), c (k)) and the status: 0 ok, 1 outside, 2 T_max exceeded."""
        X = np.atleast_2d(np.asarray(X, float))
        k, n = X.shape
        x = X.copy()
        M = np.broadcast_to(np.eye(n), (k, n, n)).copy()
        m = np.zeros((k, n))
        H, f, c, J = np.zeros((k, n, n)), np.zeros((k, n)), np.zeros(k), np.zeros(k)
        T = np.zeros(k, dtype=np.int64)
        status = np.zeros(k, dtype=np.int64)
        live = ~self.in_terminal_set(x)
        for step in range(self.T_max + 1):
            if not live.any():
                break
            i = np.flatnonzero(live)
            if step == self.T_max:
                status[i] = 2
                break
            law, u = self.law(x[i])
            out = law < 0
            status[i[out]] = 1
            i, law, u = i[~out], law[~out], u[~out]
            self._stage(i, law, u, x, M, m, H, f, c, J)
            T[i] += 1
            live[:] = False
            live[i] = ~self.in_terminal_set(x[i])
        ok = status == 0
        PM = np.einsum("ab,kbc->kac", self.P, M)          # terminal x_T'P x_T, x_T = M x + m
        H += np.einsum("kba,kbc->kac", M, PM)
        f += 2.0 * np.einsum("kba,kb->ka", M, m @ self.P.T)
        c += np.einsum("ka,ab,kb->k", m, self.P, m)
        J += np.einsum("ka,ab,kb->k", x, self.P, x)
        J[~ok], T[~ok] = np.nan, -1
        return J, T, (0.5 * (H + H.transpose(0, 2, 1)), f, c), status

    def _stage(self, i, law, u, x, M, m, H, f, c, J):
        """Add l(x_k, u_k) of the states i (laws ``law``, inputs u) to J and the piece; step x, M, m."""
        Q, R, A, B = self.Q, self.R, self.A, self.B
        F, g = self.F[law], self.g[law]
        xi, Mi, mi = x[i], M[i], m[i]
        J[i] += np.einsum("ka,ab,kb->k", xi, Q, xi) + np.einsum("ka,ab,kb->k", u, R, u)
        Gu = np.einsum("kua,kab->kub", F, Mi)             # u_k = Gu x + gu
        gu = np.einsum("kua,ka->ku", F, mi) + g
        H[i] += (np.einsum("kba,bc,kcd->kad", Mi, Q, Mi) + np.einsum("kua,uv,kvb->kab", Gu, R, Gu))
        f[i] += 2.0 * (np.einsum("kba,kb->ka", Mi, mi @ Q.T) + np.einsum("kua,kv,uv->ka", Gu, gu, R))
        c[i] += np.einsum("ka,ab,kb->k", mi, Q, mi) + np.einsum("ku,uv,kv->k", gu, R, gu)
        M[i] = np.einsum("ab,kbc->kac", A, Mi) + np.einsum("au,kub->kab", B, Gu)
        m[i] = mi @ A.T + gu @ B.T
        x[i] = xi @ A.T + u @ B.T

    def cost(self, X):
        """J at the states X (NaN outside); DesignError when a path exceeds T_max."""
        J, T, _, status = self.evaluate(X)
        if np.any(status == 2):
            raise DesignError(f"closed-loop cost: a path exceeds T_max = {self.T_max} (corrupted table?)")
        return J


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
        e = np.asarray(e, float)
        return float(np.sum(self.cost.cost(np.array([e[list(b)] for b in self.blocks]))))


def closed_loop_terminal(tc, table, where="kappa2.json"):
    """The ClosedLoopTerminal of a published terminal cost ``tc`` (kind "empc_closed_loop_cost":
    closed_loop {A, B, Q, R, P, Xf_A, Xf_b}, T_max, empc_cost_blocks) on the law table ``table``."""
    try:
        cost = ClosedLoopCost(table, tc["closed_loop"], int(tc["T_max"]))
        return ClosedLoopTerminal(cost, tc["empc_cost_blocks"])
    except (KeyError, TypeError, ValueError) as exc:
        raise DesignError(f"{where}: terminal_cost closed_loop / T_max / empc_cost_blocks missing or "
                          f"malformed ({exc})") from exc
