"""The law table of an eMPC partition (issue 14 item 1): merged first-input laws, labels, and the
law tree (design/empc/law_tree.py). No value function is stored: kappa2's closed-loop terminal cost
needs only the laws online (design/empc/closed_loop.py).

    law_table(regions) -> dict;  empc_table_of(partition json) -> the same dict, cached

``regions`` are design.mpqp.partition.CriticalRegion objects (or anything with A, b, F, g), in the
partition's order. Merging tolerance: two laws are one when (F, g) agree to
LAW_TOL x scale coefficient by coefficient (scale = max(1, |b|_inf) of the region data), by keys
rounded to that grid; the stored law is the one of the group's first region (in partition order),
so the stored law equals every member's to LAW_TOL scale and each region's own law to rounding for
the first member. READINGS "Issue 14".
"""
from __future__ import annotations

import numpy as np

from design.empc.law_tree import build_law_tree, walk

LAW_TOL = 1e-10        # relative: far below the published membership tolerance 1e-9, far above BLAS noise
STORE_DIGITS = 13      # stored law coefficients: significant digits


def _key(v, tol):
    return tuple(np.round(np.asarray(v, float).ravel() / tol).astype(np.int64).tolist())


def _stored(v):
    return np.array([float(f"{x:.{STORE_DIGITS}g}") + 0.0 for x in np.asarray(v, float).ravel()])


def _group(items, tol):
    """(index of each item's group, first item of each group), groups numbered in sorted key order."""
    keys = [_key(v, tol) for v in items]
    first = {}
    for i, k in enumerate(keys):
        first.setdefault(k, i)
    order = sorted(first)
    num = {k: g for g, k in enumerate(order)}
    return [num[k] for k in keys], [first[k] for k in order]


def law_table(regions):
    """Merged laws, labels (one per law) and tree of ``regions``."""
    scale = max(1.0, max(float(np.abs(r.b).max()) for r in regions))
    nu, nx = np.asarray(regions[0].F).shape
    law_of, law_first = _group([np.concatenate([np.ravel(r.F), np.ravel(r.g)]) for r in regions],
                               LAW_TOL * scale)
    tree = build_law_tree([(r.A, r.b) for r in regions], list(law_of), scale)
    label_law = list(range(len(law_first))) + [-1]          # the last label: outside
    laws = np.array([np.concatenate([_stored(regions[i].F), _stored(regions[i].g)]) for i in law_first])
    return {"nx": nx, "nu": nu, "scale": scale, "n_regions": len(regions),
            "law_F": laws[:, :nu * nx], "law_g": laws[:, nu * nx:], "label_law": label_law,
            "region_law": law_of, "tree": tree}


def table_evaluate(table, X):
    """Python reference of the C evaluation: (law index or -1 outside, u0 (k x nu, NaN outside))
    for states X (k x nx)."""
    X = np.atleast_2d(np.asarray(X, float))
    lab = walk(table["tree"], X)
    law = np.asarray(table["label_law"])[lab]
    nu, nx = table["nu"], table["nx"]
    F = np.asarray(table["law_F"]).reshape(-1, nu, nx)
    g = np.asarray(table["law_g"]).reshape(-1, nu)
    u = np.full((len(X), nu), np.nan)
    ok = law >= 0
    u[ok] = np.einsum("kij,kj->ki", F[law[ok]], X[ok]) + g[law[ok]]
    return law, u


_TABLES = {}


def empc_table_of(partition):
    """The law table (``law_table``) of an empc_partition.json dict: the ONE
    place the online evaluators (design/empc/closed_loop.py, the codegen) obtain it. Today built from
    the partition's regions (cached by content); a compact partition JSON can carry it directly."""
    import hashlib
    import json
    from types import SimpleNamespace
    regions = partition["regions"]
    key = hashlib.sha256(json.dumps(regions).encode()).hexdigest()
    if key not in _TABLES:
        regs = [SimpleNamespace(**{k: np.asarray(r[k], float) for k in ("A", "b", "F", "g")}) for r in regions]
        for r in regs:
            r.F, r.b = np.atleast_2d(r.F), r.b.ravel()
        if len(_TABLES) >= 8:
            _TABLES.clear()
        _TABLES[key] = law_table(regs)
    return _TABLES[key]


def clear_tables():
    """Forget the memoised law tables (tests that rebuild one)."""
    _TABLES.clear()
