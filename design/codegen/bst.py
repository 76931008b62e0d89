"""Offline point-location index for the explicit MPC partition: a binary search tree over the
regions' hyperplanes (Tondel, Johansen & Bemporad, "Evaluation of piecewise affine control via
binary search tree", Automatica 39, 2003).

Why a tree (and not a grid or a linear scan): a query costs one dot product of length n per level
(about log2 of the number of regions, plus a little imbalance) and then one full membership test of
the one or few regions left in the leaf, independent of how the regions are shaped or how many
dimensions the state has. A uniform grid is as fast in 2-D but its size grows with the ratio of the
partition's extent to its smallest region and exponentially with the dimension (the coupled
eMPC has n = 4); the linear scan costs O(number of regions) (measured in bench/bench_pointloc.py).

Construction. Every facet row of every region, normalised to unit length with a canonical sign and
deduplicated, is a candidate hyperplane h.x = d. A node holds the pieces region ∩ cell (as vertex
sets) of the regions meeting its cell. For each candidate of the node's regions the pieces strictly
on each side are counted (a piece touching the plane within ``eps`` does not count as crossing it);
the candidate minimising (max(#left, #right), #left + #right, index) splits the node, crossing
pieces are clipped into both children. A node becomes a leaf when it holds one region or when no
candidate reduces the larger side. Ties are broken by index, so the tree is deterministic.

Query (mirrored exactly by the C code): from the root, go left when h.x - d <= 0, else right; in
the leaf return the first listed region with A x <= b + tol, or "outside". Points that the tree
sends to the "wrong" side of a plane lie within ``eps`` of a region boundary, where the neighbouring
region contains them within tol: the answer is always a region containing x within tol.
"""
from __future__ import annotations

import itertools
import math

import numpy as np
from scipy.optimize import linprog
from scipy.spatial import ConvexHull, HalfspaceIntersection, QhullError

from design.errors import DesignError

CHUNK = 256          # candidate planes evaluated per numpy block
MAX_CANDIDATES = 512  # at large nodes, an evenly spaced subset of the candidates is scored
MAX_SUBSETS = 2000    # vertex enumeration by row subsets up to this many, Qhull beyond
BIG_NODE = 1000       # nodes with more pieces score a quarter of MAX_CANDIDATES


def _canonical(a, b):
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


def _clip_polygon(V, h, d, eps):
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


def _clip_points(V, h, d, eps):
    """n-D: vertices of the part of conv(V) with h.x <= d (kept vertices plus every crossing
    of a segment between a vertex on each side; reduced to the hull's vertices)."""
    s = V @ h - d
    inside, neg, pos = V[s <= eps], s < -eps, s > eps
    t = s[neg][:, None] / (s[neg][:, None] - s[pos][None, :])            # (neg, pos)
    cross = V[neg][:, None, :] + t[..., None] * (V[pos][None, :, :] - V[neg][:, None, :])
    P = np.vstack([inside, cross.reshape(-1, V.shape[1])])
    n = V.shape[1]
    if len(P) <= n:
        return None
    try:
        return P[np.sort(ConvexHull(P).vertices)]
    except QhullError:            # flat piece (measure zero): drop it
        return None


def build_tree(regions, tol):
    """Tree over ``regions`` = [(A, b), ...]. Returns a JSON-ready dict:
    {"nodes": [{"h": [...], "d": d, "left": i, "right": j}], "leaves": [[region, ...]],
     "root": i (>= 0 node, < 0 leaf -i-1), "depth": max depth, "eps": eps, "planes": count}."""
    n = np.asarray(regions[0][0]).shape[1]
    scale = max(1.0, max(float(np.abs(np.asarray(b, float)).max()) for _, b in regions))
    eps = 1e-10 * scale
    plane_of, planes = {}, []
    region_planes = []
    for A, b in regions:
        idx = []
        for a_row, b_row in zip(np.asarray(A, float), np.asarray(b, float)):
            a, d = _canonical(a_row, b_row)
            key = tuple(np.round(np.append(a, d / scale), 9))
            if key not in plane_of:
                plane_of[key] = len(planes)
                planes.append((a, d))
            idx.append(plane_of[key])
        region_planes.append(np.array(sorted(set(idx)), dtype=int))
    Hn = np.array([a for a, _ in planes])
    dn = np.array([d for _, d in planes])
    clip = _clip_polygon if n == 2 else _clip_points

    nodes, leaves = [], []
    root_pieces = [(r, region_vertices(A, b, scale)) for r, (A, b) in enumerate(regions)]
    # explicit stack of (pieces, parent node, side, depth); children are numbered in pre-order
    result = {"root": None}
    stack = [(root_pieces, None, None, 0)]
    max_depth = 0
    while stack:
        pieces, parent, side, depth = stack.pop()
        max_depth = max(max_depth, depth)
        split = _best_split(pieces, region_planes, Hn, dn, eps) if len(pieces) > 1 else None
        if split is None:
            ref = -(len(leaves) + 1)
            leaves.append(sorted(r for r, _ in pieces))
        else:
            j, left_mask, right_mask = split
            ref = len(nodes)
            nodes.append({"h": Hn[j], "d": float(dn[j]), "left": None, "right": None})
            left, right = [], []
            for (r, V), lm, rm in zip(pieces, left_mask, right_mask):
                if lm and rm:
                    Vl, Vr = clip(V, Hn[j], dn[j], eps), clip(V, -Hn[j], -dn[j], eps)
                    if Vl is not None:
                        left.append((r, Vl))
                    if Vr is not None:
                        right.append((r, Vr))
                elif lm:
                    left.append((r, V))
                elif rm:
                    right.append((r, V))
            stack.append((right, ref, "right", depth + 1))
            stack.append((left, ref, "left", depth + 1))
        if parent is None:
            result["root"] = ref
        else:
            nodes[parent][side] = ref
    return {"root": result["root"], "nodes": nodes, "leaves": leaves, "depth": max_depth,
            "eps": eps, "planes": len(planes)}


def _best_split(pieces, region_planes, Hn, dn, eps):
    cand = np.unique(np.concatenate([region_planes[r] for r, _ in pieces]))
    limit = MAX_CANDIDATES if len(pieces) <= BIG_NODE else MAX_CANDIDATES // 4
    if len(cand) > limit:
        cand = cand[np.unique(np.linspace(0, len(cand) - 1, limit).round().astype(int))]
    VT = np.vstack([P for _, P in pieces]).T
    starts = np.cumsum([0] + [len(P) for _, P in pieces[:-1]])
    best = None
    for k in range(0, len(cand), CHUNK):
        c = cand[k:k + CHUNK]
        S = Hn[c] @ VT - dn[c][:, None]                       # (candidates, vertices)
        lmask = (np.minimum.reduceat(S, starts, axis=1) < -eps).T
        rmask = (np.maximum.reduceat(S, starts, axis=1) > eps).T
        nl, nr = lmask.sum(axis=0), rmask.sum(axis=0)
        worst, total = np.maximum(nl, nr), nl + nr
        valid = (nl > 0) & (nr > 0)
        if not valid.any():
            continue
        order = np.lexsort((c, total, worst))
        i = next(i for i in order if valid[i])
        key = (int(worst[i]), int(total[i]), int(c[i]))
        if best is None or key < best[0]:
            best = (key, int(c[i]), lmask[:, i].copy(), rmask[:, i].copy())
    if best is None or best[0][0] >= len(pieces):
        return None
    return best[1], best[2], best[3]


def tree_locate(tree, regions, x, tol):
    """Python mirror of the generated C point location: region index or -1."""
    x = np.asarray(x, float)
    ref = tree["root"]
    while ref >= 0:
        node = tree["nodes"][ref]
        ref = node["left"] if float(np.dot(node["h"], x)) - node["d"] <= 0.0 else node["right"]
    for r in tree["leaves"][-ref - 1]:
        A, b = regions[r]
        if np.all(np.asarray(A) @ x - np.asarray(b) <= tol):
            return r
    return -1


def linear_locate(regions, x, tol):
    """Reference: the first region containing x within tol, or -1."""
    x = np.asarray(x, float)
    for r, (A, b) in enumerate(regions):
        if np.all(np.asarray(A) @ x - np.asarray(b) <= tol):
            return r
    return -1
