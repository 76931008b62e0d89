"""The law table of an eMPC partition (issue 14 item 1): merged first-input laws, labels, and the
law tree (design/empc/law_tree.py). No value function is stored: kappa2's closed-loop terminal cost
needs only the laws online (design/empc/closed_loop.py).

    law_table(regions) -> dict  (stored and read by design/empc/artifact.py, empc_table_of)

``regions`` are design.mpqp.partition.CriticalRegion objects (or anything with A, b, F, g), in the
partition's order. Merging tolerance: two laws are one when (F, g) agree to
LAW_TOL x scale coefficient by coefficient (scale = max(1, |b|_inf) of the region data to 3
significant digits: not on noise), linked in chains (design/empc/clusters.py: no grid whose lines
noise could straddle); the stored law is the one of the group's first region (in partition order),
so the stored law equals every member's to LAW_TOL scale and each region's own law to rounding for
the first member. READINGS "Issue 14", R14.6.
"""
from __future__ import annotations

import numpy as np

from design.empc.clusters import group
from design.empc.law_tree import build_law_tree, walk
from design.errors import DesignError

LAW_TOL = 1e-10        # relative: far below the published membership tolerance 1e-9, far above BLAS noise
STORE_DIGITS = 13      # stored law coefficients: significant digits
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


def law_table(regions):
    """Merged laws, labels (one per law) and tree of ``regions``."""
    scale = float(f"{max(1.0, max(float(np.abs(r.b).max()) for r in regions)):.3g}")    # canonical: not on noise
    nu, nx = np.asarray(regions[0].F).shape
    law_of, law_first = _group([np.concatenate([np.ravel(r.F), np.ravel(r.g)]) for r in regions],
                               LAW_TOL * scale)
    tree = build_law_tree([(r.A, r.b) for r in regions], list(law_of), scale)
    label_law = list(range(len(law_first))) + [-1]          # the last label: outside
    floor = NOISE_FLOOR * scale
    laws = np.array([np.concatenate([_stored(regions[i].F, floor), _stored(regions[i].g, floor)]) for i in law_first])
    return {"nx": nx, "nu": nu, "scale": scale, "n_regions": len(regions),
            "law_F": laws[:, :nu * nx], "law_g": laws[:, nu * nx:], "label_law": label_law,
            "region_law": law_of, "tree": tree}


def scale_of(table):
    """a of a law table (u = a k(x/a) of its stored normalized table; 1.0: the table as stored)."""
    a = float(table.get("scale_a", 1.0))
    if not (np.isfinite(a) and a > 0):
        raise DesignError(f"law table: scale_a must be finite and > 0, got {a!r}")
    return a


def scaled_table(table):
    """The table of u = a k(x/a) written out (scale_a = 1): planes h.x <= a d, box and eps times a,
    laws (F, a g), with a = table["scale_a"] (READINGS S13.1); the table itself when a = 1."""
    a = scale_of(table)
    if a == 1.0:
        return table
    tree = dict(table["tree"], planes_d=a * np.asarray(table["tree"]["planes_d"]),
                box_lo=a * np.asarray(table["tree"]["box_lo"]), box_hi=a * np.asarray(table["tree"]["box_hi"]),
                eps=a * table["tree"]["eps"])
    return dict(table, scale_a=1.0, law_g=a * np.asarray(table["law_g"]), tree=tree)


def table_evaluate(table, X, walker=None):
    """Python reference of the C evaluation: (law index or -1 outside, u0 (k x nu, NaN outside))
    for states X (k x nx). A table with scale_a = a evaluates u = a k(x/a) as the C does: planes
    h.x <= a d, u0 = F x + a g (READINGS S13.1). ``walker``: a design.empc.law_tree.StartGrid of
    this table (the same labels as walk, faster on large batches)."""
    X = np.atleast_2d(np.asarray(X, float))
    a = scale_of(table)
    lab = walk(table["tree"], X, a) if walker is None else walker(X)
    law = np.asarray(table["label_law"])[lab]
    nu, nx = table["nu"], table["nx"]
    F = np.asarray(table["law_F"]).reshape(-1, nu, nx)
    g = np.asarray(table["law_g"]).reshape(-1, nu)
    u = np.full((len(X), nu), np.nan)
    ok = law >= 0
    u[ok] = np.einsum("kij,kj->ki", F[law[ok]], X[ok]) + a * g[law[ok]]
    return law, u


def table_mu(table, axes, E):
    """mu (p x 2) of the eMPC law table on e1..e4 of states E (p x >= 4) and a found flag (both
    blocks inside): "separable" applies the one-axis table to (e1, e3) and (e2, e4) (5.42-5.43)."""
    E = np.atleast_2d(np.asarray(E, float))
    if axes == "separable":
        law1, u1 = table_evaluate(table, E[:, [0, 2]])
        law2, u2 = table_evaluate(table, E[:, [1, 3]])
        return np.column_stack([u1[:, 0], u2[:, 0]]), (law1 >= 0) & (law2 >= 0)
    law, u = table_evaluate(table, E[:, :4])
    return u, law >= 0
