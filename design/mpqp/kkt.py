"""Condensed QP of the eMPC problem (2.18)-(2.20) and the exact KKT algebra of one active set.

Condensation (Sec. 2.4, eq. (2.19)-(2.20)). With U = (u_0, ..., u_{N-1}) and the stacked prediction
X = S_x x + S_u U the cost of (2.18) / (5.42) is

    J(U, x) = U' H U + 2 x' C' U + x' Y x,        H = S_u' Qb S_u + Rb,  C = S_u' Qb S_x,
                                                     Y = S_x' Qb S_x,      Qb = diag(Q, .., Q, P),

(no 1/2 factors: J is exactly the sum of stage costs plus the terminal cost) and all constraints
read G U <= w + E x. Rows with G_i = 0 only restrict the parameter (e.g. the state box on x_0, or
the position box on x_1, which u_0 cannot reach); they are kept apart as `par_A x <= par_b`.
Duplicate rows (same G_i and E_i after scaling, e.g. a state constraint that coincides with an
input constraint, or a terminal row that repeats a state row) are collapsed to the tightest one.

KKT of an active set S (rows of G linearly independent), eq. (2.21)-(2.22) in our scaling: with
mu = lambda / 2 and M = G H^-1 G', T = E + G H^-1 C,

    mu_S(x) = -M_SS^-1 (w_S + T_S x),      U(x) = -H^-1 (C x + G_S' mu_S(x)),
    slack_j(x) = w_j + E_j x - G_j U(x) = w_j + T_j x + M_jS mu_S(x),

and the critical region is {mu_S(x) >= 0, slack_j(x) >= 0 (j not in S), par_A x <= par_b}.

Degeneracy is resolved by lexicographic perturbation (Jones & Morari 2006; Jones, Kerrigan &
Maciejowski 2007): w is replaced by w + (eps^1, eps^2, ...) in the order of the rows. Each region
row is then affine in x plus a known linear form in eps. A row whose x-dependence vanishes
identically (a weakly active constraint with multiplier identically 0, or an implied active
constraint when LICQ fails) is decided by the lexicographic sign of its eps-coefficients: either
it always holds (dropped) or the basis is lexicographically infeasible (no region). This picks
exactly one basis per point of a degenerate critical region, so regions of different bases never
overlap, while the law and cost, being those of the unique primal optimum, are unaffected.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import clarabel
import highspy
import numpy as np
import scipy.sparse as sp

from design.geometry.polyhedra import LP_OPTIONS, ZERO_ROW
from design.mpqp import refine
# the KKT solution of one active set lives in design/mpqp/basis.py; re-exported for the callers
from design.mpqp.basis import (LI_TOL, REFINE_ABOVE, BasisLaw, basis_factor, basis_law,  # noqa: F401
                               factor_solve, m_block)

ROW_ZERO = 1e-10   # |G_i| below this (relative) makes a row a parameter-only constraint
AFFINE_ZERO = 1e-9  # relative size below which a region row's x-dependence counts as zero


@dataclass(frozen=True, eq=False)
class CondensedQP:
    """min_U U'HU + 2x'C'U + x'Yx  s.t.  G U <= w + E x,  par_A x <= par_b.

    `rows[i]` is the index of QP row i in the uncompressed constraint list (per stage k: state rows
    of x_k then input rows of u_k; then terminal rows). Rows of G are scaled to unit norm.
    """

    H: np.ndarray
    C: np.ndarray
    Y: np.ndarray
    G: np.ndarray
    w: np.ndarray
    E: np.ndarray
    rows: np.ndarray
    par_A: np.ndarray
    par_b: np.ndarray
    n_inputs: int
    Hinv: np.ndarray
    M: np.ndarray
    T: np.ndarray
    T_norm: np.ndarray = None    # row norms of T (the magnitudes of region_rows' tolerance tests)
    Tw: np.ndarray = None        # [T | w], the right-hand sides of the multipliers (basis_law)
    GHi: np.ndarray = None       # G H^-1: M_:S mu_S = G H^-1 (G_S' mu_S) without gathering M_:S
    M_norm: np.ndarray = None    # row norms of M (bounds of the magnitudes in region_rows)
    Cz: np.ndarray = None        # [C | 0] (basis_law)
    ld: dict = None              # longdouble copies of H, Cz, G, [E | w] (basis_law's refinement)
    par_norm: np.ndarray = None  # row norms of par_A (region_rows)
    par_index: np.ndarray = None  # arange(len(par_b)) (region_rows)
    slack_base: np.ndarray = None  # |T_j| + |w_j|, the data part of a slack row's magnitude (region_rows)
    unit_col: np.ndarray = None  # column of the single nonzero (+-1) of a unit row of G (an input bound), else -1

    @property
    def n_params(self):
        return self.C.shape[1]


def prediction_matrices(A, B, N):
    """S_x ((N+1)n x n) and S_u ((N+1)n x Nm) with X = S_x x_0 + S_u U, eq. (2.19)."""
    n, m = B.shape
    dt = np.result_type(A, B, float)      # longdouble in condense (design/mpqp/refine.py)
    Sx = np.zeros(((N + 1) * n, n), dtype=dt)
    Su = np.zeros(((N + 1) * n, N * m), dtype=dt)
    Sx[:n] = np.eye(n)
    for k in range(1, N + 1):
        Sx[k * n:(k + 1) * n] = A @ Sx[(k - 1) * n:k * n]
        Su[k * n:(k + 1) * n] = A @ Su[(k - 1) * n:k * n]
        Su[k * n:(k + 1) * n, (k - 1) * m:k * m] = B
    return Sx, Su


def raw_constraints(problem, dt=float):
    """All constraints of (2.18) as G U <= w + E x, in the documented row order (in dtype ``dt``)."""
    n, m, N = problem.n, problem.m, problem.N
    Sx, Su = prediction_matrices(problem.A.astype(dt), problem.B.astype(dt), N)
    Hx, hx = (np.asarray(v, dt) for v in problem.state_constraints)
    Hu, hu = (np.asarray(v, dt) for v in problem.input_constraints)
    Ht, ht = (np.asarray(v, dt) for v in problem.terminal_set)
    G, w, E = [], [], []
    for k in range(N):
        G.append(Hx @ Su[k * n:(k + 1) * n])
        E.append(-Hx @ Sx[k * n:(k + 1) * n])
        w.append(hx)
        Gu = np.zeros((Hu.shape[0], N * m), dtype=dt)
        Gu[:, k * m:(k + 1) * m] = Hu
        G.append(Gu)
        E.append(np.zeros((Hu.shape[0], n), dtype=dt))
        w.append(hu)
    G.append(Ht @ Su[N * n:])
    E.append(-Ht @ Sx[N * n:])
    w.append(ht)
    return np.vstack(G), np.concatenate(w), np.vstack(E)


def condense(problem):
    """Condensed QP with parameter-only rows split off and duplicate rows collapsed.

    Computed in longdouble and rounded (design/mpqp/refine.py): the same bits on every BLAS
    kernel; H^-1 by Newton-Schulz, so M, T and G H^-1 are accurate to double rounding."""
    n, m, N = problem.n, problem.m, problem.N
    LD = refine.LD
    Sx, Su = prediction_matrices(problem.A.astype(LD), problem.B.astype(LD), N)
    Qb = np.kron(np.eye(N + 1), problem.Q).astype(LD)
    Qb[N * n:, N * n:] = problem.P
    H = Su.T @ Qb @ Su + np.kron(np.eye(N), problem.R)
    H = (H + H.T) / 2
    C = Su.T @ Qb @ Sx
    Y = Sx.T @ Qb @ Sx
    G, w, E = raw_constraints(problem, LD)
    scale = np.sqrt(np.einsum("ij,ij->i", G, G) + np.einsum("ij,ij->i", E, E))
    gnorm = np.sqrt(np.einsum("ij,ij->i", G, G))
    is_par = gnorm <= ROW_ZERO * np.maximum(scale, 1.0)
    par_A, par_b = refine.rounded(-E[is_par]), refine.rounded(w[is_par])
    idx = np.flatnonzero(~is_par)
    G, w, E = G[idx] / gnorm[idx, None], w[idx] / gnorm[idx], E[idx] / gnorm[idx, None]
    keep = _tightest_of_duplicates(refine.rounded(G), refine.rounded(E), refine.rounded(w))
    G, w, E, idx = G[keep], w[keep], E[keep], idx[keep]
    H, C, Y, G, w, E = (refine.rounded(v) for v in (H, C, Y, G, w, E))
    Hinv = refine.inverse(H)
    GHi = refine.ld(G) @ Hinv
    T, M = refine.rounded(refine.ld(E) + GHi @ C), refine.rounded(GHi @ G.T)
    Hinv, GHi = refine.rounded(Hinv), refine.rounded(GHi)
    return CondensedQP(H=H, C=C, Y=Y, G=G, w=w, E=E, rows=idx, par_A=par_A, par_b=par_b,
                       n_inputs=m, Hinv=Hinv, M=M, T=T, T_norm=np.linalg.norm(T, axis=1),
                       Tw=np.hstack([T, w[:, None]]), GHi=GHi, M_norm=np.linalg.norm(M, axis=1),
                       Cz=np.hstack([C, np.zeros((C.shape[0], 1))]), ld=_ld_copies(H, C, G, E, w, float(np.abs(Hinv).max())),
                       unit_col=_unit_columns(G), par_norm=np.sqrt(np.einsum("ij,ij->i", par_A, par_A)),
                       par_index=np.arange(len(par_b)),
                       slack_base=np.linalg.norm(T, axis=1) + np.abs(w))


def _unit_columns(G):
    """Per row of G, the column of its one nonzero entry when that entry is +-1 (a unit row: the
    input bounds, most rows of a large active set), else -1 (GRows)."""
    nz = G != 0
    col = nz.argmax(axis=1)
    unit = (nz.sum(axis=1) == 1) & (np.abs(G[np.arange(len(G)), col]) == 1.0)
    return np.where(unit, col, -1)


def _ld_copies(H, C, G, E, w, Hinv_max):
    Cz, Ew = np.hstack([C, np.zeros((C.shape[0], 1))]), np.hstack([E, w[:, None]])
    out = {k: refine.ld(v) for k, v in (("H", H), ("Cz", Cz), ("G", G), ("Ew", Ew))}
    return dict(out, Hinv_max=Hinv_max)


def _tightest_of_duplicates(G, E, w, tol=1e-12):
    """Indices (sorted) of rows to keep: among rows with equal (G_i, E_i) the smallest w_i."""
    key = np.round(np.hstack([G, E]) / tol ** 0.5, 0)
    _, inverse = np.unique(key, axis=0, return_inverse=True)
    best = {}
    for i, grp in enumerate(inverse.ravel()):
        if grp not in best or w[i] < w[best[grp]]:
            best[grp] = i
    return np.array(sorted(best.values()), dtype=int)


def lex_positive(coef, tol=1e-9):
    """Lexicographic sign test of a coefficient vector ordered by row index (first nonzero > 0)."""
    big = np.max(np.abs(coef), initial=0.0)
    nz = np.flatnonzero(np.abs(coef) > tol * big)
    return nz.size > 0 and coef[nz[0]] > 0


def region_rows(qp, law):
    """Inequalities (A, b) of the critical region of `law`, rows scaled to unit norm, with row
    labels; None when the region is (lexicographically) empty.

    Labels: kind 0 = parameter row (index into par_A), 1 = multiplier of QP row, 2 = slack of QP
    row. All slack rows come from one product M_:S [Lmu | lmu]. Rows that do not depend on x are
    resolved here: kept out when satisfied, and when they read 0 <= 0 decided by the
    lexicographic rule (module docstring). Rows are then scaled as by
    design.geometry.polyhedra.normalize_rows (near-zero rows dropped, None if one reads 0 <= b < 0).
    """
    s = np.asarray(law.S, dtype=int)
    n, ns = qp.n_params, s.size
    if ns:
        out = np.ones(qp.G.shape[0], bool)
        out[s] = False
        out = out.nonzero()[0]
        X, mag, base, n_mu = _affine_rows(qp, law, s, out)
    else:
        out, X, mag = np.arange(qp.G.shape[0]), qp.Tw, qp.slack_base
    anorm = np.sqrt(np.einsum("ij,ij->i", X[:, :n], X[:, :n]))
    const = anorm <= AFFINE_ZERO * np.maximum(mag, 1e-300)
    if ns and const[ns:].any():
        _exact_magnitudes(qp, X, anorm, mag, const, s, out, base, n_mu)
    ci = const.nonzero()[0]                # rows a'x <= b read -X_i,:n x <= X_i,n
    if ci.size:
        bc, thr = X[ci, n], AFFINE_ZERO * np.maximum(mag[ci], 1.0)
        if (bc < -thr).any():
            return None
        for i in ci[np.abs(bc) <= thr].tolist():
            if not lex_positive(law.eps_coef(i) if i < ns
                                else _slack_lex_coef(qp.M[out[i - ns], s], law, s, out[i - ns])):
                return None
    keep = (~const).nonzero()[0]
    Xk = X.take(keep, axis=0)
    A = np.concatenate([qp.par_A, -Xk[:, :n]])
    b = np.concatenate([qp.par_b, Xk[:, n]])
    nrm = np.concatenate([qp.par_norm, anorm[keep]])
    ok = nrm > ZERO_ROW * max(1.0, np.abs(b).max(initial=0.0))
    if not ok.all():
        if np.any(b[~ok] < -1e-9):
            return None
        A, b, nrm, keep = A[ok], b[ok], nrm[ok], keep[ok[len(qp.par_b):]]
        par = ok[:len(qp.par_b)].nonzero()[0]
    else:
        par = qp.par_index
    kind = np.concatenate([np.zeros(par.size, int), np.where(keep < ns, 1, 2)])
    index = np.concatenate([par, np.concatenate([s, out]).take(keep)])
    return A / nrm[:, None], b / nrm, kind, index


def _affine_rows(qp, law, s, out):
    """Region rows [x-part | constant] of basis S: the multipliers mu_S, then the slacks of the
    rows `out` (all slack rows in one product M_:S [Lmu | lmu] = G H^-1 (G_S' [Lmu | lmu])), and
    their magnitudes (the scale of the test for a vanishing x-part), with |M_jS| bounded by
    |M_j| in the slack rows. Also returns `base` and the multiplier scale n_mu of the slack
    magnitudes (base + |M_jS| n_mu)."""
    n, ns = qp.n_params, s.size
    GtL = law.GtL if law.GtL is not None else qp.G[s].T @ law.mu
    X = np.concatenate([law.mu, (qp.Tw + qp.GHi @ GtL).take(out, axis=0)])
    sq = np.einsum("ij,ij->j", law.mu, law.mu)
    data = math.sqrt(qp.T_norm[s] @ qp.T_norm[s]) + math.sqrt(qp.w[s] @ qp.w[s])
    n_mu = math.sqrt(sq[:n].sum()) + math.sqrt(sq[n])
    base = qp.slack_base[out]
    mag = np.concatenate([np.full(ns, law.inv_norm * data), base + qp.M_norm[out] * n_mu])
    return X, mag, base, n_mu


def _exact_magnitudes(qp, X, anorm, mag, const, s, out, base, n_mu):
    """Decide the slack rows that the bound |M_jS| <= |M_j| calls constant (`const`, updated in
    place with `mag`) by their exact magnitude base + |M_jS| n_mu, where it matters: a row whose
    x-part vanishes against the lower bound `base` is constant for every magnitude, and when its
    constant also exceeds twice the upper bound's threshold it is satisfied (dropped) whichever
    magnitude is used; only the others need |M_jS| (few rows: the gather M_jS is the costly part)."""
    n, ns = qp.n_params, s.size
    c = const[ns:].nonzero()[0]
    r = ns + c
    sure = (anorm[r] <= AFFINE_ZERO * np.maximum(base[c], 1e-300)) \
        & (X[r, n] > 2.0 * AFFINE_ZERO * np.maximum(mag[r], 1.0))
    c, r = c[~sure], r[~sure]
    if c.size:
        Mc = m_block(qp, out[c], s)
        mag[r] = base[c] + np.sqrt(np.einsum("ij,ij->i", Mc, Mc)) * n_mu
        const[r] = anorm[r] <= AFFINE_ZERO * np.maximum(mag[r], 1e-300)


def _slack_lex_coef(M_js, law, s, j):
    """eps-coefficients of slack_j = eps_j + M_jS mu_S(eps), ordered by row index."""
    coords = np.concatenate([s, [j]])
    vals = np.concatenate([-law.solve(M_js) if s.size else [], [1.0]])
    return vals[np.argsort(coords)]


def value_function(qp, law):
    """u_0 law (F, g) and optimal cost V(x) = x'Hv x + fv'x + cv on the region of `law`."""
    FU, gU = law.FU, law.gU
    FgUl, H, C = refine.ld(np.column_stack([FU, gU])), qp.ld["H"], qp.ld["Cz"][:, :-1]   # kernel-independent
    FUl, gUl = FgUl[:, :-1], FgUl[:, -1]
    # [H FU | H gU] in one np.dot (numpy's longdouble dot is ~2x faster than its matmul; the same
    # sums in the same order, and g'H g = g'(H g) as H is exactly symmetric: bit-identical)
    HFg = np.dot(H, FgUl)
    HF, Hg = HFg[:, :-1], HFg[:, -1]
    Hv = FUl.T @ HF + C.T @ FUl + FUl.T @ C + qp.Y
    fv = 2.0 * (HF.T @ gUl + C.T @ gUl)
    cv = float(np.dot(gUl, Hg))
    m = qp.n_inputs
    return FU[:m], gU[:m], refine.rounded((Hv + Hv.T) / 2), refine.rounded(fv), cv


class PointQP:
    """The condensed QP at a fixed parameter, solved by Clarabel (interior point, warm data).

    Only the right-hand side and the linear term change with x, so one Clarabel instance is
    updated in place. The solution is used only to *identify* the active set; law and cost come
    from `basis_law`.
    """

    def __init__(self, qp, tol=1e-10):
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        settings.presolve_enable = False
        settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = tol
        settings.max_iter = 200
        self.qp = qp
        P = sp.csc_matrix(np.triu(2.0 * qp.H))
        cones = [clarabel.NonnegativeConeT(qp.G.shape[0])]
        self.solver = clarabel.DefaultSolver(P, np.zeros(qp.H.shape[0]), sp.csc_matrix(qp.G),
                                             qp.w.copy(), cones, settings)
        self.solves = 0

    def solve(self, x):
        """(U, z) at parameter x, or None when the QP is infeasible."""
        self.solver.update(q=2.0 * self.qp.C @ x, b=self.qp.w + self.qp.E @ x)
        res = self.solver.solve()
        self.solves += 1
        if str(res.status) not in ("Solved", "AlmostSolved"):
            return None
        return np.array(res.x), np.array(res.z)


class SupportLP:
    """Support function h(a) = max {a'x : G U <= w + E x, par_A x <= par_b} of the feasible
    parameter set, by one LP per direction, cached by direction (rounded to 1e-12).

    A facet {a'x = b} of a critical region lies on the boundary of the feasible set exactly when
    h(a) <= b: the region is inside the feasible set, so the hyperplane then supports it. Facets
    of one edge of the feasible set share their direction, so most tests cost no LP. The LPs differ
    only in the objective: one HiGHS model (highspy, dual simplex) is kept and re-solved from the
    previous optimal basis (about 10x faster than a fresh `linprog`; the optimum is the same to
    ~1e-12, READINGS S2); a solve that does not end optimal is repeated from scratch.
    """

    def __init__(self, qp):
        n, nu = qp.n_params, qp.G.shape[1]
        self.n = n
        A = sp.csr_matrix(np.vstack([np.hstack([-qp.E, qp.G]),
                                     np.hstack([qp.par_A, np.zeros((len(qp.par_b), nu))])]))
        b = np.concatenate([qp.w, qp.par_b])
        h = self.highs = highspy.Highs()
        for name, value in (("output_flag", False), ("threads", 1), ("parallel", "off"),
                            ("solver", "simplex"),
                            ("primal_feasibility_tolerance", LP_OPTIONS["primal_feasibility_tolerance"]),
                            ("dual_feasibility_tolerance", LP_OPTIONS["dual_feasibility_tolerance"])):
            h.setOptionValue(name, value)
        inf = highspy.kHighsInf
        h.addVars(n + nu, np.full(n + nu, -inf), np.full(n + nu, inf))
        h.addRows(len(b), np.full(len(b), -inf), b, A.nnz, A.indptr[:-1].astype(np.int32),
                  A.indices.astype(np.int32), A.data)
        h.changeObjectiveSense(highspy.ObjSense.kMaximize)
        self.cols = np.arange(n, dtype=np.int32)
        self.cache = {}
        self.solves = 0

    def max(self, a):
        key = tuple(np.round(np.asarray(a, float), 12).tolist())
        if key not in self.cache:
            self.cache[key] = self._solve(np.asarray(key))
            self.solves += 1
        return self.cache[key]

    def _solve(self, a):
        h = self.highs
        h.changeColsCost(self.n, self.cols, a)
        h.run()
        status = h.getModelStatus()
        if status != highspy.HighsModelStatus.kOptimal:     # cold restart before judging
            h.clearSolver()
            h.run()
            status = h.getModelStatus()
        if status == highspy.HighsModelStatus.kInfeasible:
            raise ValueError("the mpQP has an empty feasible set")
        if status != highspy.HighsModelStatus.kOptimal:
            return np.inf
        return float(h.getInfo().objective_function_value)
