"""Issue 14 item 5: the eMPC design does not depend on the BLAS kernel or its thread count.

A small but ill-conditioned mpQP (Appendix B's one-axis eMPC at N = 10 with appendix_b's input
bound: active sets of up to 10 rows pinning every input, multipliers ~1e5 where the inputs are
O(1)) is solved, and its law table built, in three processes: default OpenBLAS kernel, the
Prescott kernel (no FMA, other blocking) and two BLAS threads. Before the fix the region data
moved by ~1e-9 relative between these and the merged laws and tree changed; now the active sets,
their order, the merged laws, value pieces, labels and the tree must be identical, and the region
data agree to near double rounding (READINGS R14.5). The bench target `make check-repro` does the
same for the committed cases end to end (`pipeline.py check`).
"""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
WORKER = r"""
import json, sys
import numpy as np
from design.empc.laws import law_table
from design.mpqp.explorer import solve_mpqp
from design.mpqp.problems import one_axis_problem
part = solve_mpqp(one_axis_problem(10, u_max=0.0581454360523987))
table = law_table(part.regions)
regions = [{"S": list(r.active_set), **{k: np.ravel(getattr(r, k)).tolist() for k in ("A", "b", "F", "g", "H", "f")},
            "c": float(r.c)} for r in part.regions]
json.dump({"regions": regions, "table": table}, sys.stdout, default=lambda v: np.asarray(v).tolist())
"""
VARIANTS = {"default": {}, "prescott": {"OPENBLAS_CORETYPE": "Prescott"}, "threads2": {"OPENBLAS_NUM_THREADS": "2"}}
DISCRETE = ("nx", "nu", "n_regions", "label_law", "region_law")
TREE_DISCRETE = ("node_plane", "node_left", "node_right", "root", "depth", "n_labels", "outside_label",
                 "candidate_planes")
REL = 1e-12          # region data: near double rounding (the fix gives ~1e-15; before it ~1e-9)


def _solve(env):
    base = {k: v for k, v in os.environ.items() if not k.startswith("OPENBLAS_")}
    full = {**base, "OPENBLAS_NUM_THREADS": "1", **env, "PYTHONPATH": str(ROOT)}
    res = subprocess.run([sys.executable, "-c", WORKER], env=full, cwd=ROOT, capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout)


# three whole processes, each solving and tabulating the N = 10 partition on another BLAS kernel:
# end to end, run by `make test` (pytest.ini); the solver and the law table have their unit tests
KERNELS = pytest.mark.integration


@pytest.fixture(scope="module")
def runs():
    """The three processes, two at a time (2 cores; each is single-threaded but threads2)."""
    from concurrent.futures import ThreadPoolExecutor
    with ThreadPoolExecutor(2) as pool:
        return dict(zip(VARIANTS, pool.map(_solve, VARIANTS.values())))


@KERNELS
@pytest.mark.parametrize("variant", ["prescott", "threads2"])
def test_same_partition_on_every_kernel(runs, variant):
    ref, other = runs["default"]["regions"], runs[variant]["regions"]
    assert [r["S"] for r in other] == [r["S"] for r in ref]          # active sets and their order
    assert max(len(r["S"]) for r in ref) == 10                       # the ill-conditioned sets are there
    for r, o in zip(ref, other):
        for k in ("A", "b", "F", "g", "H", "f", "c"):
            a, b = np.asarray(r[k]), np.asarray(o[k])
            assert np.max(np.abs(a - b), initial=0.0) <= REL * max(1.0, np.max(np.abs(a), initial=0.0)), (r["S"], k)


@KERNELS
@pytest.mark.parametrize("variant", ["prescott", "threads2"])
def test_same_law_table_on_every_kernel(runs, variant):
    ref, other = runs["default"]["table"], runs[variant]["table"]
    for k in DISCRETE:
        assert ref[k] == other[k], k
    for k in TREE_DISCRETE:
        assert ref["tree"][k] == other["tree"][k], k
    for k in ("scale",):
        assert ref[k] == other[k], k                                  # canonical: the same number
    for k in ("box_lo", "box_hi", "eps"):
        assert ref["tree"][k] == other["tree"][k], k
    # stored digits (13 for laws, 12 for planes): the noise can flip a last digit only
    for k in ("law_F", "law_g"):
        np.testing.assert_allclose(other[k], ref[k], rtol=1e-12, atol=0, err_msg=k)
    for k in ("planes_h", "planes_d"):
        np.testing.assert_allclose(other["tree"][k], ref["tree"][k], rtol=0, atol=2e-12 * ref["scale"], err_msg=k)


def test_canonical_eigenvectors_of_a_repeated_eigenvalue():
    """kappa1's extreme directions (the S-procedure's tangent points) come from an eigenspace of a
    repeated eigenvalue, where eigh's basis is arbitrary: a 1e-15 perturbation (what another BLAS
    kernel does to P) turns it, the canonical basis does not move."""
    from design.kappa1.eigen import canonical_eigenvectors
    rng = np.random.default_rng(4)
    Q, _ = np.linalg.qr(rng.normal(size=(5, 5)))
    S = Q @ np.diag([1.0, 1.0, 2.0, 3.0, 3.0]) @ Q.T
    w, V = canonical_eigenvectors(S)
    assert np.allclose(S @ V, V * w, atol=1e-12) and np.allclose(V.T @ V, np.eye(5), atol=1e-12)
    moved = 0.0
    for _ in range(20):
        E = rng.normal(size=(5, 5)) * 1e-15
        _, V2 = canonical_eigenvectors(S + E + E.T)
        moved = max(moved, float(np.abs(V2 - V).max()))
    assert moved <= 1e-9, moved
