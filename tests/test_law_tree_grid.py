"""The law tree's StartGrid (design/empc/law_tree.py, issue 11 item 3): the walk from a cell's
parting node gives walk()'s label bit for bit, on states anywhere, on and next to the tree's planes,
on cell borders and outside the box, for a 2-D and a 4-D table and a scaled (normalized) one."""
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from design.codegen.synth import voronoi_regions  # noqa: E402
from design.empc.law_tree import StartGrid, walk  # noqa: E402
from design.empc.laws import law_table, table_evaluate  # noqa: E402


def _hard_states(tree, a, rng, n=20000):
    """Uniform in the widened box, on and within 1e-12..1e-6 of node planes, on grid-cell borders."""
    lo, hi = a * np.asarray(tree["box_lo"]), a * np.asarray(tree["box_hi"])
    H, d = np.asarray(tree["planes_h"]), a * np.asarray(tree["planes_d"])
    X = [rng.uniform(lo - 0.1 * (hi - lo), hi + 0.1 * (hi - lo), (n, len(lo)))]
    j = np.asarray(tree["node_plane"])[rng.integers(len(tree["node_plane"]), size=n)]
    P = rng.uniform(lo, hi, (n, len(lo)))
    on = P - ((np.einsum("ki,ki->k", H[j], P) - d[j]) / np.einsum("ki,ki->k", H[j], H[j]))[:, None] * H[j]
    step = rng.choice([0.0, 1e-12, -1e-12, 1e-9, -1e-9, 1e-6, -1e-6], n)[:, None] * float(np.max(hi - lo))
    X.append(on + step * H[j])
    return np.vstack(X)


@pytest.mark.parametrize("nx, cells, seed, a", [(2, 300, 7, 1.0), (2, 300, 7, 0.37), (4, 16, 8, 1.0)])
def test_start_grid_gives_the_walk_labels(nx, cells, seed, a):
    table = law_table(voronoi_regions(nx, cells, seed=seed)[0])
    tree = table["tree"]
    grid = StartGrid(tree, a, cells=64)
    rng = np.random.default_rng(seed)
    X = _hard_states(tree, a, rng)
    g = grid.cells
    lo, w = grid.lo[:2], grid.width
    border = rng.uniform(lo, lo + g * w, (2000, 2))
    border[:1000, 0] = lo[0] + rng.integers(0, g + 1, 1000) * w[0]      # on vertical cell borders
    border[1000:, 1] = lo[1] + rng.integers(0, g + 1, 1000) * w[1]
    if nx > 2:
        border = np.column_stack([border, rng.uniform(a * np.asarray(tree["box_lo"])[2:],
                                                      a * np.asarray(tree["box_hi"])[2:], (2000, nx - 2))])
    X = np.vstack([X, border, np.full((1, nx), np.nan)])
    want = walk(tree, X, a)
    assert np.array_equal(grid(X), want)
    if nx == 2:                                        # a head start: many cells are leaves already
        assert np.mean(grid.start < 0) > 0.2
    else:                                              # (the grid spans e3, e4 whole: nodes below the root)
        assert np.mean(grid.start != tree["root"]) > 0.2
    t = dict(table, scale_a=a)
    law_w, u_w = table_evaluate(t, X)
    law_g, u_g = table_evaluate(t, X, walker=grid)
    assert np.array_equal(law_w, law_g) and np.array_equal(u_w, u_g, equal_nan=True)
