"""kappa2's terminal cost l_N = c J(e1, e3) + c J(e2, e4) + T(e5) with J the closed-loop cost of the
eMPC law (design/empc/closed_loop.py), certified exactly (READINGS "Issue 11/14 (closed-loop
terminal cost)"). Used where no quadratic P_bar satisfies (5.58) on X_t,1 (READINGS K2.7); online it
needs the law table only, not the value pieces.

Certificate (no sampling; V_i(x) = x'H_i x + f_i'x + c_i the eMPC value on region i, known here):
  1. X_f (LQR maximal output-admissible set, law -K x) lies in the state set, -K X_f in the input set,
     (A - BK) X_f in X_f (one LP per row), and X_f lies in the region of the origin, whose law is
     (-K, 0): kappa = -K x on X_f.
  2. Identity. For x outside X_f, x+ = A x + B kappa(x) continues the same path, so J(x) - J(x+) =
     l(x, kappa(x)) exactly; on X_f, J(x) - J(x+) = x'(Q + K'RK + Res)x with the DARE residual
     Res = P - Q - K'RK - A_K'PA_K (~1e-13, kept). With c = (1 + 1e-6) c_min (value_scale)
         D_out = c blkdiag(Q, R) - (1 + eps/2) blkdiag(Q_s, lam I)           >= 0  (x, u jointly)
         D_in  = c (Q + K'RK + Res) - (1 + eps/2)(Q_s + lam K'K)             >= 0
     (smallest eigenvalues recorded) prove c (J(x) - J(x+)) >= (1 + eps/2)(x'Q_s x + lam |mu|^2),
     i.e. (5.58) at e5 = 0 (READINGS K2.4); the e5 terms T(e5) are K2.5's.
  3. Invariance of X_t,1 under the eMPC law: closed-loop images of every region vertex.
  4. Bounded path, T(x) <= T_max on X_t,1. The shifted sequence gives V(x+) <= V_i(x) - l(x, u_0)
     - x_N'Res x_N (step 1), |x_N'Res x_N| <= eps_R = |Res|_2 max_{X_f} |x|^2 (x_N in X_f). With
     sigma > 0 such that l(x, F_i x + g_i) - sigma V_i(x) >= -delta on every region (exact minimum
     per region, design.geometry.quadratic_min; sigma by bisection), V(x_k) <= (1 - sigma)^k V_max +
     (eps_R + delta) / sigma, V_max = max of V over X_t,1 (at region vertices: each V_i is convex).
     V >= x'Px - delta_V (exact minimum of V_i - x'Px per region; 0 up to rounding: the constrained
     cost is at least the unconstrained one) and {x'Px <= gamma_f} is in X_f for gamma_f =
     min_j b_j^2 / (a_j'P^-1 a_j) over the rows of X_f. So x_k is in X_f once (1 - sigma)^k V_max +
     (eps_R + delta) / sigma + delta_V <= gamma_f: T_max is the smallest such k.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.optimize import linprog

from design.errors import DesignError
from design.geometry.polygons import polygon_vertices
from design.geometry.quadratic_min import min_over_regions, region_vertices

KIND = "empc_closed_loop_cost"
SCALE_MARGIN = 1e-6        # c = (1 + SCALE_MARGIN) c_min: a strictly positive decrease margin
LP_OPTIONS = {"primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10}
SIGMA_BISECTIONS = 30
TOL = 1e-9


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
    AK = prob.A - prob.B @ K
    out = {}
    for name, Y, y in (("state", *prob.state_constraints), ("input", -prob.input_constraints[0] @ K,
                                                            prob.input_constraints[1]),
                       ("invariance", Ht @ AK, ht)):
        worst = np.inf
        for a, bound in zip(Y, y):
            res = linprog(-a, A_ub=Ht, b_ub=ht, bounds=[(None, None)] * len(a), method="highs",
                          options=LP_OPTIONS)
            if res.status != 0:
                raise DesignError(f"kappa2: terminal-set LP failed ({res.message})")
            worst = min(worst, float(bound + res.fun))
        out[name] = worst
    return out


def dare_residual(prob, K):
    AK = prob.A - prob.B @ K
    Res = prob.P - prob.Q - K.T @ prob.R @ K - AK.T @ prob.P @ AK
    return 0.5 * (Res + Res.T)


def terminal_vertices(prob):
    Ht, ht = prob.terminal_set
    if Ht.shape[1] == 2:
        return polygon_vertices(Ht, ht)
    from design.geometry.polyhedra import minimal_polytope
    return minimal_polytope(Ht, ht).vertices


def lqr_law_on_terminal_set(rs, prob, K):
    """kappa = -K x on X_f: X_f's vertices lie in a region whose law is (-K, 0). Returns the law error."""
    V = terminal_vertices(prob)
    best = None
    for i in range(len(rs)):
        if np.all(rs.A[i] @ np.zeros(rs.n) <= rs.b[i] + TOL) and np.all(V @ rs.A[i].T <= rs.b[i] + 1e-9):
            err = float(max(np.abs(rs.F[i] + K).max(), np.abs(rs.g[i]).max()))
            best = err if best is None else min(best, err)
    if best is None or best > 1e-9:
        raise DesignError(f"kappa2: X_f is not inside one region with the LQR law (law error {best})")
    return best


def _quadratic_terms(rs, prob, sigma):
    """l(x, F_i x + g_i) - sigma V_i(x) as (S, s, s0) per region."""
    F, g, Q, R = rs.F, rs.g, prob.Q, prob.R
    S = Q[None] + np.einsum("rmi,mk,rkj->rij", F, R, F) - sigma * rs.H
    s = 2.0 * np.einsum("rmi,mk,rk->ri", F, R, g) - sigma * rs.f
    s0 = np.einsum("rm,mk,rk->r", g, R, g) - sigma * rs.c
    return 0.5 * (S + S.transpose(0, 2, 1)), s, s0


def contraction(rs, prob, Res, geometry=None):
    """sigma, delta, V_max, delta_V, gamma_f, eps_R and T_max of step 4 (module docstring)."""
    X, reg = region_vertices(rs, geometry)
    Vx = np.einsum("ki,kij,kj->k", X, rs.H[reg], X) + np.einsum("ki,ki->k", X, rs.f[reg]) + rs.c[reg]
    if float(np.linalg.eigvalsh(rs.H).min()) < -1e-9 * float(np.abs(rs.H).max()):
        raise DesignError("kappa2: an eMPC value piece is not convex; V_max is not at the vertices")
    V_max = float(Vx.max())
    P, Pi = prob.P, np.linalg.inv(prob.P)
    Ht, ht = prob.terminal_set
    gamma_f = float(np.min(ht ** 2 / np.einsum("ji,ik,jk->j", Ht, Pi, Ht)))
    eps_R = float(np.linalg.norm(Res, 2) * np.max(np.sum(terminal_vertices(prob) ** 2, axis=1)))
    dV, _ = min_over_regions(rs, rs.H - P[None], rs.f, rs.c, geometry)
    delta_V = max(0.0, -float(dV.min()))
    Ux = np.einsum("rmi,ri->rm", rs.F[reg], X) + rs.g[reg]
    lx = np.einsum("ki,ij,kj->k", X, prob.Q, X) + np.einsum("km,mn,kn->k", Ux, prob.R, Ux)
    big = Vx > 1e-6 * V_max
    lo, hi = 0.0, float(min(1.0, np.min(lx[big] / Vx[big])))
    best, sig = None, hi
    for _ in range(SIGMA_BISECTIONS):
        q, _ = min_over_regions(rs, *_quadratic_terms(rs, prob, sig), geometry)
        delta = max(0.0, -float(q.min()))
        if delta <= 1e-12 * V_max:
            lo, best = sig, (sig, delta)
        else:
            hi = sig
        if best is not None and hi - lo <= 1e-4 * hi:
            break
        sig = 0.5 * (lo + hi)
    if best is None:
        raise DesignError("kappa2: no contraction rate sigma > 0 of the eMPC value was found")
    sigma, delta = best
    floor = (eps_R + delta) / sigma + delta_V
    if not floor < gamma_f:
        raise DesignError(f"kappa2: the closed-loop path bound fails (rounding floor {floor} >= gamma_f {gamma_f})")
    T_max = max(1, int(math.ceil(math.log((gamma_f - floor) / V_max) / math.log(1.0 - sigma))))
    return {"sigma": sigma, "delta": delta, "V_max": V_max, "delta_V": delta_V, "gamma_f": gamma_f,
            "eps_R": eps_R, "T_max": T_max,
            "bound": "(1 - sigma)^T_max V_max + (eps_R + delta) / sigma + delta_V <= gamma_f"}


def _invariance(rs, prob, X_A, X_b, geometry):
    X, reg = region_vertices(rs, geometry)
    Acl = prob.A[None] + np.einsum("ij,rjk->rik", prob.B, rs.F)
    Y = np.einsum("kij,kj->ki", Acl[reg], X) + rs.g[reg] @ prob.B.T
    inv = float(np.min((X_b[None] - Y @ X_A.T) / np.maximum(np.abs(X_b), 1e-300)))
    return {"min_relative_slack": inv, "vertices_checked": int(len(X))}


def decrease_matrices(prob, K, Res, Qs, lam, scale, eps):
    """Smallest eigenvalues of D_out and D_in (module docstring, step 2)."""
    n, m = prob.B.shape
    w = 1.0 + 0.5 * eps
    D_out = np.zeros((n + m, n + m))
    D_out[:n, :n] = scale * prob.Q - w * Qs
    D_out[n:, n:] = scale * prob.R - w * lam * np.eye(m)
    D_in = scale * (prob.Q + K.T @ prob.R @ K + Res) - w * (Qs + lam * K.T @ K)
    return (float(np.linalg.eigvalsh(0.5 * (D_out + D_out.T)).min()),
            float(np.linalg.eigvalsh(0.5 * (D_in + D_in.T)).min()))


def certify_closed_loop_cost(prob, K, rs, X_A, X_b, Qs, lam, eps=1e-6, geometry=None):
    """The exact certificate of the module docstring; DesignError when a condition fails."""
    scale, scale_from = value_scale(prob.Q, prob.R, Qs, lam)
    Res = dare_residual(prob, K)
    tsm = terminal_set_margins(prob, K)
    law_err = lqr_law_on_terminal_set(rs, prob, K)
    d_out, d_in = decrease_matrices(prob, K, Res, Qs, lam, scale, eps)
    inv = _invariance(rs, prob, X_A, X_b, geometry)
    path = contraction(rs, prob, Res, geometry)
    out = {"kind": KIND, "scale": scale, "scale_from": scale_from, "scale_margin": SCALE_MARGIN,
           "dare_residual_norm": float(np.linalg.norm(Res, 2)), "terminal_set_margins": tsm,
           "lqr_law_error_on_X_f": law_err,
           "decrease": {"min_eig_outside_X_f": d_out, "min_eig_in_X_f": d_in, "relative_margin": 0.5 * eps,
                        "identity": "J(x) - J(x+) = l(x, kappa(x)) outside X_f, x'(Q + K'RK + Res)x in X_f"},
           "invariance": inv, "path": path, "regions_checked": len(rs)}
    failed = [name for name, v in (("terminal set", min(tsm.values())), ("decrease", min(d_out, d_in)),
                                   ("invariance", inv["min_relative_slack"])) if v < -TOL]
    if failed:
        raise DesignError(f"kappa2: the closed-loop eMPC terminal cost is not certified ({', '.join(failed)}): {out}")
    return out


def closed_loop_terminal_cost(empc, Qs, lam, eps, coef):
    """kappa2.json's published terminal cost of this kind on ``empc`` (a design.kappa2.terminal_cost
    EmpcDesign; e5 terms ``coef`` = (a1..a4) of K2.5) and its exact certificate."""
    prob, a1, a2, a3, a4 = empc.prob, *coef
    formula = ("l_N(e) = e'We + e5_abs |e5| + e5_poly . (e5^2, e5^3, e5^4) + empc_cost_scale * "
               "sum over blocks b of J(e_b), J(x) = sum_{k < T(x)} (x_k'Q x_k + u_k'R u_k) + x_T'P x_T along "
               "x_{k+1} = A x_k + B u_k, u_k = the law table's u0 at x_k, T(x) = first k with Xf_A x_k <= Xf_b")
    vc = certify_closed_loop_cost(prob, empc.lq["lqr_K"], empc.rs, *empc.axis_poly, Qs, lam, eps=eps,
                                  geometry=empc.geo)
    W = np.zeros((5, 5))
    W[4, 4] = a2
    Ht, ht = prob.terminal_set
    tc = {"kind": KIND, "W": W, "e5_abs": a1, "e5_poly": [0.0, a3, a4],
          "empc_cost_scale": vc["scale"], "empc_cost_blocks": empc.blocks, "T_max": vc["path"]["T_max"],
          "closed_loop": {"A": prob.A, "B": prob.B, "Q": prob.Q, "R": prob.R, "P": prob.P,
                          "Xf_A": Ht, "Xf_b": ht},
          "law_table": "empc_partition.json", "formula": formula, "decrease_certified": True,
          "needs_online": "the eMPC law table (point location, u0 = F x + g) and closed_loop: each block's "
                          "path to X_f, at most T_max steps, and its quadratic piece (gradient 2 H x + f, "
                          "Hessian 2 H)",
          "certified": "J(x) - J(x+) = l(x, kappa(x)) (x'Res x on X_f), (5.58) at e5 = 0, T(x) <= T_max and "
                       "invariance of X_t,1, exactly (design/kappa2/closed_loop_cost.py, READINGS "
                       "'Issue 11/14 (closed-loop terminal cost)'); e5 terms as K2.5"}
    return tc, vc
