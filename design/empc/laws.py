"""The law table of an eMPC partition (issue 14 item 1): merged first-input laws, value pieces
where the published terminal cost needs them, labels, and the law tree (design/empc/law_tree.py).

    law_table(regions, with_value) -> dict (JSON-ready after ``table_json``)

``regions`` are design.mpqp.partition.CriticalRegion objects (or anything with A, b, F, g, H, f,
c), in the partition's order. Merging tolerance: two laws are one when (F, g) agree to
LAW_TOL x scale coefficient by coefficient (scale = max(1, |b|_inf) of the region data to 3
significant digits: not on noise), linked in
chains (design/empc/clusters.py: no grid whose lines noise could straddle); the stored law is the one of the group's first region (in partition order),
so the stored law equals every member's to LAW_TOL scale and each region's own law to rounding for
the first member. Value pieces (H, f, c) merge the same way to ``value_tol`` = VALUE_TOL x
max(scale^2, largest |coefficient| of the pieces): relative to the coefficients, which reach 1e4-1e6
with rounding noise ~1e-15 of that (VALUE_TOL x scale^2 alone was at the noise). READINGS "Issue 14".
"""
from __future__ import annotations

import numpy as np

from design.empc.clusters import group
from design.empc.law_tree import build_law_tree, walk

LAW_TOL = 1e-10        # relative: far below the published membership tolerance 1e-9, far above BLAS noise
VALUE_TOL = 1e-10
STORE_DIGITS = 13      # stored law and piece coefficients: significant digits
NOISE_FLOOR = 1e-14    # relative: stored coefficients below this x scale are 0 (rounding noise)


def _stored(v, floor):
    """13 significant digits; entries below ``floor`` (far below the tolerance) are rounding noise
    of a zero coefficient (e.g. F of a saturated region) and stored as 0."""
    v = np.asarray(v, float).ravel()
    return np.array([0.0 if abs(x) < floor else float(f"{x:.{STORE_DIGITS}g}") + 0.0 for x in v])


def _group(items, tol):
    """(index of each item's group, first item of each group): groups of items that agree to
    ``tol`` (design/empc/clusters.py), numbered in the order of their smallest member."""
    of, first = group(np.array([np.asarray(v, float).ravel() for v in items]), tol)
    return of.tolist(), first


def upper(H):
    """Upper triangle of a symmetric matrix, row by row."""
    H = np.asarray(H, float)
    n = H.shape[0]
    return np.array([0.5 * (H[i, j] + H[j, i]) for i in range(n) for j in range(i, n)])


def law_table(regions, with_value):
    """Merged laws, value pieces (if ``with_value``), labels and tree of ``regions``."""
    scale = float(f"{max(1.0, max(float(np.abs(r.b).max()) for r in regions)):.3g}")    # canonical: not on noise
    nu, nx = np.asarray(regions[0].F).shape
    law_of, law_first = _group([np.concatenate([np.ravel(r.F), np.ravel(r.g)]) for r in regions],
                               LAW_TOL * scale)
    if with_value:
        pieces = [np.concatenate([upper(r.H), np.ravel(r.f), [r.c]]) for r in regions]
        value_tol = VALUE_TOL * max(scale * scale, max(float(np.abs(v).max()) for v in pieces))
        value_tol = float(f"{value_tol:.3g}")           # canonical (not on noise)
        piece_of, piece_first = _group(pieces, value_tol)
        pairs = sorted(set(zip(law_of, piece_of)))
        label_num = {p: i for i, p in enumerate(pairs)}
        labels = [label_num[p] for p in zip(law_of, piece_of)]
        label_law, label_piece = [p[0] for p in pairs], [p[1] for p in pairs]
    else:
        piece_first, labels = [], list(law_of)
        label_law, label_piece = list(range(len(law_first))), []
    tree = build_law_tree([(r.A, r.b) for r in regions], labels, scale)
    label_law.append(-1)                       # the outside label
    if with_value:
        label_piece.append(-1)
    floor = NOISE_FLOOR * scale
    laws = np.array([np.concatenate([_stored(regions[i].F, floor), _stored(regions[i].g, floor)]) for i in law_first])
    out = {"nx": nx, "nu": nu, "scale": scale, "n_regions": len(regions),
           "law_F": laws[:, :nu * nx], "law_g": laws[:, nu * nx:], "label_law": label_law,
           "label_piece": label_piece, "region_law": law_of, "tree": tree}
    if with_value:
        out["piece_H"] = np.array([_stored(upper(regions[i].H), floor) for i in piece_first])
        out["piece_f"] = np.array([_stored(regions[i].f, floor * scale) for i in piece_first])
        out["piece_c"] = np.array([_stored([regions[i].c], floor * scale * scale)[0] for i in piece_first])
        out["region_piece"] = piece_of
        out["value_tol"] = value_tol
    return out


def table_evaluate(table, X):
    """Python reference of the C evaluation: (law index or -1 outside, u0 (k x nu, NaN outside),
    value piece index or -1 (with_value tables only)) for states X (k x nx)."""
    X = np.atleast_2d(np.asarray(X, float))
    lab = walk(table["tree"], X)
    law = np.asarray(table["label_law"])[lab]
    nu, nx = table["nu"], table["nx"]
    F = np.asarray(table["law_F"]).reshape(-1, nu, nx)
    g = np.asarray(table["law_g"]).reshape(-1, nu)
    u = np.full((len(X), nu), np.nan)
    ok = law >= 0
    u[ok] = np.einsum("kij,kj->ki", F[law[ok]], X[ok]) + g[law[ok]]
    piece = np.asarray(table["label_piece"])[lab] if table["label_piece"] else np.full(len(X), -1)
    return law, u, piece
