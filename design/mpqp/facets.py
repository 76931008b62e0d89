"""Facets of the explorer's critical regions (design/mpqp/explorer.py): the explored region record,
facet labels, vertices and, in the 2-D parameter space of the eMPC, the exact pieces of a facet
segment cut out by halfplanes (no LP: a facet is a segment and a piece is a sub-interval of it).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from operator import mul

import numpy as np

from design.geometry.polyhedra import ZERO_ROW, minimal_polytope

SAME_ROW = 1e-9     # two unit-norm rows (a, b) on the same hyperplane: |a - a'| and |b - b'| below this


@dataclass(eq=False)
class ExploredRegion:
    """A critical region as the explorer keeps it: the basis law (without its Cholesky factor),
    the polytope, per facet its labels (facet_labels) and the indices of its vertices, and the
    polytope's rows as plain floats for the point tests (a polygon has a few rows, for which
    numpy's per-call overhead dominates)."""

    law: object
    poly: object
    labels: list
    facet_verts: list = field(default=None)
    rows: list = field(default=None)     # [(a, b)], a as a list of floats
    extent: float = None                 # the largest side of the polygon's bounding box
    points: list = None                  # the vertices as lists of floats

    def __post_init__(self):
        self.facet_verts = facet_vertex_lists(self.poly)
        self.rows = list(zip(self.poly.A.tolist(), self.poly.b.tolist()))
        V = self.poly.vertices
        self.extent = float((V.max(axis=0) - V.min(axis=0)).max())
        self.points = V.tolist()

    def facet_points(self, k):
        """The vertices of facet k as lists of floats."""
        return [self.points[v] for v in self.facet_verts[k]]

    def excess(self, r, points):
        """max over `points` (lists of floats) of a_r p - b_r (row r of poly)."""
        a, b = self.rows[r]
        return max(sum(map(mul, a, p)) for p in points) - b

    def holds(self, x, tol):
        """x (a list of floats) satisfies every row within tol."""
        return all(sum(map(mul, a, x)) <= b + tol for a, b in self.rows)

    def on_boundary(self, k):
        """Facet k lies on a parameter-only row (boundary of the parameter set)."""
        return any(kind == 0 for kind, _ in self.labels[k])


def facet_labels(A, b, kind, index, poly):
    """Per facet of `poly`, the labels (kind, index) of all region rows (unit norm) on the facet's
    hyperplane (a multiplier and a slack can vanish on the same hyperplane; the neighbour toggles
    both), in row order."""
    f, r = np.nonzero(np.abs(b[None, :] - poly.b[:, None])
                      < SAME_ROW * np.maximum(1.0, np.abs(poly.b))[:, None])
    on = np.abs(A[r] - poly.A[f]).max(axis=1) < SAME_ROW
    f, r = f[on], r[on]
    labels = [[] for _ in range(len(poly.b))]
    for fi, ki, ii in zip(f.tolist(), kind[r].tolist(), index[r].tolist()):
        labels[fi].append((ki, ii))
    return [tuple(lab) for lab in labels]


def facet_vertex_lists(poly):
    """Per facet, the indices (increasing) of the vertices of `poly` that lie on it."""
    out = [[] for _ in range(len(poly.b))]
    for v, rows in enumerate(poly.vertex_rows):
        for r in dict.fromkeys(rows):
            out[r].append(v)
    return out


def facet_piece(poly, k, verts, extra, tol):
    """Vertices of facet k of `poly` (vertices `verts`) intersected with the halfspaces `extra`
    ((a, b) pairs, a x <= b); None when the piece is empty or has Chebyshev radius <= tol (its
    half-length in 2-D)."""
    if poly.A.shape[1] == 2 and len(verts) == 2:
        return _segment_piece(verts, extra, tol)
    a, bk = poly.A[k], poly.b[k]
    A = np.vstack([np.delete(poly.A, k, axis=0)] + [e[0][None] for e in extra])
    b = np.concatenate([np.delete(poly.b, k)] + [[e[1]] for e in extra])
    origin = a * bk
    if poly.A.shape[1] == 1:
        return origin[None] if np.all(A @ origin <= b + tol) else None
    Z = np.linalg.svd(a[None])[2][1:].T
    piece = minimal_polytope(A @ Z, b - A @ origin, radius_tol=tol)
    return None if piece is None else origin + piece.vertices @ Z.T


def _segment_piece(verts, extra, tol):
    """{P0 + t (P1 - P0) : 0 <= t <= 1, a x <= b for (a, b) in extra} (a 1-D polytope in the facet
    coordinate t; rows almost parallel to the segment are handled as normalize_rows does)."""
    P0, P1 = verts
    d = P1 - P0
    length = float(np.hypot(d[0], d[1]))
    lo, hi = 0.0, 1.0
    for a, b in extra:
        f0 = float(a @ P0 - b)
        rate = float(a @ d)
        if abs(rate) <= ZERO_ROW * length * max(1.0, abs(f0)):
            if f0 > 1e-9:
                return None
            continue
        t = -f0 / rate
        if rate > 0:
            hi = min(hi, t)
        else:
            lo = max(lo, t)
    if 0.5 * (hi - lo) * length <= tol:
        return None
    return np.vstack([P0 + lo * d, P0 + hi * d])


def near_polygon(A, b, near, tol, box):
    """The polygon of a critical region (rows A x <= b, unit norm) clipped from the square of
    half-side h about c, `near` = (c, h), instead of the outer polygon: fewer rows cut a square
    about the facet point of a neighbour than the whole feasible set, so the clipping takes fewer
    steps. None when the square does not contain the region with a margin (an edge of the result
    lies on the square, minimal_polytope raises, or nothing of radius > tol is left inside it): the
    caller then clips from the outer polygon. A polygon none of whose edges lies on the square is
    the whole region (the intersection of its own edge halfplanes), so the result is the region's
    polygon; only its vertices' rounding differs from the outer polygon's clipping."""
    (c0, c1), h = near
    square = [(c0 - h, c1 - h), (c0 + h, c1 - h), (c0 + h, c1 + h), (c0 - h, c1 + h)]
    try:
        return minimal_polytope(A, b, radius_tol=tol, box=box, exact_ball=False, normalized=True,
                                start=square)
    except ValueError:
        return None


def outer_polygon(support, box, scale, directions=8):
    """Vertices (counter-clockwise) of a polygon that contains the feasible set with a margin: its
    support halfplanes (`support.max`, design.mpqp.kkt.SupportLP) in `directions` directions,
    pushed out by 1e-3 x scale (clipped to `box` widened by `scale`, so that only these halfplanes
    bound it even where the feasible set reaches the parameter box). Every critical region lies in
    the feasible set, so its polygon is clipped from this one (fewer rows cut it than the box)."""
    ang = 2 * np.pi * np.arange(directions) / directions
    A = np.column_stack([np.cos(ang), np.sin(ang)])
    h = np.array([min(support.max(a), 1e300) for a in A]) + 1e-3 * scale
    poly = minimal_polytope(A, h, radius_tol=-1.0, box=(box[0] - scale, box[1] + scale), normalized=True)
    if poly is None:
        raise ValueError("the mpQP has an empty or lower-dimensional feasible set")
    return poly.vertices
