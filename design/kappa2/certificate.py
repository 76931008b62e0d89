"""Sampled certificate of kappa2's terminal ingredients (READINGS K2.8), vectorised.

On >= 100 000 states of X_term = X_t,1 x X_t,2 x [0, 2 pi) the terminal controller (5.43)

    F = M^-1 R(alpha)^-1 (mu + R(alpha) f(e5) + (0, 0, -k_w e5 / delta))       (READINGS K2.2)

with mu the eMPC law (point location in the partition; "separable": per axis) is applied on the
Euler model (5.10) and must give
  input        F in U                               min_i (b_i - a_i F) / b_i
  invariance   e+ in X_term                         min of the relative slacks of X_t,1 and |e5| <= e5_max
  decrease     (5.58) with kappa2's Q_e, Q_u        (l_N(e) - l_N(e+) - e'Q_e e - F'Q_u F) / stage
               (l_N the published terminal cost: quadratic, or the closed-loop eMPC cost)
  bound        x'P_bar x >= l_eMPC(x) = V(x)        (x'P_bar x - V(x)) / V(x)   (quadratic cost only)
  located      the partition covers the sample      0 (found) or -1
Margins below -CERT_TOL are violations. The terminal cost and set are taken in the generic form of
design/terminal.py (so a tampered W, e5 term or e5_max is what gets checked); the vectorised model,
law and cost are spot-checked against orbit_model.euler_step and terminal.terminal_cost.
Sampling is evidence, not proof (the per-region conditions on P_bar are proved in kappa2_cost).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from design.terminal import certificate as cert
from design.terminal import ingredients
from design.errors import DesignError
from design.geometry.polygons import polygon_vertices
from design.orbit.orbit_model import euler_step, f_e5

CLOSED_LOOP_KIND = "empc_closed_loop_cost"

CERT_TOL = 1e-9
DEFAULT_SAMPLES = 100_000
DEFAULT_SEED = 20240406
SPECIAL_ALPHAS = 16
MARGIN_SCALES = {"input": "min_i (b_i - a_i F) / b_i",
                 "invariance": "min relative slack of X_t,1 rows and of |e5| <= e5_max at e+",
                 "decrease": "(l_N(e) - l_N(e+) - stage) / stage, stage = e'Q_e e + F'Q_u F",
                 "bound": "(x'P_bar x - V_eMPC(x)) / V_eMPC(x), x = (e1..e4)",
                 "located": "0 if the eMPC partition contains the sample, -1 otherwise",
                 "decrease_alternative": "(5.58) with l_N = scale V_eMPC(e1..e4) + T(e5), relative to stage",
                 "closed_loop_identity": "-|J(x) - J(x+) - l(x, mu)| / max(J(x), 1e-300) per axis block (J the "
                                         "closed-loop eMPC cost; on X_f the difference is x'Res x)",
                 "path_length": "(T_max - max(T(x), T(x+))) / T_max per axis block (-1 outside)"}


# --------------------------------------------------------------------------------------------
# point location (vectorised): uniform grid over the first two coordinates
# --------------------------------------------------------------------------------------------
class Locator:
    """Vectorised point location in a partition (regions {A_i x <= b_i}, any dimension >= 2).

    A uniform grid over the first two coordinates lists, per cell, the regions whose bounding box
    meets it (CSR arrays); the points are tested against their cell's candidates one rank at a time
    (only the points not yet located). A point belongs to the first candidate containing it within
    `tol`; any region containing x gives the same law and value (both are continuous)."""

    def __init__(self, rs, grid=None, geometry=None):
        self.rs = rs
        n = rs.n
        R = len(rs)
        rows = max(len(b) for b in rs.b)
        Ap = np.zeros((R, rows, n))
        bp = np.ones((R, rows))
        lo, hi = np.empty((R, n)), np.empty((R, n))
        P0 = P1 = reg = None
        if n == 2:
            P0, P1, reg = rs.edges_2d()
            pts, rr = np.vstack([P0, P1]), np.concatenate([reg, reg])
            lo[:] = np.inf
            hi[:] = -np.inf
            np.minimum.at(lo, rr, pts)
            np.maximum.at(hi, rr, pts)
        for i, (A, b) in enumerate(zip(rs.A, rs.b)):
            Ap[i, :len(b)], bp[i, :len(b)] = A, b
            if n != 2:
                if geometry is not None:
                    lo[i], hi[i] = geometry[i].vertices.min(axis=0), geometry[i].vertices.max(axis=0)
                else:
                    lo[i], hi[i] = _bbox(A, b)
        self.Ap, self.bp = Ap, bp
        self.lo0, self.hi0 = lo.min(axis=0)[:2], hi.max(axis=0)[:2]
        grid = grid or int(min(1024, max(16, 4 * np.sqrt(R))))
        self.grid = grid
        self.cell = np.maximum(self.hi0 - self.lo0, 1e-12) / grid
        c_lo = np.clip(np.floor((lo[:, :2] - self.lo0) / self.cell).astype(int), 0, grid - 1)
        c_hi = np.clip(np.floor((hi[:, :2] - self.lo0) / self.cell).astype(int), 0, grid - 1)
        nx, ny = c_hi[:, 0] - c_lo[:, 0] + 1, c_hi[:, 1] - c_lo[:, 1] + 1
        cnt = nx * ny
        region = np.repeat(np.arange(R), cnt)
        k = np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt)
        cx = c_lo[region, 0] + k // ny[region]
        cy = c_lo[region, 1] + k % ny[region]
        cell = cx * grid + cy
        order = np.lexsort((region, cell))
        self.cell_regions = region[order]
        counts = np.bincount(cell, minlength=grid * grid)
        self.cell_start = np.concatenate([[0], np.cumsum(counts)[:-1]])
        self.cell_count = counts

    def locate(self, X, tol=1e-9):
        X = np.atleast_2d(np.asarray(X, float))
        out = -np.ones(len(X), dtype=int)
        cidx = np.clip(np.floor((X[:, :2] - self.lo0) / self.cell).astype(int), 0, self.grid - 1)
        cell = cidx[:, 0] * self.grid + cidx[:, 1]
        start, count = self.cell_start[cell], self.cell_count[cell]
        inside = np.all((X[:, :2] >= self.lo0 - tol) & (X[:, :2] <= self.hi0 + tol), axis=1)
        todo = np.flatnonzero(inside & (count > 0))
        j = 0
        while todo.size:
            cand = self.cell_regions[start[todo] + j]
            viol = np.einsum("prn,pn->pr", self.Ap[cand], X[todo]) - self.bp[cand]
            hit = viol.max(axis=1) <= tol
            out[todo[hit]] = cand[hit]
            j += 1
            todo = todo[~hit & (count[todo] > j)]
        return out

    def law(self, X, idx):
        """u0 = F_i x + g_i for located points (idx >= 0); NaN where idx < 0."""
        rs = self.rs
        ii = np.where(idx >= 0, idx, 0)
        U = np.einsum("pmn,pn->pm", rs.F[ii], X) + rs.g[ii]
        U[idx < 0] = np.nan
        return U

    def value(self, X, idx):
        rs = self.rs
        ii = np.where(idx >= 0, idx, 0)
        V = np.einsum("pi,pij,pj->p", X, rs.H[ii], X) + np.einsum("pi,pi->p", rs.f[ii], X) + rs.c[ii]
        V[idx < 0] = np.nan
        return V


def _bbox(A, b):
    from scipy.optimize import linprog
    n = A.shape[1]
    lo, hi = np.empty(n), np.empty(n)
    if n == 2:
        V = polygon_vertices(A, b)
        return V.min(axis=0), V.max(axis=0)
    for i in range(n):
        e = np.zeros(n)
        e[i] = 1.0
        lo[i] = linprog(e, A_ub=A, b_ub=b, bounds=[(None, None)] * n, method="highs").fun
        hi[i] = -linprog(-e, A_ub=A, b_ub=b, bounds=[(None, None)] * n, method="highs").fun
    return lo, hi


# --------------------------------------------------------------------------------------------
# sampling X_term
# --------------------------------------------------------------------------------------------
def sample_polytope(A, b, n, rng, lo=None, hi=None):
    """n points uniform in {A x <= b} by rejection from the bounding box."""
    A, b = np.asarray(A, float), np.asarray(b, float)
    if lo is None:
        lo, hi = _bbox(A, b)
    out, have = [], 0
    while have < n:
        X = cert.sample_box(lo, hi, max(2 * (n - have), 1000), rng)
        X = X[np.all(X @ A.T <= b, axis=1)]
        out.append(X)
        have += len(X)
    return np.vstack(out)[:n]


def sample_polygon_boundary(V, n, rng):
    """n points uniform on the boundary of the polygon with (ordered) vertices V."""
    W = np.roll(V, -1, axis=0)
    L = np.linalg.norm(W - V, axis=1)
    k = rng.choice(len(V), size=n, p=L / L.sum())
    t = rng.random(n)
    return V[k] + t[:, None] * (W[k] - V[k])


def sample_terminal_set(ts, axes, axis_poly, n, rng):
    """(n + specials, 6) states of X_term with alpha: 60% uniform, 20% with X_t,1 boundary points,
    20% with e5 = +-e5_max; plus every vertex of X_t,1 (separable: per axis, the other axis at a
    random point) with e5 in {-e5_max, 0, e5_max}, each at SPECIAL_ALPHAS orientations."""
    e5m = float(ts["e5_max"])
    n_u, n_b = int(0.6 * n), int(0.2 * n)
    n_e = n - n_u - n_b
    if axes == "separable":
        Aa, ba = axis_poly
        V = polygon_vertices(Aa, ba)
        lo, hi = V.min(axis=0), V.max(axis=0)
        ax1 = sample_polytope(Aa, ba, n, rng, lo, hi)
        ax2 = sample_polytope(Aa, ba, n, rng, lo, hi)
        bnd = sample_polygon_boundary(V, n_b, rng)
        which = rng.random(n_b)
        ax1[n_u:n_u + n_b][which < 2 / 3] = bnd[which < 2 / 3]
        ax2[n_u:n_u + n_b][which >= 1 / 3] = sample_polygon_boundary(V, n_b, rng)[which >= 1 / 3]
        X = np.column_stack([ax1[:, 0], ax2[:, 0], ax1[:, 1], ax2[:, 1]])
        sv = []
        other = sample_polytope(Aa, ba, 2 * len(V), rng, lo, hi)
        for k, v in enumerate(V):
            sv.append([v[0], other[k, 0], v[1], other[k, 1]])
            sv.append([other[len(V) + k, 0], v[0], other[len(V) + k, 1], v[1]])
        special = np.array(sv)
    else:
        A4, b4 = np.asarray(ts["A"], float), np.asarray(ts["b"], float)
        X = sample_polytope(A4, b4, n, rng)
        from design.geometry.polyhedra import minimal_polytope
        special = minimal_polytope(A4, b4, radius_tol=0.0).vertices
        # boundary: push uniform samples radially (from the origin) onto the boundary
        Y = X[n_u:n_u + n_b]
        with np.errstate(divide="ignore"):
            t = np.min(np.where(Y @ A4.T > 0, b4 / (Y @ A4.T), np.inf), axis=1)
        X[n_u:n_u + n_b] = Y * t[:, None]
    e5 = rng.uniform(-e5m, e5m, n)
    e5[n_u + n_b:] = e5m * rng.choice([-1.0, 1.0], n_e)
    alpha = cert.sample_alpha(n, rng)
    S = np.column_stack([X, e5, alpha])
    sp = np.repeat(special, 3 * SPECIAL_ALPHAS, axis=0)
    sp_e5 = np.tile(np.repeat([-e5m, 0.0, e5m], SPECIAL_ALPHAS), len(special))
    sp_a = np.tile(cert.alpha_grid(SPECIAL_ALPHAS), 3 * len(special))
    return np.vstack([S, np.column_stack([sp, sp_e5, sp_a])])


# --------------------------------------------------------------------------------------------
# model, law and cost, vectorised
# --------------------------------------------------------------------------------------------
def terminal_control_batch(E, mu, M, omega0, radius, delta, k_w):
    """F of (5.43) for states E (p, 6) and eMPC inputs mu (p, 2)."""
    a = E[:, 5]
    c, s = np.cos(a), np.sin(a)
    e5 = E[:, 4]
    uc = np.column_stack([c * mu[:, 0] + s * mu[:, 1], -s * mu[:, 0] + c * mu[:, 1],
                          np.zeros(len(E))])                       # R^-1 (mu, 0)
    uc[:, 1] += f_e5(e5, omega0, radius)
    uc[:, 2] += -k_w * e5 / delta
    return uc @ np.linalg.inv(M).T


def euler_step_batch(E, F, omega0, radius, M, delta):
    """Phi of (5.10) for many states (same algebra as orbit_model.euler_step)."""
    a = E[:, 5]
    c, s = np.cos(a), np.sin(a)
    v = F @ np.asarray(M, float).T
    u1, u2 = c * v[:, 0] - s * v[:, 1], s * v[:, 0] + c * v[:, 1]
    f = f_e5(E[:, 4], omega0, radius)
    rhs = np.column_stack([E[:, 2], E[:, 3], s * f + u1, -c * f + u2, v[:, 2], omega0 + E[:, 4]])
    return E + delta * rhs


def terminal_cost_batch(tc, E):
    W = np.asarray(tc["W"], float)
    a1 = float(tc["e5_abs"])
    a2, a3, a4 = (float(v) for v in tc["e5_poly"])
    x = E[:, :5]
    e5 = E[:, 4]
    return np.einsum("pi,ij,pj->p", x, W, x) + a1 * np.abs(e5) + a2 * e5 ** 2 + a3 * e5 ** 3 + a4 * e5 ** 4


def emc_law(E, axes, locator):
    """mu (p, 2), the eMPC value V (p,) and a located flag for states E (p, >= 4)."""
    if axes == "separable":
        X1, X2 = E[:, [0, 2]], E[:, [1, 3]]
        i1, i2 = locator.locate(X1), locator.locate(X2)
        mu = np.column_stack([locator.law(X1, i1)[:, 0], locator.law(X2, i2)[:, 0]])
        V = locator.value(X1, i1) + locator.value(X2, i2)
        return mu, V, (i1 >= 0) & (i2 >= 0)
    X = E[:, :4]
    i = locator.locate(X)
    return locator.law(X, i), locator.value(X, i), i >= 0


@dataclass(frozen=True)
class CertifiedTerminal:
    """What the certificate checks: the terminal controller (5.43) (its k_w and the eMPC law: the
    point locator of the partition, "separable" or "coupled" axes), the published terminal cost and
    set (kappa2.json's "terminal_cost", "terminal_set"), X_t,1 per axis (A, b) for the sampling, and
    optionally the scaled eMPC value cost (READINGS K2.7, checked as "decrease_alternative") and the
    design.empc.closed_loop ClosedLoopTerminal of an "empc_closed_loop_cost" terminal cost."""
    k_w: float
    cost: dict
    terminal_set: dict
    axes: str
    locator: Locator
    axis_poly: tuple
    cost_alternative: dict | None = None
    closed_loop: object = None


@dataclass(frozen=True)
class _Batch:
    """The samples S, their terminal inputs F and successors E1 = Phi(S, F) (5.10)."""
    S: np.ndarray
    F: np.ndarray
    E1: np.ndarray


def kappa2_certificate(orbit, terminal, Q_e, Q_u, n_samples=DEFAULT_SAMPLES, seed=DEFAULT_SEED, raise_on=None):
    """The sampled certificate (module docstring) of ``terminal`` (CertifiedTerminal) with kappa2's
    stage weights Q_e, Q_u. `orbit`: dict with M, omega0, radius, delta, A_U, b_U (as
    kappa1.upstream_inputs). `raise_on`: the conditions whose violation raises DesignError
    (default: all; () for none). Returns the certificate dict."""
    t = terminal
    M, om, r, dl = (orbit[k] for k in ("M", "omega0", "radius", "delta"))
    A_U, b_U = np.asarray(orbit["A_U"], float), np.asarray(orbit["b_U"], float)
    Q_e, Q_u = np.asarray(Q_e, float), np.asarray(Q_u, float)
    rng = np.random.default_rng(seed)
    S = sample_terminal_set(t.terminal_set, t.axes, t.axis_poly, n_samples, rng)
    mu, V, found = emc_law(S, t.axes, t.locator)
    mu0 = np.where(found[:, None], mu, 0.0)
    F = terminal_control_batch(S, mu0, M, om, r, dl, t.k_w)
    E1 = euler_step_batch(S, F, om, r, M, dl)
    ts = t.terminal_set
    A_t, b_t, e5m = np.asarray(ts["A"], float), np.asarray(ts["b"], float), float(ts["e5_max"])
    inp = np.min((b_U - F @ A_U.T) / b_U, axis=1)
    inv = np.minimum(np.min((b_t - E1[:, :4] @ A_t.T) / b_t, axis=1), (e5m - np.abs(E1[:, 4])) / e5m)
    l0, l1 = terminal_cost_batch(t.cost, S), terminal_cost_batch(t.cost, E1)
    closed = t.cost.get("kind") == CLOSED_LOOP_KIND
    if closed:           # l_N = generic part + scale sum_b J(e_b) (design/empc/closed_loop.py)
        cl_values = closed_loop_checks(t.closed_loop, S, E1, mu0)
        l0 = l0 + float(t.cost["empc_cost_scale"]) * cl_values.pop("J0")
        l1 = np.where(np.isfinite(cl_values["J1"]), l1 + float(t.cost["empc_cost_scale"]) * cl_values.pop("J1"),
                      np.inf)
    stage = np.einsum("pi,ij,pj->p", S[:, :5], Q_e, S[:, :5]) + np.einsum("pi,ij,pj->p", F, Q_u, F)
    dec = (l0 - l1 - stage) / np.maximum(stage, 1e-300)
    values = {"input": inp, "invariance": inv, "decrease": dec, "located": np.where(found, 0.0, -1.0)}
    if closed:
        values.update(cl_values)
    else:   # the quadratic's bound of l_eMPC (5.48)
        W4 = np.asarray(t.cost["W"], float)[:4, :4]
        xPx = np.einsum("pi,ij,pj->p", S[:, :4], W4, S[:, :4])
        values["bound"] = (xPx - V) / np.maximum(V, 1e-300)
    if t.cost_alternative is not None:
        values["decrease_alternative"] = _alternative_decrease(t, S, E1, V, stage)
    for k in values:
        if k != "located":
            values[k] = np.where(found, values[k], -np.inf)
    _spot_check(orbit, t, Q_e, Q_u, _Batch(S, F, E1), values["decrease"])
    return _report(values, S, n_samples, seed, raise_on)


def _alternative_decrease(t, S, E1, V, stage):
    """(5.58) for l_N = scale V_eMPC(e1..e4) + T(e5) (READINGS K2.7), relative to the stage cost."""
    _, V1, found1 = emc_law(E1, t.axes, t.locator)
    alt = t.cost_alternative
    c_, a1 = float(alt["scale"]), float(alt["e5_abs"])
    a2, a3, a4 = (float(v) for v in alt["e5_poly"])
    T = lambda z: a1 * np.abs(z) + a2 * z ** 2 + a3 * z ** 3 + a4 * z ** 4  # noqa: E731
    la0, la1 = c_ * V + T(S[:, 4]), c_ * V1 + T(E1[:, 4])
    return np.where(found1, (la0 - la1 - stage) / np.maximum(stage, 1e-300), -np.inf)


def _report(values, S, n_samples, seed, raise_on):
    report = cert.margin_report([cert.Margin(k, v, MARGIN_SCALES[k]) for k, v in values.items()],
                                S, CERT_TOL)
    # The input margin is 0 in exact arithmetic on whole faces (the cylinder touches U), so the argmin
    # is decided by rounding noise; report the FIRST sample within CERT_TOL / 2 of the minimum, which
    # does not move when the last digits do (artifacts are compared across machines).
    for k, v in values.items():
        v = np.asarray(v, float)
        if np.all(np.isfinite(v)):
            i = int(np.flatnonzero(v <= v.min() + 0.5 * CERT_TOL)[0])
            report[k]["worst_sample"] = [float(x) for x in S[i]]
    must = {k: r_ for k, r_ in report.items() if raise_on is None or k in raise_on}
    cert.require_nonnegative(must, "kappa2")
    return {"samples": int(len(S)), "seed": int(seed),
            **{f"worst_{k}_margin": r_["worst"] for k, r_ in report.items() if k != "located"},
            "violations": {k: r_["violations"] for k, r_ in report.items()},
            "worst_samples": {k: r_["worst_sample"] for k, r_ in report.items() if k != "located"},
            "scales": MARGIN_SCALES, "tolerance": CERT_TOL,
            "sampling": f"{n_samples} states of X_term: 60% uniform, 20% with a boundary point of X_t,1 "
                        f"(per axis), 20% with e5 = +-e5_max; alpha uniform on [0, 2 pi); plus every "
                        f"vertex of X_t,1 with e5 in {{-e5_max, 0, e5_max}} at {SPECIAL_ALPHAS} "
                        f"orientations"}


def _spot_check(orbit, t, Q_e, Q_u, batch, decrease, n=64):
    """The vectorised model and cost must agree with orbit_model.euler_step and terminal.py (the
    closed-loop cost of the spot samples in one batch of its own)."""
    S, F, E1 = batch.S, batch.F, batch.E1
    idx = [int(i) for i in np.linspace(0, len(S) - 1, n).astype(int) if np.isfinite(decrease[i])]
    e1s = [euler_step(S[i], F[i], orbit["omega0"], orbit["radius"], orbit["M"], orbit["delta"]) for i in idx]
    for i, e1 in zip(idx, e1s):
        if np.max(np.abs(e1 - E1[i])) > 1e-12 * max(1.0, np.abs(e1).max()):
            raise DesignError(f"kappa2 certificate: vectorised Euler step disagrees at {list(S[i])}")
    tc = t.cost
    if tc.get("kind") == CLOSED_LOOP_KIND and idx:
        J = float(tc["empc_cost_scale"]) * t.closed_loop.values(np.vstack([S[idx], e1s])).reshape(2, -1)
    else:
        J = np.zeros((2, len(idx)))
    for k, (i, e1) in enumerate(zip(idx, e1s)):
        l0, l1 = ingredients.terminal_cost(tc, S[i]) + J[0, k], ingredients.terminal_cost(tc, e1) + J[1, k]
        stage = S[i, :5] @ Q_e @ S[i, :5] + F[i] @ Q_u @ F[i]
        ref = (l0 - l1 - stage) / max(stage, 1e-300)
        if abs(ref - decrease[i]) > 1e-8 * max(1.0, abs(ref)):
            raise DesignError(f"kappa2 certificate: vectorised cost disagrees at {list(S[i])}")


def closed_loop_checks(closed_loop, S, E1, mu):
    """Per sample: J0 = sum_b J(x_b), J1 = sum_b J(x_b+) (NaN when a path fails), the identity
    J(x) - J(x+) = l(x, mu) per block and the path length T <= T_max (MARGIN_SCALES)."""
    cost, blocks = closed_loop.cost, closed_loop.blocks
    p, nb = len(S), len(blocks)
    X = np.vstack([S[:, list(b)] for b in blocks] + [E1[:, list(b)] for b in blocks])
    J, T, _, status = cost.evaluate(X, pieces=False)
    J, T = J.reshape(2, nb, p), np.where(status == 0, T, 2 * cost.T_max).reshape(2, nb, p)
    U = mu.reshape(p, nb, -1).transpose(1, 0, 2)
    Xb = X[:nb * p].reshape(nb, p, -1)
    ell = np.einsum("bpi,ij,bpj->bp", Xb, cost.Q, Xb) + np.einsum("bpi,ij,bpj->bp", U, cost.R, U)
    ident = -np.abs(J[0] - J[1] - ell) / np.maximum(J[0], 1e-300)
    length = (cost.T_max - np.maximum(T[0], T[1])) / cost.T_max
    return {"J0": J[0].sum(axis=0), "J1": J[1].sum(axis=0),
            "closed_loop_identity": np.where(np.isfinite(ident), ident, -np.inf).min(axis=0),
            "path_length": np.maximum(length.min(axis=0), -1.0)}
