"""Synthetic upstream artifacts for the code generator's tests and benchmarks, used until (and
besides) the real kappa1.json, kappa2.json and empc_partition.json of a case exist.

* ``voronoi_partition``: a piecewise-affine law on the Voronoi cells of random points in a box
  (non-redundant unit-norm rows, shared facets like a real critical-region partition), as regions
  (``voronoi_regions``) and as the law partition of empc_partition.json.
* ``kappa1_fixture`` / ``kappa2_fixture``: terminal ingredients in the agreed format
  (design/terminal.py) with random positive definite matrices.
All are deterministic functions of their seed.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import Voronoi

from design.empc.pieces import region_vertices


def _spd(rng, n, scale=1.0):
    A = rng.normal(size=(n, n))
    return scale * (A @ A.T + n * np.eye(n)) / n


def voronoi_regions(nx, cells, seed=0, box=None):
    """(regions [CriticalRegion], problem JSON, axes): ``cells`` Voronoi regions of random points in
    ``box`` with random laws and value pieces."""
    from design.mpqp.partition import CriticalRegion
    rng = np.random.default_rng(seed)
    nu = 1 if nx == 2 else 2
    box = np.asarray(box if box is not None else ([5.0, 1.5] if nx == 2 else [5.0, 5.0, 1.5, 1.5]), float)
    pts = rng.uniform(-box, box, size=(cells, nx))
    vor = Voronoi(pts)
    nbrs = [set() for _ in range(cells)]
    for i, j in vor.ridge_points:
        nbrs[i].add(int(j))
        nbrs[j].add(int(i))
    regions = []
    for i in range(cells):
        # in n > 2, Qhull's ridge list may miss a neighbour (the cells then overlap): take every
        # bisector there and keep the facet rows below
        near = sorted(nbrs[i]) if nx == 2 else [j for j in range(cells) if j != i]
        rows = [((pts[j] - pts[i]), (pts[j] @ pts[j] - pts[i] @ pts[i]) / 2) for j in near]
        rows += [(s * np.eye(nx)[k], box[k]) for k in range(nx) for s in (1.0, -1.0)]
        A = np.array([r[0] / np.linalg.norm(r[0]) for r in rows])
        b = np.array([r[1] / np.linalg.norm(r[0]) for r in rows])
        V = region_vertices(A, b, float(box.max()))
        tight = np.abs(V @ A.T - b) <= 1e-9 * box.max()
        keep = tight.sum(axis=0) >= nx                # facet rows only
        A, b = A[keep], b[keep]
        F = rng.normal(size=(nu, nx)) * 0.1
        g = rng.normal(size=nu) * 0.01
        H = _spd(rng, nx)
        regions.append(CriticalRegion(A, b, F, g, H, rng.normal(size=nx) * 0.1, float(rng.uniform(0, 1)), ()))
    dt = 0.1
    if nx == 2:
        A_sys, B_sys = [[1.0, dt], [0.0, 1.0]], [[0.0], [dt]]
    else:
        A_sys = (np.eye(4) + dt * np.eye(4, k=2)).tolist()
        B_sys = [[0.0, 0.0], [0.0, 0.0], [dt, 0.0], [0.0, dt]]
    box_A = np.vstack([np.eye(nx), -np.eye(nx)])
    box_b = np.concatenate([box, box])
    problem = {"A": A_sys, "B": B_sys, "Q": np.eye(nx).tolist(), "R": (10 * np.eye(nu)).tolist(),
               "P": np.eye(nx).tolist(), "horizon": 10,
               "state_constraints": {"A": box_A.tolist(), "b": box_b.tolist()},
               "input_constraints": {"A": np.vstack([np.eye(nu), -np.eye(nu)]).tolist(),
                                     "b": [0.05] * (2 * nu)},
               "terminal_set": {"A": box_A.tolist(), "b": box_b.tolist()}}
    return regions, problem, "separable" if nx == 2 else "coupled"


def voronoi_partition(nx, cells, seed=0, box=None, provenance=None, table=None):
    """empc_partition.json (design/empc/artifact.py) of the law table of ``voronoi_regions``
    (``table``: that law table when the caller has built it already, e.g. a test's session fixture)."""
    from design import TOOL_VERSION
    from design.artifacts import jsonable
    from design.empc.artifact import partition_json
    from design.empc.laws import law_table
    regions, problem, axes = voronoi_regions(nx, cells, seed, box)
    prov = provenance if provenance is not None else {"inputs_sha256": "synthetic", "tool_version": TOOL_VERSION}
    table = law_table(regions) if table is None else table
    out = partition_json(axes, {"kind": "own", "scale": None}, problem, table, prov)
    return dict(jsonable(out), synthetic=f"voronoi_partition(nx={nx}, cells={cells}, seed={seed})")


def kappa1_fixture(provenance, seed=1):
    rng = np.random.default_rng(seed)
    P = _spd(rng, 5, 2.0)
    return {"stage": "kappa1", "synthetic": True,
            "terminal_cost": {"W": _spd(rng, 5).tolist(), "e5_abs": 0.0,
                              "e5_poly": [float(rng.uniform(0, 2)), float(rng.normal()), float(rng.uniform(0, 1))]},
            "terminal_set": {"kind": "ellipsoid", "P": P.tolist(), "beta": 0.5},
            "K": (rng.normal(size=(3, 5)) * 0.3).tolist(), "P": P.tolist(), "max_accel": 0.0,
            "provenance": provenance}


def kappa2_fixture(provenance, seed=2, sides=8):
    rng = np.random.default_rng(seed)
    ang = 2 * np.pi * np.arange(sides) / sides
    # position-velocity polytope: a polygon in (e1, e2) times a box in (e3, e4)
    A = [[np.cos(a), np.sin(a), 0.0, 0.0] for a in ang]
    b = [2.0] * sides
    A += [[0, 0, 1, 0], [0, 0, -1, 0], [0, 0, 0, 1], [0, 0, 0, -1]]
    b += [0.7, 0.7, 0.9, 0.9]
    return {"stage": "kappa2", "synthetic": True,
            "terminal_cost": {"W": _spd(rng, 5).tolist(), "e5_abs": float(rng.uniform(0, 1)),
                              "e5_poly": [float(rng.uniform(0, 2)), float(rng.normal()), float(rng.uniform(0, 1))]},
            "terminal_set": {"kind": "polytope_interval", "A": A, "b": b, "e5_max": 0.13},
            # the layout of design/kappa2.py's kappa2.json
            "P_bar": {"matrix": _spd(rng, 4).tolist()}, "weights": {"k_w": 0.1},
            "cylinder": {"u3_max": 0.2, "r_empc": 0.05}, "provenance": provenance}
