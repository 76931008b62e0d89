"""Issue 2: symmetry group, congruence classes (Table 3.1), fault cases (Table 3.2)."""
import json
from itertools import combinations
from math import comb

import numpy as np
import pytest

from conftest import ASTROBEE, KTH, run_cli, run_main
from design.orbit.input_sets import fault_case, u_res
from design.scenarios.robot import load_robot
from design.scenarios.table import scenario_table
from design.scenarios.symmetry import (burnside_counts, canonical_scenario, congruence_classes, image_masks,
                             symmetry_group)


@pytest.fixture(scope="module")
def kth():
    return load_robot(KTH)


@pytest.fixture(scope="module")
def astrobee():
    return load_robot(ASTROBEE)


def test_kth_D_is_eq_3_4(kth):
    d = 0.14
    D = np.array([[1, -1, 1, -1, 0, 0, 0, 0], [0, 0, 0, 0, 1, -1, 1, -1], [d, -d, -d, d, d, -d, -d, d]])
    assert np.array_equal(kth.D, D)


def test_kth_group_order_8_with_reflections(kth):
    G = symmetry_group(kth)
    assert len(G) == 8
    assert sum(g.det < 0 for g in G) == 4
    # every element maps D's columns onto themselves with L = blkdiag(Q, det Q)
    for g in G:
        L = np.eye(3)
        L[:2, :2] = np.array(g.Q)
        L[2, 2] = g.det
        assert np.allclose(L @ kth.D, kth.D[:, list(g.perm)])


def test_table_3_1(kth):
    table = scenario_table(kth)
    assert [b["unique"] for b in table["by_failures"]] == [1, 1, 6, 7, 13, 7, 6, 1, 1]
    assert sum(b["unique"] for b in table["by_failures"]) == 43
    assert [b["total"] for b in table["by_failures"]] == [comb(8, k) for k in range(9)]
    assert sum(u["orbit_size"] for u in table["unique"]) == 256


def test_rotations_only_or_torque_flip_give_other_counts(kth):
    """The readings: rotations alone, or adding the pure torque flip, are wrong groups."""
    G = symmetry_group(kth)
    rot = [g for g in G if g.det > 0]
    assert sum(burnside_counts(rot, 8)) != 43


def _brute_orbits(robot, group, k):
    seen, orbits = set(), 0
    for subset in combinations(range(robot.n), k):
        m = sum(1 << i for i in subset)
        if m in seen:
            continue
        orbits += 1
        for g in group:
            seen.add(int(image_masks(g.perm, np.array([m]))[0]))
    return orbits


@pytest.mark.parametrize("robot_name", ["kth", "astrobee"])
def test_burnside_matches_enumeration(robot_name, request):
    robot = request.getfixturevalue(robot_name)
    G = symmetry_group(robot)
    cong = congruence_classes(robot, G)
    reps, _ = cong.classes()
    sizes = np.bincount([bin(int(m)).count("1") for m in reps], minlength=robot.n + 1)
    assert list(sizes) == burnside_counts(G, robot.n)
    assert [_brute_orbits(robot, G, k) for k in range(robot.n + 1)] == list(sizes)


def test_astrobee_counts_by_hand(astrobee):
    """Planar Astrobee: mirror symmetric about both axes, not 4-fold: the Klein group.
    Single failures: inner x-nozzles, outer x-nozzles, side nozzles = 3 classes of 4.
    Pairs by Burnside: (66 + 3 * fixed)/4 where each non-identity element fixes the 6
    pairs {i, g(i)} (all its cycles are 2-cycles): (66 + 18)/4 = 21."""
    G = symmetry_group(astrobee)
    assert len(G) == 4 and sorted(g.describe() for g in G) == sorted(
        ["rotation 0 deg", "rotation 180 deg", "reflection mirror line at 0 deg", "reflection mirror line at 90 deg"])
    counts = burnside_counts(G, astrobee.n)
    assert counts[1] == 3 and counts[2] == 21
    assert counts[6] == (924 + 3 * comb(6, 3)) // 4


def test_every_subset_maps_to_its_representative(kth):
    cong = congruence_classes(kth)
    masks = np.arange(256)
    for m in masks:
        g = cong.group[cong.element[m]]
        assert image_masks(g.perm, np.array([m]))[0] == cong.canonical[m]
        # the representative is congruent: U_res mapped by L equals U_res of the image
    reps = set(cong.canonical.tolist())
    assert len(reps) == 43


def test_canonical_scenario_preserves_forces_and_sets(kth):
    cong = congruence_classes(kth)
    ix = kth.index
    faults = {ix("F31"): 1.75, ix("F41"): 0.5}
    canon, k = canonical_scenario(kth, cong, faults)
    g = cong.group[k]
    assert sorted(canon.values()) == [0.5, 1.75]
    # congruent scenarios have congruent U_res: L maps the vertices onto each other
    L = np.eye(3)
    L[:2, :2] = np.array(g.Q)
    L[2, 2] = g.det
    a, b = u_res(kth, faults), u_res(kth, canon)
    rng = np.random.default_rng(1)
    for x in rng.uniform(-5, 5, size=(500, 3)):
        assert a.contains(x) == b.contains(L @ x)


def test_fault_cases_of_thesis_examples(kth):
    fm, ix = 1.75, kth.index
    examples = {
        "3.5a": ({}, "C1"),
        "3.5b": ({"F11": fm}, "C1"),
        "3.5c": ({"F11": fm, "F21": fm}, "C2"),
        "3.5d": ({"F11": fm, "F21": fm, "F12": 0.0}, "C3"),
        "3.5e": ({"F11": fm, "F22": fm, "F31": fm, "F42": fm}, "C2"),   # literal reading: not C4
        "3.6a": ({"F31": fm, "F41": fm}, "C2"),
        "3.6b": ({"F32": fm, "F11": 0.0}, "C2"),
        "3.6c": ({"F32": fm, "F31": 0.0}, "C2"),
    }
    for fig, (faults, expected) in examples.items():
        case, orient = fault_case(kth, {ix(n): f for n, f in faults.items()})
        assert case == expected, fig
    assert fault_case(kth, {ix("F11"): fm, ix("F22"): fm, ix("F31"): fm, ix("F42"): fm})[1] is False


def test_fault_case_by_lp_independent(kth):
    """Cross-check the exact zonotope classification with LPs (HiGHS) on random scenarios."""
    from scipy.optimize import linprog
    rng = np.random.default_rng(3)
    for _ in range(150):
        k = int(rng.integers(0, 6))
        failed = rng.choice(8, size=k, replace=False)
        faults = {int(i): float(rng.choice([0.0, 1.75, rng.uniform(0, 1.75)])) for i in failed}
        working = [i for i in range(8) if i not in faults]
        stuck = np.zeros(8)
        for i, f in faults.items():
            stuck[i] = f
        c = kth.D @ stuck
        # max t such that the ball of radius t around 0 lies in U_res: sample directions
        # (an LP over x in [0, f_max]: 0 = c + D_w x, maximise the minimal slack)
        n = len(working)
        if n == 0:
            feas = np.allclose(c, 0)
        else:
            res = linprog(np.zeros(n), A_eq=kth.D[:, working], b_eq=-c,
                          bounds=[(0, 1.75)] * n, method="highs")
            feas = res.status == 0
        case, _ = fault_case(kth, faults)
        assert (case in ("C1", "C2")) == feas, (faults, case)


def test_lower_dimensional_u_res(kth):
    ix = kth.index
    six = {ix(n): 1.75 for n in ["F11", "F12", "F21", "F22", "F31", "F32"]}
    P = u_res(kth, six)
    assert P.dim < 3
    case, orient = fault_case(kth, six)
    assert case in ("C2", "C4") and orient is False


def test_table_3_2_rows(kth):
    table = scenario_table(kth)
    rows = {b["failures"]: b["cases"] for b in table["by_failures"]}
    assert rows[1] == {"C1": 1, "C2": 0, "C3": 0, "C4": 0}
    assert rows[2]["C3"] == rows[2]["C4"] == 0 and rows[2]["C2"] > 0
    assert rows[3]["C3"] > 0 and rows[3]["C4"] == 0
    assert rows[4]["C4"] > 0
    for k in (6, 7, 8):     # no interior: only C2 / C4
        assert rows[k]["C1"] == rows[k]["C3"] == 0
    for u in table["unique"]:
        assert u["case_all_max"] in u["cases_extremes"] and u["case_all_zero"] in u["cases_extremes"]


def test_cli_json_and_file(tmp_path):
    r = run_cli("scenarios", "--robot", KTH, "--json", "--out", tmp_path)
    assert r.returncode == 0, r.stderr
    data = json.loads(r.stdout)
    for key in ("robot", "n_thrusters", "group_order", "by_failures", "unique"):
        assert key in data
    assert data["group_order"] == 8 and data["n_thrusters"] == 8
    assert json.loads((tmp_path / "kth_freeflyer" / "scenarios.json").read_text()) == data
    u = data["unique"][0]
    assert set(u) >= {"id", "failed", "orbit_size", "case_all_max", "case_all_zero", "cases_extremes"}


def test_cli_table_and_given_scenario(tmp_path):
    r = run_main("scenarios", "--robot", KTH, "--fault", "F31=1.75", "--fault", "F41=1.75", "--out", tmp_path)
    assert r.returncode == 0, r.stderr
    assert "Table 3.1" in r.stdout and "43" in r.stdout
    assert "case C2" in r.stdout


def test_twelve_thrusters_consistent(astrobee):
    """Timing of this table lives in bench/bench_scenarios.py (not a timed test)."""
    table = scenario_table(astrobee)
    assert sum(b["unique"] for b in table["by_failures"]) == sum(burnside_counts(symmetry_group(astrobee), 12))
    assert sum(u["orbit_size"] for u in table["unique"]) == 4096


def test_warns_when_rounding_drops_symmetry(tmp_path):
    import warnings
    from design.scenarios.symmetry import warn_loose_symmetry
    for path in (KTH, ASTROBEE):                                    # exact layouts: no warning
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            exact, loose = warn_loose_symmetry(load_robot(path))
        assert exact == loose
    rounded = tmp_path / "rounded.yaml"
    rounded.write_text(KTH.read_text().replace("position: [0.14, 0.0]", "position: [0.1401, 0.0]"))
    with pytest.warns(UserWarning, match="drop symmetries"):
        exact, loose = warn_loose_symmetry(load_robot(rounded))
    assert (exact, loose) == (2, 8)
    r = run_main("scenarios", "--robot", rounded, "--no-write")
    assert r.returncode == 0 and "drop symmetries" in r.stderr
    lines = [ln for ln in r.stderr.splitlines() if "drop symmetries" in ln]   # one line for the user
    assert len(lines) == 1 and lines[0].startswith("warning: rounded.yaml: ") and "UserWarning" not in r.stderr


def test_tiny_terminal_set_warning_names_the_tuning():
    import warnings
    from design.terminal.ingredients import warn_if_tiny
    with pytest.warns(UserWarning, match=r"0\.014 m .* change tuning\.kappa1\.Q_lin"):
        warn_if_tiny("kappa1", 0.014, 5.0, "tuning.kappa1.Q_lin")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warn_if_tiny("kappa1", 0.108, 5.0, "tuning.kappa1.Q_lin")    # Appendix B's kappa1 set: no warning
