"""H-polytope utilities used by the mpQP solver and the terminal-set code.

A polytope is {x : A x <= b}. All routines work on row-normalised data (every row of A has unit
Euclidean norm, so a x - b is the signed distance to the hyperplane). Linear programs go to HiGHS
(scipy.optimize.linprog); vertex/facet work goes to Qhull (scipy.spatial), which is exact enough in
the low parameter dimensions (n = 1..6) that explicit MPC lives in.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import combinations

import numpy as np
from scipy.optimize import linprog
from scipy.spatial import ConvexHull, HalfspaceIntersection, QhullError

ZERO_ROW = 1e-11
LP_OPTIONS = {"primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10}


@dataclass(frozen=True, eq=False)
class Polytope:
    """Non-redundant bounded H-polytope {x : A x <= b} with its vertices.

    `vertex_rows[v]` lists the rows of A that are tight at vertex v (a degenerate vertex, where
    more than n facets meet, may be listed more than once); `source[i]` is the index, in
    the rows given to `minimal_polytope`, of row i of A.
    """

    A: np.ndarray
    b: np.ndarray
    vertices: np.ndarray
    vertex_rows: tuple
    center: np.ndarray
    radius: float
    source: np.ndarray


def normalize_rows(A, b):
    """Scale rows to unit norm. Returns (A, b, keep, empty): near-zero rows are dropped (keep is the
    boolean mask of the rows kept); `empty` is True when a dropped row reads 0 <= b with b < 0."""
    A = np.atleast_2d(np.asarray(A, float))
    b = np.asarray(b, float).ravel()
    nrm = np.linalg.norm(A, axis=1)
    keep = nrm > ZERO_ROW * max(1.0, np.abs(b).max(initial=0.0))
    empty = bool(np.any(b[~keep] < -1e-9))
    return A[keep] / nrm[keep, None], b[keep] / nrm[keep], keep, empty


def chebyshev_ball(A, b, bound=1e6):
    """Centre and radius of the largest ball in {A x <= b} (rows must be unit-norm).

    Returns (None, -inf) when the set is empty. The radius is capped at `bound` so that unbounded
    sets still give a finite answer, and it is the exact inscribed radius about the returned
    centre (min_i b_i - a_i x), so LP tolerances never overstate it.
    """
    n = A.shape[1]
    c = np.zeros(n + 1)
    c[-1] = -1.0
    A_ub = np.hstack([A, np.ones((A.shape[0], 1))])
    bounds = [(None, None)] * n + [(None, bound)]
    res = linprog(c, A_ub=A_ub, b_ub=b, bounds=bounds, method="highs", options=LP_OPTIONS)
    if res.status == 4:   # numerical trouble at the tight tolerances: HiGHS defaults
        res = linprog(c, A_ub=A_ub, b_ub=b, bounds=bounds, method="highs")
    if res.status != 0:
        return None, -np.inf
    center = res.x[:n]
    return center, float(min(res.x[-1], np.min(b - A @ center)))


def contains(A, b, x, tol=1e-9):
    """True when x satisfies A x <= b + tol (x may be a single point or an array of points)."""
    return np.all(np.atleast_2d(x) @ A.T <= b + tol, axis=1) if np.ndim(x) == 2 \
        else bool(np.all(A @ x <= b + tol))


def remove_redundant_lp(A, b, tol=1e-9):
    """Indices of the non-redundant rows of {A x <= b} by one LP per row (Clarkson-free, plain).

    Row i is redundant when max a_i x over the other rows (with row i relaxed by 1) stays <= b_i.
    Duplicate rows are collapsed to the first occurrence first.
    """
    _, first = np.unique(np.round(np.hstack([A, b[:, None]]), 12), axis=0, return_index=True)
    idx = np.sort(first)
    keep = []
    for i in idx:
        others = [j for j in idx if j != i]
        A_ub = np.vstack([A[others], A[i]])
        b_ub = np.concatenate([b[others], [b[i] + 1.0]])
        res = linprog(-A[i], A_ub=A_ub, b_ub=b_ub, bounds=[(None, None)] * A.shape[1],
                      method="highs")
        if res.status != 0 or -res.fun > b[i] + tol:
            keep.append(i)
    return np.array(keep, dtype=int)


def minimal_polytope(A, b, radius_tol=1e-9, box=None, exact_ball=True, normalized=False, start=None):
    """Non-redundant representation, vertices and Chebyshev ball of a bounded H-polytope.

    Returns None when the polytope is empty or lower-dimensional (Chebyshev radius <= radius_tol,
    or, in n >= 3, vertices spanning fewer than n dimensions to 1e-9 of their size: a polytope flat
    to Qhull's precision is decided by exact vertex enumeration, never a Qhull error).
    `exact_ball=False` (2-D): centre and radius may be any inscribed ball of radius > radius_tol.
    In 2-D the polygon is clipped exactly from `box` (lo, hi), a box known to contain it with a
    margin (found by LP and padded when not given), or from the convex polygon `start` (vertices
    counter-clockwise, known to contain the polytope with a margin; `box` then sets only the
    clipping tolerance). In n >= 3 redundancy is decided by Qhull on the dual (polar) point set
    about the Chebyshev centre: a halfspace is non-redundant exactly when its dual point is a
    vertex of the dual hull.
    """
    if normalized:      # rows already unit-norm (normalize_rows), none of them zero
        A, b = np.asarray(A, float), np.asarray(b, float)
        source, empty = np.arange(len(b)), False
    else:
        A, b, keep, empty = normalize_rows(A, b)
        source = np.flatnonzero(keep)
    if empty or A.shape[0] == 0:
        return None
    if A.shape[1] == 2:
        if box is None:
            lo, hi = bounding_box(A, b)
            pad = 1e-3 * (hi - lo) + 1e-9
            box = (lo - pad, hi + pad)
        return _polygon(A, b, box, radius_tol, source, exact_ball, start)
    center, radius = chebyshev_ball(A, b)
    if center is None or radius <= max(radius_tol, 0.0):
        return None
    if A.shape[1] == 1:
        return _interval(A, b, center, radius, source)
    # Qhull works on the polytope shifted to its Chebyshev centre and scaled to unit inradius,
    # so that "clearly inside" holds for thin polytopes too.
    slack = (b - A @ center) / radius
    try:
        with np.errstate(divide="ignore", invalid="ignore"):    # a flat one: inf vertices, below
            hs = HalfspaceIntersection(np.hstack([A, -slack[:, None]]), np.zeros(A.shape[1]))
        verts, tight = center + radius * hs.intersections, hs.dual_facets
    except QhullError:
        pre = remove_redundant_lp(A, b)
        A, b, source, slack = A[pre], b[pre], source[pre], slack[pre]
        verts = tight = None
        try:
            with np.errstate(divide="ignore", invalid="ignore"):
                hs = HalfspaceIntersection(np.hstack([A, -slack[:, None]]), np.zeros(A.shape[1]))
            verts, tight = center + radius * hs.intersections, hs.dual_facets
        except QhullError:
            pass
    rows = None if verts is None or not np.all(np.isfinite(verts)) else _facet_rows(verts, tight, A.shape[1])
    if rows is None or len(rows) <= A.shape[1]:
        # flat to Qhull's precision (a Chebyshev radius ~1e-14 of the size, e.g. two regions that
        # only touch): no vertices, infinite ones, or too few facets to bound it. Decide exactly.
        pre = remove_redundant_lp(A, b)
        A, b, source = A[pre], b[pre], source[pre]
        verts, tight = _enumerated_vertices(A, b)
        if verts is None:
            return None     # lower-dimensional: no full-dimensional polytope to describe
        rows = _facet_rows(verts, tight, A.shape[1])
    remap = {int(r): k for k, r in enumerate(rows)}
    vrows = tuple(tuple(sorted(remap[int(i)] for i in fac if int(i) in remap))
                  for fac in tight)
    return Polytope(A[rows], b[rows], verts, vrows, center, radius, source[rows])


MAX_ENUMERATED = 200_000        # n-subsets of rows tried by _enumerated_vertices


def _enumerated_vertices(A, b, tol=1e-9):
    """Vertices of the bounded {A x <= b} (unit rows, none redundant: remove_redundant_lp) and the
    rows tight at each, by solving every n-subset of rows (exact where Qhull's floating-point hull
    gives up on a polytope that is flat to its precision). Returns (None, None) when the vertices
    span fewer than n dimensions (the polytope is lower-dimensional to `tol` of its size)."""
    from design.errors import DesignError
    m, n = A.shape
    if math.comb(m, n) > MAX_ENUMERATED:
        raise DesignError(f"minimal_polytope: Qhull cannot take the {n}-D polytope of {m} non-redundant "
                          f"rows and enumerating its {math.comb(m, n)} vertex candidates is too much")
    S = np.array(list(combinations(range(m), n)))
    M = A[S]
    ok = np.abs(np.linalg.det(M)) > 1e-12
    X = np.linalg.solve(M[ok], b[S[ok]][..., None])[..., 0]
    scale = tol * max(1.0, float(np.abs(b).max()))
    X = X[np.all(X @ A.T <= b + scale, axis=1)]
    if len(X) == 0:
        return None, None
    _, first = np.unique(np.round(X / scale), axis=0, return_index=True)
    X = X[np.sort(first)]
    if len(X) <= n or np.linalg.matrix_rank(X - X.mean(axis=0), tol=tol * max(1.0, np.abs(X).max())) < n:
        return None, None
    return X, [np.flatnonzero(np.abs(A @ x - b) <= scale) for x in X]


def _facet_rows(verts, tight, n):
    """Rows whose tight vertices span an (n-1)-dimensional face, i.e. the facet-defining rows."""
    on = {}
    for v, rows in enumerate(tight):
        for r in rows:
            on.setdefault(int(r), []).append(v)
    facets = []
    for r, vs in on.items():
        P = verts[vs] - verts[vs[0]]
        if len(vs) >= n and np.linalg.matrix_rank(P, tol=1e-9 * max(1.0, np.abs(P).max())) == n - 1:
            facets.append(r)
    return np.array(sorted(facets), dtype=int)


def _polygon(A, b, box, radius_tol, source, exact_ball=True, start=None):
    """2-D case of minimal_polytope: clip the box by the rows that cut the current polygon, the
    most violated row first (the clipping itself is plain float arithmetic: a polygon has a few
    vertices, for which numpy's per-call overhead dominates)."""
    (x0, y0), (x1, y1) = (tuple(float(v) for v in corner) for corner in box)
    V = [(x0, y0, 1.0), (x1, y0, 1.0), (x1, y1, 1.0), (x0, y1, 1.0)] if start is None \
        else [(x, y, 1.0) for x, y in np.asarray(start, float).tolist()]     # homogeneous (x, y, 1)
    edge = [-1] * len(V)                  # edge i joins V[i] and V[i+1]; -1 = side of box or start
    # the rows that still cut, as columns (a, -b): a vertex-by-row product, reduced over its short
    # first axis (numpy reduces fast along the outer axis of a 2-D array, slowly along a short inner one)
    live, Ab = np.arange(len(b)), np.empty((3, len(b)))
    Ab[:2], Ab[2] = A.T, -b
    tol = 1e-13 * max(1.0, abs(x0), abs(y0), abs(x1), abs(y1))
    while live.size:
        worst = (np.array(V) @ Ab).max(axis=0)     # per row, max over vertices of a v - b
        j = int(worst.argmax())
        if not worst[j] > tol:
            break
        i = int(live[j])
        V, edge = _clip(V, edge, float(A[i, 0]), float(A[i, 1]), float(b[i]), i, tol)
        if len(V) < 3:
            return None
        worst[j] = -np.inf
        cut = (worst > tol).nonzero()[0]
        live, Ab = live[cut], Ab[:, cut]
    if min(edge) < 0:
        raise ValueError("polygon touches the bounding box: box too small or set unbounded")
    return _polygon_result(A, b, np.array(V)[:, :2].copy(), edge, radius_tol, source, exact_ball)


def _clip(V, edge, a0, a1, b, row, tol):
    """Sutherland-Hodgman step: V (homogeneous vertices) ∩ {a x <= b}, tracking which row made
    each edge; then vertices joined by edges shorter than tol are merged (the shorter edge's row
    is redundant)."""
    d = [a0 * x + a1 * y - b for x, y, _ in V]
    out_V, out_e = [], []
    for P, Q, dp, dq, e in zip(V, V[1:] + V[:1], d, d[1:] + d[:1], edge):
        inside_p = dp <= tol
        if inside_p:
            out_V.append(P)
            out_e.append(e)
        if inside_p != (dq <= tol):
            t = dp / (dp - dq)
            out_V.append((P[0] + t * (Q[0] - P[0]), P[1] + t * (Q[1] - P[1]), 1.0))
            out_e.append(row if inside_p else e)
    n = len(out_V)
    if n < 3:
        return out_V, out_e
    keep = [math.hypot(Q[0] - P[0], Q[1] - P[1]) > tol for P, Q in zip(out_V, out_V[1:] + out_V[:1])]
    if all(keep):
        return out_V, out_e
    return [v for v, k in zip(out_V, keep) if k], [r for r, k in zip(out_e, keep) if k]


def _polygon_result(A, b, V, edge, radius_tol, source, exact_ball=True):
    """Polytope record of a clipped polygon (edge[i]: the row of the edge V[i] -> V[i+1]), with
    its Chebyshev ball from the tight rows. With exact_ball=False the ball about the vertex
    centroid is returned when its radius exceeds radius_tol (the Chebyshev radius is then larger
    still, so the same polygons are kept)."""
    rows = sorted(set(edge))
    remap = {r: k for k, r in enumerate(rows)}
    e = [remap[r] for r in edge]
    vrows = tuple((p, q) if p < q else (q, p) if q < p else (p,) for p, q in zip(e[-1:] + e[:-1], e))
    rows = np.array(rows)
    Ar, br = A[rows], b[rows]
    if not exact_ball and radius_tol >= 0:
        center = V.sum(axis=0) / len(V)          # = V.mean(axis=0), without its overhead
        radius = float((br - Ar @ center).min())
        if radius > radius_tol:
            return Polytope(Ar, br, V, vrows, center, radius, source[rows])
    center, radius = _polygon_chebyshev(Ar, br)
    if radius <= radius_tol:
        return None
    return Polytope(Ar, br, V, vrows, center, radius, source[rows])


def _polygon_chebyshev(A, b):
    """Largest inscribed disc of a polygon given by its edge rows: it touches three edges, so try
    every triple (a 3x3 linear system each) and keep the feasible one of largest radius."""
    trip = np.array(list(combinations(range(len(b)), 3)))
    M = np.concatenate([A[trip], np.ones(trip.shape + (1,))], axis=2)
    rhs = b[trip]
    ok = np.abs(np.linalg.det(M)) > 1e-14
    sol = np.linalg.solve(M[ok], rhs[ok][..., None])[..., 0]
    feas = np.all(sol[:, :2] @ A.T + sol[:, 2:3] <= b + 1e-12 * max(1.0, np.abs(b).max()), axis=1)
    feas &= sol[:, 2] >= 0
    if not feas.any():
        return sol[0, :2], 0.0
    best = np.argmax(np.where(feas, sol[:, 2], -np.inf))
    return sol[best, :2], float(sol[best, 2])


def _interval(A, b, center, radius, source):
    """1-D special case of minimal_polytope (the set is an interval [lo, hi])."""
    t = b / A[:, 0]
    pos, neg = np.flatnonzero(A[:, 0] > 0), np.flatnonzero(A[:, 0] < 0)
    i_lo, i_hi = neg[np.argmax(t[neg])], pos[np.argmin(t[pos])]
    rows = np.array([i_lo, i_hi])
    return Polytope(A[rows], b[rows], np.array([[t[i_lo]], [t[i_hi]]]), ((0,), (1,)), center, radius,
                    source[rows])


def hull_hrep(points, tol=1e-9):
    """Non-redundant H-representation (unit-norm rows) of the convex hull of `points` (n >= 2).

    Qhull triangulates facets in n >= 3; coplanar simplices give identical equations, which are
    merged here so that each facet appears once.
    """
    hull = ConvexHull(points)
    eq = hull.equations
    A, b = eq[:, :-1], -eq[:, -1]
    nrm = np.linalg.norm(A, axis=1)
    A, b = A / nrm[:, None], b / nrm
    out_A, out_b = [], []
    for a, bb in zip(A, b):
        if not any(np.max(np.abs(a - a2)) < 1e-8 and abs(bb - b2) < tol * max(1, abs(bb))
                   for a2, b2 in zip(out_A, out_b)):
            out_A.append(a)
            out_b.append(bb)
    return np.array(out_A), np.array(out_b)


def bounding_box(A, b):
    """Axis-aligned bounding box (lo, hi) of {A x <= b} by 2n LPs; raises on an unbounded set."""
    n = A.shape[1]
    lo, hi = np.empty(n), np.empty(n)
    for i in range(n):
        e = np.zeros(n)
        e[i] = 1.0
        for sign, out in ((1.0, lo), (-1.0, hi)):
            res = linprog(sign * e, A_ub=A, b_ub=b, bounds=[(None, None)] * n, method="highs")
            if res.status != 0:
                raise ValueError("polytope is empty or unbounded")
            out[i] = sign * res.fun
    return lo, hi
