"""Grouping of coefficient vectors that agree to a tolerance (issue 14 item 5): the merged laws
(laws.py) and the canonical facet planes (law_tree.py).

Rounding to a grid makes a group depend on which side of a grid line rounding noise puts a value
(a value within the noise of a grid line flips its key): the partition recomputed on another BLAS
kernel then gets other groups. Here two vectors are in one group when they are linked by a chain of
vectors each within ``tol`` of the next (max norm; single linkage): the groups then change only
when two *different* values lie within ``tol`` of each other (then they are one group by
definition of the tolerance) or noise spans ``tol`` — never by where the grid lines fall. Groups
are numbered in the lexicographic order of their smallest members compared with tolerance
(coordinates that agree to ``tol`` count as equal, ``_tolerant_rank``), so noise in a coordinate on
which two groups agree (e.g. F = 0 of the two saturated laws u0 = +-u_max) cannot decide their order.
"""
from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree


def group(points, tol):
    """(group of each row of ``points`` (k x d), index of each group's first row (smallest row
    index)), groups numbered as described in the module docstring.
    Rows are first collapsed on a grid of tol / 1000 (many regions share a law or a plane: their
    copies differ by noise only), which moves a link distance by at most tol / 1000."""
    P = np.asarray(points, float)
    k = len(P)
    if k == 0:
        return np.zeros(0, dtype=np.int64), []
    fine = tol * 1e-3
    U, inverse = np.unique(np.round(P / fine), axis=0, return_inverse=True)
    inverse = inverse.ravel()
    pairs = cKDTree(U * fine).query_pairs(tol, p=np.inf, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(U), len(U)))
    _, comp = connected_components(graph, directed=False)     # U is in lexicographic order
    rep = np.full(comp.max() + 1, len(U), dtype=np.int64)
    np.minimum.at(rep, comp, np.arange(len(U)))            # each group's smallest member
    ranks = [_tolerant_rank(c, tol) for c in (U[rep] * fine).T]
    number = np.empty_like(rep)
    number[np.lexsort(ranks[::-1])] = np.arange(len(rep))
    of = number[comp[inverse]]
    first = np.full(len(rep), k, dtype=np.int64)
    np.minimum.at(first, of, np.arange(k))
    return of, first.tolist()


def _tolerant_rank(v, tol):
    """Rank of each value of ``v`` with values linked by gaps <= tol counted as equal (sorted,
    split where the gap exceeds tol): orders groups coordinate by coordinate without letting the
    noise of a coordinate on which they agree decide."""
    order = np.argsort(v, kind="stable")
    step = np.concatenate([[0], (np.diff(v[order]) > tol).astype(np.int64)])
    rank = np.empty(len(v), dtype=np.int64)
    rank[order] = np.cumsum(step)
    return rank
