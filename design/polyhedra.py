"""H-polytope utilities used by the mpQP solver and the terminal-set code.

A polytope is {x : A x <= b}. All routines work on row-normalised data (every row of A has unit
Euclidean norm, so a x - b is the signed distance to the hyperplane). Linear programs go to HiGHS
(scipy.optimize.linprog); vertex/facet work goes to Qhull (scipy.spatial), which is exact enough in
the low parameter dimensions (n = 1..6) that explicit MPC lives in.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linprog
from scipy.spatial import ConvexHull, HalfspaceIntersection, QhullError

ZERO_ROW = 1e-11


@dataclass(frozen=True, eq=False)
class Polytope:
    """Non-redundant bounded H-polytope {x : A x <= b} with its vertices.

    `vertex_rows[v]` lists the rows of A that are tight at vertex v; `source[i]` is the index, in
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
    sets still give a finite answer.
    """
    n = A.shape[1]
    c = np.zeros(n + 1)
    c[-1] = -1.0
    A_ub = np.hstack([A, np.ones((A.shape[0], 1))])
    bounds = [(None, None)] * n + [(None, bound)]
    res = linprog(c, A_ub=A_ub, b_ub=b, bounds=bounds, method="highs")
    if res.status != 0:
        return None, -np.inf
    return res.x[:n], float(res.x[-1])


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


def minimal_polytope(A, b, radius_tol=1e-9):
    """Non-redundant representation, vertices and Chebyshev ball of a bounded H-polytope.

    Returns None when the polytope is empty or lower-dimensional (Chebyshev radius <= radius_tol).
    Redundancy is decided by Qhull on the dual (polar) point set about the Chebyshev centre: a
    halfspace is non-redundant exactly when its dual point is a vertex of the dual hull.
    """
    A, b, keep, empty = normalize_rows(A, b)
    source = np.flatnonzero(keep)
    if empty or A.shape[0] == 0:
        return None
    center, radius = chebyshev_ball(A, b)
    if center is None or radius <= radius_tol:
        return None
    if A.shape[1] == 1:
        return _interval(A, b, center, radius, source)
    try:
        hs = HalfspaceIntersection(np.hstack([A, -b[:, None]]), center)
    except QhullError:
        pre = remove_redundant_lp(A, b)
        A, b, source = A[pre], b[pre], source[pre]
        hs = HalfspaceIntersection(np.hstack([A, -b[:, None]]), center)
    rows = np.array(sorted(set(int(i) for i in hs.dual_vertices)), dtype=int)
    remap = {int(r): k for k, r in enumerate(rows)}
    verts, vrows = _merge_vertices(hs.intersections, hs.dual_facets, remap)
    return Polytope(A[rows], b[rows], verts, vrows, center, radius, source[rows])


def _interval(A, b, center, radius, source):
    """1-D special case of minimal_polytope (the set is an interval [lo, hi])."""
    t = b / A[:, 0]
    pos, neg = np.flatnonzero(A[:, 0] > 0), np.flatnonzero(A[:, 0] < 0)
    i_lo, i_hi = neg[np.argmax(t[neg])], pos[np.argmin(t[pos])]
    rows = np.array([i_lo, i_hi])
    return Polytope(A[rows], b[rows], np.array([[t[i_lo]], [t[i_hi]]]), ((0,), (1,)), center, radius,
                    source[rows])


def _merge_vertices(points, facets, remap, tol=1e-10):
    """Collapse numerically coincident Qhull intersection points; map row indices to `remap`."""
    verts, vrows = [], []
    for p, fac in zip(points, facets):
        rows = {remap[int(i)] for i in fac if int(i) in remap}
        for k, v in enumerate(verts):
            if np.max(np.abs(v - p)) <= tol * max(1.0, np.max(np.abs(p))):
                vrows[k] |= rows
                break
        else:
            verts.append(p)
            vrows.append(set(rows))
    return np.array(verts), tuple(tuple(sorted(r)) for r in vrows)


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
