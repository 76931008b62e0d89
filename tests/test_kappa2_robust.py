"""kappa2 on layouts it was not tuned for (READINGS "Issue 15 (lead: new-user trial on random
layouts)", K2.13-K2.14): the P_bar LP when HiGHS breaks down, the certificate's tolerance."""
import numpy as np
import pytest
from scipy.optimize import OptimizeResult

from design.errors import DesignError
from design.kappa2 import cost as kcost
from design.kappa2.cost import design_P_bar
from design.kappa2.regions import RegionSet
from design.kappa2.stage import empc_problem

QS, LAM = np.eye(2), 2.1


@pytest.fixture(scope="module")
def axis_problem():
    """A 2-state eMPC (5.42) of horizon 1 (55 regions, ~0.1 s)."""
    from design.mpqp.explorer import solve_mpqp
    prob, _ = empc_problem(0.1, np.eye(4), 10 * np.eye(2), (5.0, 5.0, 1.5, 1.5), 4, 0.02, 1, "separable")
    return prob, RegionSet.from_regions(solve_mpqp(prob).regions)


def _breaking_highs(monkeypatch, methods, answer=None):
    """linprog that, for `methods`, stops as HiGHS 1.12 did on hexagon_c2 with 3 sides (status 4,
    "HiGHS Status 0: Not Set") or, with `answer`, returns answer(x) as optimal."""
    real = kcost.linprog

    def fake(*args, method="highs", **kw):
        res = real(*args, method=method, **kw)
        if method not in methods:
            return res
        if answer is not None:
            return OptimizeResult(status=0, x=answer(res.x), message="faked optimal", success=True)
        return OptimizeResult(status=4, x=None, message="(HiGHS Status 0: Not Set)", success=False)
    monkeypatch.setattr(kcost, "linprog", fake)


def test_P_bar_lp_recovers_when_highs_breaks_down(axis_problem, monkeypatch):
    prob, rs = axis_problem
    ref = design_P_bar(rs, prob.A, prob.B, QS, LAM)["P_bar"]
    _breaking_highs(monkeypatch, {"highs"})
    pb = design_P_bar(rs, prob.A, prob.B, QS, LAM)
    assert np.allclose(pb["P_bar"], ref, rtol=1e-8, atol=0.0)
    assert all(v["min"] >= 0 and v["min_with_margin"] >= 0 for v in pb["certificate"].values())


def test_P_bar_lp_without_answer_is_an_error(axis_problem, monkeypatch):
    prob, rs = axis_problem
    _breaking_highs(monkeypatch, {"highs", "highs-ds", "highs-ipm"})
    with pytest.raises(DesignError, match="not solved: dual simplex.*Not Set.*equilibrated.*interior point"):
        design_P_bar(rs, prob.A, prob.B, QS, LAM)


def test_P_bar_lp_inaccurate_answer_is_an_error(axis_problem, monkeypatch):
    prob, rs = axis_problem
    _breaking_highs(monkeypatch, {"highs", "highs-ds", "highs-ipm"}, answer=lambda x: 0.999 * x)
    with pytest.raises(DesignError, match="inaccurate"):
        design_P_bar(rs, prob.A, prob.B, QS, LAM)


def test_P_bar_lp_inaccurate_first_answer_is_solved_again(axis_problem, monkeypatch):
    prob, rs = axis_problem
    ref = design_P_bar(rs, prob.A, prob.B, QS, LAM)["P_bar"]
    _breaking_highs(monkeypatch, {"highs"}, answer=lambda x: 0.999 * x)
    assert np.allclose(design_P_bar(rs, prob.A, prob.B, QS, LAM)["P_bar"], ref, rtol=1e-8, atol=0.0)


def test_law_tree_piece_where_qhull_fails_as_given():
    """A 4-D piece of hexagon_c2's law tree (6 sides): Qhull fails on it as given and with Q12
    (READINGS K2.15); centred and scaled it has the same hull."""
    from pathlib import Path
    from scipy.spatial import ConvexHull
    from design.empc.pieces import clip_points
    P = np.loadtxt(Path(__file__).parent / "data" / "law_tree_piece_4d.txt")
    V = clip_points(P, np.array([1.0, 0.0, 0.0, 0.0]), 1.0, 1e-11)      # the plane cuts nothing
    ref = ConvexHull(P, qhull_options="Qbb")                             # ~ a hull that works here
    assert ConvexHull(V, qhull_options="Qbb").volume == pytest.approx(ref.volume, rel=1e-9)
    assert np.all(P @ ref.equations[:, :4].T + ref.equations[:, 4] <= 1e-12)
    assert set(map(tuple, P[ref.vertices])) <= set(map(tuple, V))
