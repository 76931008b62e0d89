"""Terminal cost of kappa2 (eq. 5.48, READINGS K2.4-K2.6): the quadratic x'P_bar x on e1..e4 and
the e5 terms, with exact per-region certificates.

Quadratic part. On critical region i of the eMPC partition the law is mu = F_i x + g_i and the
eMPC value V_i(x) = x'H_i x + f_i'x + c_i. P_bar is chosen (smallest trace, an LP) such that on every
region i, for all x in it:

  (bound)     x'P_bar x - V_i(x)                                             >= 0   (5.48's l_eMPC)
  (decrease)  x'P_bar x - y'P_bar y - x'Q_s x - lam |mu|^2                   >= 0,  y = A x + B mu

where Q_s is the e1..e4 block of kappa2's Q_e and lam = lambda_max of the (u1, u2) block of
M^-T Q_u M^-1, so that F'Q_u F >= ... bounds the mu part of the MPC's own stage cost (READINGS
K2.4). Both are quadratics in x whose coefficients are linear in P_bar. They are imposed at finitely many points (cutting planes, HiGHS) and then verified EXACTLY on every
region by minimising the (possibly indefinite) quadratic over the region polytope
(design/geometry/quadratic_min.py): a proof up to floating-point rounding, not sampling. Points
where a check fails become new cuts; the loop ends when every region satisfies q >= eps/2 * ref
(ref = V_i or the stage cost), i.e. with a strictly positive margin.

e5 part (READINGS K2.5): with the per-step gain, e5[k] = (1 - k_w)^k e5[0], u3 = -k_w e5 / delta,
f(e5) = (2 omega0 + e5) e5 r, and the e5-dependent part h(e5) of the MPC stage cost along the
terminal controller is bounded by a polynomial in |e5|; T(e5) = sum_k h_bar(lam^k e5) in closed
form satisfies T(e5) - T((1-k_w) e5) = h_bar(e5) exactly.
"""
from __future__ import annotations

import numpy as np
from scipy.optimize import linprog

from design.errors import DesignError
from design.geometry.quadratic_min import min_over_regions, qval, region_geometry, region_vertices


class NoQuadratic(DesignError):
    """The cutting-plane LP is infeasible: no P_bar meets the conditions at the cut points (which are
    points of X_t,1, so none meets them on X_t,1 either)."""


CONV_TOL = 1e-7      # relative violation of q >= eps ref accepted at the end of the cutting planes
LP_OPTIONS = {"primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10}
LP_ACCURACY = CONV_TOL   # largest relative violation of an equilibrated cut row accepted from the P_bar LP


# --------------------------------------------------------------------------------------------
# quadratics q(x) = x'S x + s'x + s0 per region, linear in P_bar
# --------------------------------------------------------------------------------------------
def bound_quadratics(P, rs):
    """q = x'P x - V_i(x)."""
    S = P[None] - rs.H
    return S, -rs.f, -rs.c


def decrease_quadratics(P, rs, A, B, Qs, lam):
    """q = x'Px - y'Py - x'Qs x - lam |mu|^2 with mu = F x + g, y = (A + B F) x + B g."""
    F, g = rs.F, rs.g
    Acl = A[None] + np.einsum("ij,rjk->rik", B, F)           # (R, n, n)
    d = np.einsum("ij,rj->ri", B, g)                          # (R, n)
    S = P[None] - np.einsum("rji,jk,rkl->ril", Acl, P, Acl) - Qs[None] - lam * np.einsum("rji,rjk->rik", F, F)
    s = -2.0 * np.einsum("rji,jk,rk->ri", Acl, P, d) - 2.0 * lam * np.einsum("rji,rj->ri", F, g)
    s0 = -np.einsum("ri,ij,rj->r", d, P, d) - lam * np.einsum("ri,ri->r", g, g)
    return S, s, s0


def bound_reference(rs):
    """ref for the bound margin: V_i(x) as a quadratic."""
    return rs.H, rs.f, rs.c


def decrease_reference(rs, Qs, lam):
    """ref for the decrease margin: the stage cost x'Qs x + lam |mu|^2."""
    F, g = rs.F, rs.g
    S = Qs[None] + lam * np.einsum("rji,rjk->rik", F, F)
    s = 2.0 * lam * np.einsum("rji,rj->ri", F, g)
    s0 = lam * np.einsum("ri,ri->r", g, g)
    return S, s, s0


# --------------------------------------------------------------------------------------------
# P_bar by cutting planes
# --------------------------------------------------------------------------------------------
def _vech_index(n):
    return [(i, j) for i in range(n) for j in range(i, n)]


def _sym_from(p, n):
    P = np.zeros((n, n))
    for v, (i, j) in zip(p, _vech_index(n)):
        P[i, j] = P[j, i] = v
    return P


def _gram_coef(X):
    """Rows: coefficients of <P, x x'> in vech(P)."""
    n = X.shape[1]
    return np.column_stack([X[:, i] * X[:, j] * (1.0 if i == j else 2.0) for i, j in _vech_index(n)])


def _highs(cost, A_ub, b_ub, method):
    return linprog(cost, A_ub=A_ub, b_ub=b_ub, bounds=[(None, None)] * len(cost), method=method,
                   options=LP_OPTIONS)


def cut_lp(cost, G, h, conditions=("bound", "decrease")):
    """min cost'p subject to the cut rows G p >= h (HiGHS), checked (READINGS K2.13).

    As always first: rows with max|G| > 1 scaled to max 1, dual simplex at the 1e-10 tolerances.
    HiGHS can stop on that LP with status 4, "HiGHS Status 0: Not Set" (a numerical breakdown, not
    an answer), or meet rows of small max|G| only to the absolute tolerance: cut points near the
    origin of a random layout give rows of max|G| ~ 1e-4 with entries down to 1e-38 beside rows of
    order 1 (and HiGHS drops every |a| <= 1e-9). An answer counts when it violates no row, divided
    by its max|G| (equilibrated: the same feasible set), by more than LP_ACCURACY relative to
    max(1, |h_i| / max|G_i|); otherwise the equilibrated LP is solved by dual simplex, then by
    interior point. Infeasible (status 2) raises NoQuadratic; no answer that counts, DesignError."""
    rmax = np.abs(G).max(axis=1)
    eq = np.where(rmax > 0.0, rmax, 1.0)
    Ge, he = G / eq[:, None], h / eq
    sc = np.maximum(1.0, rmax)
    tried = []
    for label, A_ub, b_ub, method in (("dual simplex, rows scaled to max|G| <= 1", -G / sc[:, None], -h / sc, "highs"),
                                      ("dual simplex, rows equilibrated", -Ge, -he, "highs-ds"),
                                      ("interior point, rows equilibrated", -Ge, -he, "highs-ipm")):
        res = _highs(cost, A_ub, b_ub, method)
        if res.status == 2:
            raise NoQuadratic(f"P_bar LP infeasible at {len(h)} cuts: no quadratic terminal cost meets the "
                              f"per-region conditions {', '.join(conditions)}")
        if res.status == 0:
            viol = float(np.max((he - Ge @ res.x) / np.maximum(1.0, np.abs(he))))
            if viol <= LP_ACCURACY:
                return res
            tried.append(f"{label}: a cut violated by {viol:.3g} relative > {LP_ACCURACY:g} (inaccurate)")
        else:
            tried.append(f"{label}: {res.message}")
    raise DesignError(f"P_bar LP ({len(h)} cuts, {len(cost)} unknowns) not solved: " + "; ".join(tried))


def design_P_bar(rs, A, B, Qs, lam, eps=1e-6, conditions=("bound", "decrease"), max_iter=200,
                 geometry=None, progress=None):
    """Smallest-trace P_bar meeting the per-region conditions, certified exactly on every region.

    Returns dict(P_bar, iterations, cuts, min_margin per condition, binding, ...)."""
    A, B, Qs = (np.atleast_2d(np.asarray(M, float)) for M in (A, B, Qs))
    n = rs.n
    if n != 2 and geometry is None:
        geometry = region_geometry(rs)
    idx = _vech_index(n)
    cost = np.array([1.0 if i == j else 0.0 for i, j in idx])
    X0, R0 = region_vertices(rs, geometry)
    cut_X, cut_R = {c: [X0] for c in conditions}, {c: [R0] for c in conditions}
    refs = {"bound": bound_reference(rs), "decrease": decrease_reference(rs, Qs, lam)}

    def rows_for(cond, X, R):
        mu = np.einsum("kij,kj->ki", rs.F[R], X) + rs.g[R]
        refv = qval(refs[cond][0][R], refs[cond][1][R], refs[cond][2][R], X)
        if cond == "bound":
            Vx = qval(rs.H[R], rs.f[R], rs.c[R], X)
            return _gram_coef(X), Vx + eps * refv
        Y = X @ A.T + mu @ B.T
        stage = np.einsum("ki,ij,kj->k", X, Qs, X) + lam * np.einsum("ki,ki->k", mu, mu)
        return _gram_coef(X) - _gram_coef(Y), stage + eps * refv

    # P_bar must be positive semidefinite (it bounds V >= 0 near the origin); p_ii >= 0 keeps the
    # LP bounded (trace >= 0) and eigenvector cuts <P, v v'> >= 0 are added while P is indefinite.
    psd_cuts = [np.eye(n)]
    history = []
    for it in range(max_iter):
        G, h = [_gram_coef(np.vstack(psd_cuts))], [np.zeros(sum(len(v) for v in psd_cuts))]
        for cond in conditions:
            Gc, hc = rows_for(cond, np.vstack(cut_X[cond]), np.concatenate(cut_R[cond]))
            G.append(Gc)
            h.append(hc)
        G, h = np.vstack(G), np.concatenate(h)
        res = cut_lp(cost, G, h, conditions)
        P = _sym_from(res.x, n)
        worst, new = {}, 0
        w, V = np.linalg.eigh(P)
        if w[0] < 0:
            psd_cuts.append(V[:, :1].T)
            new += 1
        for cond in conditions:
            S, s, s0 = (bound_quadratics(P, rs) if cond == "bound"
                        else decrease_quadratics(P, rs, A, B, Qs, lam))
            rS, rsv, r0 = refs[cond]
            # exact min over every region of q - eps ref (the LP's own target); a region with a
            # violation beyond CONV_TOL (relative to ref at the minimiser) gets its minimiser as a cut.
            # At convergence q >= eps (1 - CONV_TOL/eps) ref > eps/2 ref, certified below.
            val, arg = min_over_regions(rs, S - eps * rS, s - eps * rsv, s0 - eps * r0, geometry)
            refv = qval(rS, rsv, r0, arg)
            rel = val / np.maximum(refv, 1e-300)
            bad = np.flatnonzero((val < 0.0) & (rel < -CONV_TOL))
            worst[cond] = float(rel.min())
            if bad.size:
                cut_X[cond].append(arg[bad])
                cut_R[cond].append(bad)
                new += bad.size
        history.append({"trace": float(np.trace(P)), "new_cuts": new, **{f"min_{k}": v for k, v in worst.items()}})
        if progress is not None:
            progress(it, history[-1])
        if new == 0:
            break
    else:
        raise DesignError(f"P_bar: cutting planes did not converge in {max_iter} iterations")
    cert = certify_P_bar(P, rs, A, B, Qs, lam, conditions, geometry, eps)
    if any(v["min"] < 0 or v["min_with_margin"] < 0 for v in cert.values()):
        raise DesignError(f"P_bar certificate failed: {cert}")
    # which conditions bind at the LP optimum (a cut with zero slack)
    binding = {}
    for cond in conditions:
        Gc, hc = rows_for(cond, np.vstack(cut_X[cond]), np.concatenate(cut_R[cond]))
        slack = (Gc @ res.x - hc) / np.maximum(1.0, np.abs(hc))
        binding[cond] = bool(slack.min() <= 1e-7)
    ncuts = {c: int(sum(len(x) for x in cut_X[c])) for c in conditions}
    return {"P_bar": P, "iterations": it + 1, "cuts": ncuts, "eps": eps, "certificate": cert,
            "binding": binding, "history": history, "eigenvalues": np.linalg.eigvalsh(P).tolist()}


def certify_P_bar(P, rs, A, B, Qs, lam, conditions=("bound", "decrease"), geometry=None, eps=1e-6):
    """Exact per-region minima, over every region, of each condition q_i (>= 0 proves it; it is 0 at
    the origin) and of q_i - (eps/2) ref_i (>= 0 proves the relative margin eps/2)."""
    A, B, Qs = (np.atleast_2d(np.asarray(M, float)) for M in (A, B, Qs))
    refs = {"bound": bound_reference(rs), "decrease": decrease_reference(rs, Qs, lam)}
    out = {}
    for cond in conditions:
        S, s, s0 = (bound_quadratics(P, rs) if cond == "bound" else decrease_quadratics(P, rs, A, B, Qs, lam))
        val, arg = min_over_regions(rs, S, s, s0, geometry)
        rS, rsv, r0 = refs[cond]
        valm, argm = min_over_regions(rs, S - 0.5 * eps * rS, s - 0.5 * eps * rsv, s0 - 0.5 * eps * r0,
                                      geometry)
        i, j = int(np.argmin(val)), int(np.argmin(valm))
        out[cond] = {"min": float(val[i]), "argmin": arg[i].tolist(),
                     "min_with_margin": float(valm[j]), "relative_margin": 0.5 * eps,
                     "argmin_with_margin": argm[j].tolist(), "regions_checked": len(rs)}
    return out


def lyapunov_margin_bound(rs, A, B, Qs, lam, geometry=None):
    """theta* = max over P >= 0 with trace 1 of the smallest relative decrease
    (x'Px - y'Py) / (x'Q_s x + lam |mu|^2) over all region vertices (an LP).

    An upper bound of what any quadratic can achieve on the whole partition: theta* <= 0 proves that
    no quadratic function decreases strictly along the eMPC closed loop on X_t,1, so the decrease
    condition cannot be met by any scaling of any P_bar."""
    A, B, Qs = (np.atleast_2d(np.asarray(M, float)) for M in (A, B, Qs))
    if rs.n != 2 and geometry is None:
        geometry = region_geometry(rs)
    X, R = region_vertices(rs, geometry)
    mu = np.einsum("kij,kj->ki", rs.F[R], X) + rs.g[R]
    Y = X @ A.T + mu @ B.T
    G = _gram_coef(X) - _gram_coef(Y)
    st = np.einsum("ki,ij,kj->k", X, Qs, X) + lam * np.einsum("ki,ki->k", mu, mu)
    keep = st > 1e-12 * st.max()
    G, st = G[keep] / st[keep, None], st[keep]
    n = rs.n
    idx = _vech_index(n)
    nv = len(idx)
    c = np.zeros(nv + 1)
    c[-1] = -1.0
    A_ub = np.hstack([-G, np.ones((len(G), 1))])
    diag = np.array([1.0 if i == j else 0.0 for i, j in idx] + [0.0])
    bounds = [(0, None) if i == j else (None, None) for i, j in idx] + [(None, None)]
    res = linprog(c, A_ub=A_ub, b_ub=np.zeros(len(G)), A_eq=diag[None], b_eq=[1.0], bounds=bounds,
                  method="highs", options=LP_OPTIONS)
    if res.status != 0:
        raise DesignError(f"Lyapunov margin LP: {res.message}")
    return float(-res.fun), _sym_from(res.x[:nv], n)


# --------------------------------------------------------------------------------------------
# e5 terms of (5.48)
# --------------------------------------------------------------------------------------------
def q_tilde(M, Q_u):
    """M^-T Q_u M^-1: F'Q_u F = u'Q~u for u = M F (u_check space)."""
    Mi = np.linalg.inv(np.asarray(M, float))
    return Mi.T @ np.asarray(Q_u, float) @ Mi


def e5_terms(Qt, q_e5, omega0, radius, delta, k_w, mu_max):
    """Coefficients of T(e5) = a1|e5| + a2 e5^2 + a3 e5^3 + a4 e5^4 (READINGS K2.5).

    Terminal controller in u_check space: u = v + w, v = R^-1 (mu, 0) (|v| = |mu| <= mu_max),
    w = (0, f(e5), -kappa e5), kappa = k_w / delta. Stage cost in u: u'Q~u = v'Q~v + 2 v'Q~w + w'Q~w.
      w'Q~w   = Q~22 f^2 + 2 Q~23 f w3 + Q~33 w3^2      exactly (w1 = 0)
      2v'Q~w <= 2 mu_max |(Q~w)[0:2]| <= 2 mu_max (c0 |e5| + c1 e5^2)
    with (Q~w)[0:2] = e5 (Q~[0:2,1] (2 omega0 + e5) r - kappa Q~[0:2,2]), c0 = |2 omega0 r Q~[0:2,1]
    - kappa Q~[0:2,2]|, c1 = r |Q~[0:2,1]| (triangle inequality), and
      f^2 = (2 omega0 r)^2 e5^2 + 4 omega0 r^2 e5^3 + r^2 e5^4  (thesis-readings: corrected e5^3 term).
    h_bar(e5) = p1|e5| + p2 e5^2 + p3 e5^3 + p4 e5^4 >= q_e5 e5^2 + w'Q~w + 2 v'Q~w, and with
    lam = 1 - k_w, T(e5) = sum_k h_bar(lam^k e5) = sum_j p_j e5^j / (1 - lam^j) (|e5| for j = 1).
    """
    Qt = np.asarray(Qt, float)
    r, kap = float(radius), float(k_w) / float(delta)
    c0 = float(np.linalg.norm(2.0 * omega0 * r * Qt[:2, 1] - kap * Qt[:2, 2]))
    c1 = float(r * np.linalg.norm(Qt[:2, 1]))
    p1 = 2.0 * mu_max * c0
    p2 = (q_e5 + Qt[1, 1] * (2.0 * omega0 * r) ** 2 - 2.0 * Qt[1, 2] * kap * 2.0 * omega0 * r
          + Qt[2, 2] * kap ** 2 + 2.0 * mu_max * c1)
    p3 = Qt[1, 1] * 4.0 * omega0 * r ** 2 - 2.0 * Qt[1, 2] * kap * r
    p4 = Qt[1, 1] * r ** 2
    lam = 1.0 - float(k_w)
    h = [p1, p2, p3, p4]
    a = [hj / (1.0 - lam ** j) for j, hj in enumerate(h, start=1)]
    return {"h_bar": [float(v) for v in h], "coefficients": [float(v) for v in a], "c0": c0, "c1": c1,
            "mu_max": float(mu_max), "lambda": lam}

