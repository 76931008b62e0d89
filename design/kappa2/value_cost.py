"""kappa2's terminal cost l_N = c V_eMPC(e1..e4) + T(e5) (READINGS K2.11), certified exactly.

Used when no quadratic P_bar satisfies the decrease (5.58) on X_t,1 (READINGS K2.7). V_eMPC is the
eMPC value function, piecewise quadratic on the critical regions of the partition: V_i(x) =
x'H_i x + f_i'x + c_i on region i ("separable": V(e1, e3) + V(e2, e4) with the one-axis partition).

Certificate, per region i, exact (no sampling):
  1. Terminal set of the eMPC (LQR maximal output-admissible set X_f, law u = -K x): X_f lies in
     the state set, K X_f in the input set, and (A - BK) X_f in X_f; one LP per row
     (`terminal_set_margins`). Then the shifted sequence (u_1, .., u_{N-1}, -K x_N) is feasible at
     x+ = A x + B u_0(x), so by optimality V(x+) <= J_shift(x) and x+ is in X_t,1.
  2. Decrease. On region i the optimal sequence is affine, U = FU_i x + gU_i, so is the predicted
     terminal state x_N = Phi_i x + phi_i, and (with the DARE residual Res = P - Q - K'RK -
     A_K'PA_K, ~1e-13, kept rather than assumed 0)
         V_i(x) - J_shift(x) = x'Q x + u_0'R u_0 + x_N' Res x_N.
     The condition c (V_i(x) - J_shift(x)) - x'Q_s x - lam |u_0|^2 >= (eps/2) (x'Q_s x + lam |u_0|^2)
     is a quadratic in x, minimised exactly over region i (design.geometry.quadratic_min.min_over_regions). With
     step 1 it proves c (V(x) - V(x+)) >= x'Q_s x + lam |mu|^2, i.e. (5.58) at e5 = 0 (READINGS
     K2.4); the e5 terms T(e5) are those of the quadratic design (K2.5).
  3. Invariance of X_t,1 under the eMPC law: the closed-loop image of every region vertex lies in
     X_t,1 (convex), so the image of the region does.
  4. Differentiability (for the NMPC's gradient): across every edge shared by two regions the
     gradients 2 H_i x + f_i of both sides are compared at the edge midpoint (recorded; V is C^1
     where the mpQP is non-degenerate).

Online (design/sim/nmpc.py) the NMPC evaluates V through `EmpcValue`: the region containing a point
and its (H_i, f_i, c_i).
"""
from __future__ import annotations

import numpy as np
from scipy.optimize import linprog

from design.errors import DesignError
from design.geometry.quadratic_min import min_over_regions, region_vertices

SCALE_MARGIN = 1e-6        # c = (1 + SCALE_MARGIN) c_min: a strictly positive decrease margin
LP_OPTIONS = {"primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10}


def value_scale(Q_hat, R_hat, Qs, lam):
    """c_min = max(lambda_max(Q_hat^-1/2 Q_s Q_hat^-1/2), lam / lambda_min(R_hat)): then
    c_min (x'Q_hat x + mu'R_hat mu) >= x'Q_s x + lam |mu|^2; c = (1 + SCALE_MARGIN) c_min."""
    Li = np.linalg.inv(np.linalg.cholesky(np.asarray(Q_hat, float)))
    c_q = float(np.linalg.eigvalsh(Li @ np.asarray(Qs, float) @ Li.T).max())
    c_u = float(lam / np.linalg.eigvalsh(np.asarray(R_hat, float)).min())
    return (1.0 + SCALE_MARGIN) * max(c_q, c_u), {"state": c_q, "input": c_u}


def terminal_set_margins(prob, K):
    """min over X_f of the slack of every row of: state set, input set at -K x, X_f at (A - BK) x
    (one LP per row; all >= 0 proves the LQR invariance the shifted sequence needs)."""
    Ht, ht = prob.terminal_set
    Hx, hx = prob.state_constraints
    Hu, hu = prob.input_constraints
    AK = prob.A - prob.B @ K
    out = {}
    for name, Y, y in (("state", Hx, hx), ("input", -Hu @ K, hu), ("invariance", Ht @ AK, ht)):
        worst = np.inf
        for a, bound in zip(Y, y):
            res = linprog(-a, A_ub=Ht, b_ub=ht, bounds=[(None, None)] * len(a), method="highs",
                          options=LP_OPTIONS)
            if res.status != 0:
                raise DesignError(f"kappa2: terminal-set LP failed ({res.message})")
            worst = min(worst, float(bound + res.fun))
        out[name] = worst
    return out


def terminal_maps(part, prob):
    """Per region (the partition's order) Phi_i (n x n) and phi_i (n,) with x_N = Phi_i x + phi_i:
    the solver's own (`part.terminal`, the same basis_law algebra), else from each active set."""
    if getattr(part, "terminal", None) is not None:
        return part.terminal
    from design.mpqp.kkt import basis_law, prediction_matrices
    qp, N, n = part.qp, prob.N, prob.n
    Sx, Su = prediction_matrices(prob.A, prob.B, N)
    SxN, SuN = Sx[N * n:], Su[N * n:]
    to_qp = {int(r): i for i, r in enumerate(qp.rows)}
    Phi, phi = np.empty((len(part.regions), n, n)), np.empty((len(part.regions), n))
    for k, reg in enumerate(part.regions):
        law = basis_law(qp, tuple(sorted(to_qp[int(a)] for a in reg.active_set)))
        if law is None:
            raise DesignError(f"kappa2: region {k} has a linearly dependent active set")
        Phi[k], phi[k] = SxN + SuN @ law.FU, SuN @ law.gU
    return Phi, phi


def decrease_quadratics(rs, Phi, phi, prob, Res, Qs, lam, scale, eps):
    """q_i(x) = scale (x'Qx + u'Ru + x_N'Res x_N) - (1 + eps/2)(x'Q_s x + lam |u|^2), u = F_i x + g_i."""
    F, g = rs.F, rs.g
    R, Q = prob.R, prob.Q
    w = 1.0 + 0.5 * eps
    S = (scale * (Q[None] + np.einsum("rmi,mk,rkj->rij", F, R, F)
                  + np.einsum("rki,kl,rlj->rij", Phi, Res, Phi))
         - w * (Qs[None] + lam * np.einsum("rmi,rmj->rij", F, F)))
    s = (2.0 * scale * (np.einsum("rmi,mk,rk->ri", F, R, g) + np.einsum("rki,kl,rl->ri", Phi, Res, phi))
         - 2.0 * w * lam * np.einsum("rmi,rm->ri", F, g))
    s0 = (scale * (np.einsum("rm,mk,rk->r", g, R, g) + np.einsum("rk,kl,rl->r", phi, Res, phi))
          - w * lam * np.einsum("rm,rm->r", g, g))
    return 0.5 * (S + S.transpose(0, 2, 1)), s, s0


def gradient_jumps(rs, locator):
    """Largest |grad V_i - grad V_j| at the midpoints of edges shared by regions i != j (2-D)."""
    if rs.n != 2:
        return None
    P0, P1, reg = rs.edges_2d()
    D = P1 - P0
    nrm = np.column_stack([D[:, 1], -D[:, 0]]) / np.maximum(np.linalg.norm(D, axis=1), 1e-300)[:, None]
    mid = 0.5 * (P0 + P1)
    h = 1e-7 * max(1.0, float(np.abs(mid).max()))
    j = locator.locate(mid + h * nrm)
    pair = (j >= 0) & (j != reg)
    i, j, x = reg[pair], j[pair], mid[pair]
    gi = 2.0 * np.einsum("kab,kb->ka", rs.H[i], x) + rs.f[i]
    gj = 2.0 * np.einsum("kab,kb->ka", rs.H[j], x) + rs.f[j]
    jump = np.linalg.norm(gi - gj, axis=1)
    k = int(np.argmax(jump)) if jump.size else None
    return {"shared_edges": int(pair.sum()), "max_gradient_jump": float(jump.max(initial=0.0)),
            "at": None if k is None else x[k].tolist()}


def certify_value_cost(part, prob, K, rs, X_A, X_b, Qs, lam, locator, eps=1e-6, geometry=None):
    """The exact certificate of the module docstring; DesignError when a condition fails."""
    scale, scale_from = value_scale(prob.Q, prob.R, Qs, lam)
    P = prob.P
    AK = prob.A - prob.B @ K
    Res = P - prob.Q - K.T @ prob.R @ K - AK.T @ P @ AK
    Res = 0.5 * (Res + Res.T)
    tsm = terminal_set_margins(prob, K)
    Phi, phi = terminal_maps(part, prob)
    S, s, s0 = decrease_quadratics(rs, Phi, phi, prob, Res, Qs, lam, scale, eps)
    dec, arg = min_over_regions(rs, S, s, s0, geometry)
    X, reg = region_vertices(rs, geometry)
    Acl = prob.A[None] + np.einsum("ij,rjk->rik", prob.B, rs.F)
    Y = np.einsum("kij,kj->ki", Acl[reg], X) + rs.g[reg] @ prob.B.T
    scale_b = np.maximum(np.abs(X_b), 1e-300)
    inv = float(np.min((X_b[None] - Y @ X_A.T) / scale_b))
    k = int(np.argmin(dec))
    out = {"kind": "scaled_empc_value", "scale": scale, "scale_from": scale_from,
           "scale_margin": SCALE_MARGIN, "dare_residual_norm": float(np.linalg.norm(Res, 2)),
           "terminal_set_margins": tsm,
           "decrease": {"min_with_margin": float(dec[k]), "argmin": arg[k].tolist(),
                        "region": k, "relative_margin": 0.5 * eps, "regions_checked": len(rs)},
           "invariance": {"min_relative_slack": inv, "vertices_checked": int(len(X))},
           "differentiability": gradient_jumps(rs, locator)}
    tol = 1e-9
    failed = [name for name, v in (("terminal set", min(tsm.values())), ("decrease", dec[k]),
                                   ("invariance", inv)) if v < -tol]
    if failed:
        raise DesignError(f"kappa2: the scaled eMPC value terminal cost is not certified ({', '.join(failed)}): "
                          f"{out}")
    return out


class EmpcValue:
    """V_eMPC(e1..e4) of an empc_partition.json (its law table's value pieces, design/empc/artifact.py)
    for the NMPC: blocks of coordinates, each evaluated on the table ("separable": (e1, e3) and
    (e2, e4); coupled: (e1..e4)). A "region" here is a value piece of the table (merged pieces,
    READINGS L14.2), as the C runtime's info.region."""

    def __init__(self, partition, where="empc_partition.json"):
        from design.empc.artifact import EmpcPartition, read_empc_partition
        part = partition if isinstance(partition, EmpcPartition) else read_empc_partition(partition, where)
        if not part.has_value:
            raise DesignError(f"{part.where}: law_table.value_pieces: false, but the terminal cost needs the "
                              "eMPC value function (rerun the kappa2 stage)")
        self.blocks, self.table = part.blocks, part.table
        t = self.table
        n = t["nx"]
        iu = np.triu_indices(n)
        H = np.zeros((len(t["piece_c"]), n, n))
        H[:, iu[0], iu[1]] = t["piece_H"]
        H[:, iu[1], iu[0]] = t["piece_H"]
        self.H, self.f, self.c = H, np.asarray(t["piece_f"]), np.asarray(t["piece_c"])
        self.partition = part           # the C NMPC's value term reads its tables (READINGS N9)

    def _piece(self, X):
        from design.empc.laws import table_evaluate
        return table_evaluate(self.table, X)[2]

    def regions(self, e):
        """Value piece per block at e; where a block is outside the feasible set, the piece at the
        last point inside on the segment from 0 (40 bisections; the set is convex and holds 0)."""
        out = []
        for blk in self.blocks:
            x = np.asarray(e, float)[list(blk)]
            i = int(self._piece(x)[0])
            if i < 0:
                t = 0.5 ** np.arange(1, 41)
                lo = 0.0
                for s in t:                    # largest t in [0, 1] (to 2^-40) with t x inside
                    if self._piece((lo + s) * x)[0] >= 0:
                        lo += s
                i = int(self._piece(lo * x)[0])
            out.append(i)
        return tuple(out)

    def quadratics(self, idx):
        """Concatenated (H.ravel(), f, c) of the blocks' pieces: the NMPC's parameter vector."""
        return np.concatenate([np.concatenate([self.H[i].ravel(), self.f[i], [self.c[i]]]) for i in idx])

    def value(self, e):
        """sum over blocks of V at e (NaN outside the feasible set)."""
        total = 0.0
        for blk in self.blocks:
            x = np.asarray(e, float)[list(blk)]
            i = int(self._piece(x)[0])
            if i < 0:
                return float("nan")
            total += float(x @ self.H[i] @ x + self.f[i] @ x + self.c[i])
        return total
