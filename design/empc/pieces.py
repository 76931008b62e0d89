"""Convex pieces of the explicit MPC partition as vertex sets, and their clipping by a plane
(moved from the former region tree design/codegen/bst.py): the geometry of the law tree builder
(design/empc/law_tree.py) and of the codegen's synthetic partitions.
"""
from __future__ import annotations

import itertools
import math

import numpy as np
from scipy.optimize import linprog
from scipy.spatial import ConvexHull, HalfspaceIntersection, QhullError

from design.errors import DesignError

MAX_SUBSETS = 2000    # vertex enumeration by row subsets up to this many, Qhull beyond


def canonical(a, b):
    """Unit-norm row with its first non-negligible coefficient positive."""
    nrm = float(np.linalg.norm(a))
    a, b = a / nrm, b / nrm
    k = int(np.flatnonzero(np.abs(a) > 1e-12)[0])
    if a[k] < 0:
        a, b = -a, -b
    return a, b


def region_vertices(A, b, scale):
    """Vertices of the bounded polytope {A x <= b} by enumeration of n-subsets of its rows
    (regions have few rows); 2-D vertices are returned in counter-clockwise order."""
    A, b = np.asarray(A, float), np.asarray(b, float)
    m, n = A.shape
    tol = 1e-9 * scale
    if math.comb(m, n) <= MAX_SUBSETS:
        subsets = np.array(list(itertools.combinations(range(m), n)), dtype=int)
        As, bs = A[subsets], b[subsets]
        ok = np.abs(np.linalg.det(As)) > 1e-12
        pts = np.linalg.solve(As[ok], bs[ok][..., None])[..., 0]
    else:                                     # many rows: Qhull about the Chebyshev centre
        nrm = np.linalg.norm(A, axis=1)
        lp = linprog(np.r_[np.zeros(n), -1.0], A_ub=np.hstack([A, nrm[:, None]]), b_ub=b,
                     bounds=[(None, None)] * n + [(0, None)], method="highs")
        if lp.status != 0 or lp.x[-1] <= tol:
            pts = np.zeros((0, n))
        else:
            pts = HalfspaceIntersection(np.hstack([A, -b[:, None]]), lp.x[:n]).intersections
    pts = pts[np.all(pts @ A.T <= b + tol, axis=1)]
    if len(pts) <= n:
        raise DesignError(f"point location: a region of the eMPC partition is unbounded or "
                          f"lower-dimensional ({len(pts)} vertices in R^{n})")
    # merge duplicates (degenerate vertices where more than n rows meet)
    keep = []
    for p in pts:
        if not any(np.abs(p - q).max() <= tol for q in keep):
            keep.append(p)
    V = np.array(keep)
    if n == 2:
        c = V.mean(axis=0)
        V = V[np.argsort(np.arctan2(V[:, 1] - c[1], V[:, 0] - c[0]), kind="stable")]
    return V


def clip_polygon(V, h, d, eps):
    """Sutherland-Hodgman: the part of the ordered convex polygon V with h.x <= d."""
    s = V @ h - d
    out = []
    k = len(V)
    for i in range(k):
        j = (i + 1) % k
        if s[i] <= eps:
            out.append(V[i])
        if (s[i] < -eps and s[j] > eps) or (s[i] > eps and s[j] < -eps):
            t = s[i] / (s[i] - s[j])
            out.append(V[i] + t * (V[j] - V[i]))
    return np.array(out) if len(out) >= 3 else None


def clip_points(V, h, d, eps):
    """n-D: vertices of the part of conv(V) with h.x <= d (kept vertices plus every crossing
    of a segment between a vertex on each side; reduced to the hull's vertices)."""
    s = V @ h - d
    inside, neg, pos = V[s <= eps], s < -eps, s > eps
    t = s[neg][:, None] / (s[neg][:, None] - s[pos][None, :])            # (neg, pos)
    cross = V[neg][:, None, :] + t[..., None] * (V[pos][None, :, :] - V[neg][:, None, :])
    P = np.vstack([inside, cross.reshape(-1, V.shape[1])])
    n = V.shape[1]
    # crossings of many segments through one vertex coincide to rounding: merge them (they make
    # Qhull's "dupridge" topology errors), keeping the first of each (sorted keys: deterministic)
    _, first = np.unique(np.round(P / max(eps, 1e-300) / 10.0), axis=0, return_index=True)
    P = P[np.sort(first)]
    if len(P) <= n:
        return None
    # Qhull's precision tests are relative to the coordinates' magnitude: a small piece far from
    # the origin (a coupled 4-D partition: extent 7e-3 at 0.17, 159 points) can fail as given and
    # with Q12; the same points centred and scaled to a unit box give the same vertex indices
    # (an affine map), tried only then (the pieces that always worked are taken as before)
    lo, hi = P.min(axis=0), P.max(axis=0)
    centred = (P - 0.5 * (lo + hi)) / np.where(hi > lo, hi - lo, 1.0)
    for X, opts in ((P, ""), (P, "Q12"), (centred, ""), (centred, "Q12")):
        try:
            return P[np.sort(ConvexHull(X, qhull_options=opts or None).vertices)]
        except QhullError:
            continue
    if np.linalg.matrix_rank(P - P.mean(axis=0), tol=eps) < n:
        return None               # flat piece (measure zero): drop it
    raise DesignError(f"law tree: Qhull cannot take the hull of a clipped piece ({len(P)} points in R^{n})")
