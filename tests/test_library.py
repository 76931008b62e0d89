"""Issue 13: fault library (counts, kinds, dispatch) and congruence of the designs."""
import json
from itertools import combinations, product

import numpy as np
import pytest

from conftest import APPENDIX_B, ASTROBEE, KTH, run_cli
from design.library.dispatch import (STUCK_TOL, DispatchedController, EntryController, dispatch)
from design.library.plan import plan_json, plan_library
from design.library.jobs import case_name
from design.orbit.orbit_model import plant_rhs, robot_state
from design.scenarios.robot import load_robot
from design.scenarios.symmetry import canonical_scenario, congruence_classes, symmetry_group

RADIUS = 0.5


@pytest.fixture(scope="module")
def robots():
    return {"kth": load_robot(KTH), "astrobee": load_robot(ASTROBEE)}


@pytest.fixture(scope="module")
def plans(robots):
    return {k: plan_library(r, 2, RADIUS) for k, r in robots.items()}


# ----------------------------------------------------------------- independent enumeration
def _isometries(robot, digits=9):
    """Brute force, without design/symmetry.py: every planar rotation/reflection taking thruster
    0's direction onto some thruster's direction, kept if it maps the multiset of (D column,
    f_max) onto itself. Returned as 3x3 L = blkdiag(Q, det Q)."""
    cols = [tuple(np.round(np.append(robot.D[:, i], robot.f_max[i]), digits)) for i in range(robot.n)]
    u0 = np.arctan2(robot.D[1, 0], robot.D[0, 0])
    out = []
    for j in range(robot.n):
        t = np.arctan2(robot.D[1, j], robot.D[0, j])
        for det in (1, -1):
            a = t - u0 if det == 1 else t + u0
            Q = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]) @ np.diag([1, det])
            L = np.diag([1.0, 1.0, float(det)])
            L[:2, :2] = Q
            image = sorted(tuple(np.round(np.append(L @ robot.D[:, i], robot.f_max[i]), digits)) + ()
                           for i in range(robot.n))
            if image == sorted(cols) and not any(np.allclose(L, M) for M in out):
                out.append(L)
    return out


def _independent_counts(robot, K, digits=9):
    """Scenarios and classes: a scenario is the multiset of (failed column, stuck force); two are
    congruent if some isometry maps one multiset onto the other."""
    Ls = _isometries(robot, digits)
    seen, classes, total = set(), 0, 0
    for k in range(K + 1):
        for failed in combinations(range(robot.n), k):
            for forces in product(*[(0.0, robot.f_max[i]) for i in failed]):
                total += 1
                key = lambda L: tuple(sorted(tuple(np.round(np.append(L @ robot.D[:, i], f), digits))
                                             for i, f in zip(failed, forces)))
                orbit = {key(L) for L in Ls}
                if not orbit & seen:
                    classes += 1
                seen |= orbit
    return len(Ls), total, classes


@pytest.mark.parametrize("name,K", [("kth", 2), ("kth", 3), ("astrobee", 2)])
def test_counts_agree_with_independent_enumeration(robots, name, K):
    robot = robots[name]
    plan = plan_library(robot, K, RADIUS)
    order, total, classes = _independent_counts(robot, K)
    assert (len(plan.group), plan.scenarios, len(plan.classes)) == (order, total, classes)
    assert sum(len(c.members) for c in plan.classes) == total


def test_kth_k2_kinds(plans):
    data = plan_json(plans["kth"])
    assert (data["group_order"], data["scenarios"], data["classes"]) == (8, 129, 22)
    for e in data["entries"]:
        assert e["kind"] == {"C1": "nominal", "C4": "uncontrollable"}.get(e["fault_case"], e["kind"])
        if e["kind"] == "micro_orbit":
            assert e["fault_case"] in ("C2", "C3") and e["orientation_controllable"]
    # Appendix B's scenario is micro_orbit, represented by F11 = F21 = F_max
    b = next(e for e in data["entries"] if e["failed"] == {"F11": 1.75, "F21": 1.75})
    assert b["kind"] == "micro_orbit" and b["members"] == 4
    m = next(m for m in b["member_scenarios"] if m["failed"] == {"F31": 1.75, "F41": 1.75})
    assert data["group"][m["element"]]["det"] == 1          # reached by a rotation (READINGS L2)
    assert data["kinds"]["micro_orbit"] == {"classes": 8, "scenarios": 56}


# ----------------------------------------------------------------- dispatch = `scenarios`
@pytest.mark.parametrize("name", ["kth", "astrobee"])
def test_dispatch_returns_the_class_scenarios_computes(robots, plans, name):
    robot, plan = robots[name], plans[name]
    lib = plan_json(plan)
    group = symmetry_group(robot)
    cong = congruence_classes(robot, group)
    for c in plan.classes:
        for m in c.members:
            faults = dict(m.faults)
            d = dispatch(lib, robot, faults)
            assert d.status == "ok"
            canon, _ = canonical_scenario(robot, cong, faults)
            rep = {robot.thrusters[i].name: f for i, f in sorted(canon.items())}
            assert d.entry["failed"] == rep
            # the element maps D's columns (L D[:, i] = D[:, perm[i]]) and the scenario onto rep
            iso = d.isometry
            L = np.eye(3)
            L[:2, :2], L[2, 2] = iso.Q, iso.det
            assert np.allclose(L @ robot.D, robot.D[:, list(iso.perm)], atol=1e-12)
            assert {robot.thrusters[iso.perm[i]].name: f for i, f in faults.items()} == rep
            if any(g.det > 0 and all(g.perm[i] == iso.perm[i] for i in faults) for g in group):
                assert iso.det == 1          # a rotation whenever one maps the scenario (READINGS L2)


def test_dispatch_stuck_force_status(robots, plans):
    robot, lib = robots["kth"], plan_json(plans["kth"])
    i, j, k = robot.index("F31"), robot.index("F41"), robot.index("F11")
    fm = robot.thrusters[i].f_max
    assert dispatch(lib, robot, {i: fm * (1 - 0.5 * STUCK_TOL), j: fm}).status == "ok"
    assert dispatch(lib, robot, {i: 0.5 * fm, j: fm}).status == "not_in_library"
    assert dispatch(lib, robot, {i: fm * (1 - 10 * STUCK_TOL), j: fm}).status == "not_in_library"
    assert dispatch(lib, robot, {i: float("nan"), j: fm}).status == "not_in_library"
    assert dispatch(lib, robot, {i: fm, j: fm, k: 0.0}).status == "not_in_library"     # 3 > K


def test_isometry_is_physics(robots, plans):
    """For every element (rotations and reflections): the robot's own dynamics under the
    dispatched commands are the representative's, mapped back (READINGS L2)."""
    robot = robots["kth"]
    lib = plan_json(plans["kth"])
    rng = np.random.default_rng(1)
    from design.library.dispatch import Isometry
    for g in lib["group"]:
        iso = Isometry.from_json(g)
        for _ in range(20):
            x, f_rep = rng.normal(size=6), rng.uniform(0, 1.75, robot.n)
            f_own = iso.forces_out(f_rep)
            own = plant_rhs(x, robot.D @ f_own, robot.mass, robot.inertia)
            rep = plant_rhs(iso.state_in(x), robot.D @ f_rep, robot.mass, robot.inertia)
            W = iso.W
            mapped = np.concatenate([W @ own[:2], [iso.det * own[2]], W @ own[3:5], [iso.det * own[5]]])
            assert np.allclose(mapped, rep, atol=1e-12), g


def test_bad_tuning_input_cli(tmp_path):
    r = run_cli("library", "--robot", KTH, "--max-failures", "1", "--set", "kappa2.k_w=2", "--out", tmp_path)
    assert r.returncode == 2 and "appendix_b.yaml: tuning.kappa2.k_w" in r.stderr
    assert not (tmp_path / "kth_freeflyer" / "library.json").exists()


# ----------------------------------------------------------------- congruence of the designs
def _direct(robot, faults, tuning, tmp, rep_folder):
    """The scenario designed directly as its own case: orbit and kappa1 stages and the cylinder
    (5.55). F31 = F41 = F_max (Appendix B) also runs the whole kappa2 stage, with its own eMPC
    partition; for the others the eMPC partition, a function of r_eMPC and the tuning alone, is
    the representative's (their r_eMPC are compared first)."""
    import yaml
    from design.artifacts import jsonable, write_json
    from design.case import load_case
    from design.kappa2.cylinder import InputGeometry, input_set_ucheck, max_volume_cylinder
    from design.kappa1.stage import kappa1_stage
    from design.kappa2.stage import kappa2_stage
    from design.orbit.stage import orbit_inputs, orbit_stage
    path = tmp / "direct.yaml"
    named_faults = {robot.thrusters[i].name: f for i, f in faults}
    path.write_text(yaml.safe_dump({"name": "direct", "robot": str(KTH), "tuning": tuning, "faults": named_faults}))
    case = load_case(path)
    vf = orbit_stage(case)
    k1 = kappa1_stage(case, {"orbit": vf})["kappa1.json"]
    up = orbit_inputs(vf, "kappa2")
    Abar, bbar = input_set_ucheck(up["A_U"], up["b_U"], up["M"], "adopted")
    cy = max_volume_cylinder(InputGeometry(Abar, bbar, up["omega0"], up["radius"], up["delta"],
                                           case.tuning.k_w), 1e-6)
    folder = tmp / "direct"
    write_json(folder / "virtual_fault.json", vf)
    if named_faults == {"F31": 1.75, "F41": 1.75}:
        for name, content in kappa2_stage(case, {"orbit": jsonable(vf)}).items():
            write_json(folder / name, content)
    else:
        from design.library.tables import resolve_shared     # the entry's shared table, inlined
        k2 = json.loads((rep_folder / "kappa2.json").read_text())     # congruent: the same k_w and
        write_json(folder / "kappa2.json", dict(k2, provenance=vf["provenance"]))   # table, this case's inputs
        part = rep_folder / "empc_partition.json"
        write_json(folder / "empc_partition.json", resolve_shared(json.loads(part.read_text()), part))
    return vf, k1, cy, folder, case


@pytest.mark.integration        # designs two library entries and the direct cases (pytest.ini)
def test_congruent_designs_agree(quick_library, robots, tmp_path):
    """>= 5 non-representative micro_orbit scenarios (F31 = F41 = F_max among them), designed
    directly, against the dispatched representative: F_virt, omega0, beta, r_eMPC up to the
    isometry, and the thruster commands of kappa_fb and of the eMPC terminal controller for
    1000 random robot states each, to 1e-9 relative."""
    plan, lib, tuning = quick_library
    robot = robots["kth"]
    libdata = plan_json(plan)
    rng = np.random.default_rng(13)
    checked, reflected = 0, []
    for c in plan.classes:
        name = case_name(robot, c.representative)
        folder = lib / "entries" / name
        if not (folder / "summary.json").exists():
            continue
        rep_summary = json.loads((folder / "summary.json").read_text())
        rep = EntryController(folder, robot)
        for m in c.members[1:]:
            d = dispatch(libdata, robot, dict(m.faults))
            if d.isometry.det < 0:
                reflected.append((m, d, rep_summary))
                continue                       # mirrored orbit sense, READINGS L2: below
            vf, k1, cy, dfolder, dcase = _direct(robot, m.faults, tuning, tmp_path, folder)
            v, rv = vf["virtual_fault"], rep_summary["virtual_fault"]
            assert np.allclose(d.isometry.body_force_out(rv["F_virt"]), v["F_virt"], rtol=1e-9, atol=1e-12)
            assert v["omega0"] == pytest.approx(rv["omega0"], rel=1e-9)
            assert k1["beta"] == pytest.approx(rep_summary["kappa1"]["beta"], rel=1e-9)
            assert cy["r_empc"] == pytest.approx(rep_summary["kappa2"]["r_empc"], rel=1e-9)
            # direct controller: its own orbit data (frame, U, F_virt, M) and allocator
            direct = EntryController(dfolder, robot, dcase)
            disp = DispatchedController(rep, d.isometry)
            worst_fb = worst_em = 0.0
            n_em = 0
            for _ in range(1000):
                e = np.concatenate([rng.uniform(-0.03, 0.03, 5), rng.uniform(0, 2 * np.pi, 1)])
                c_ = e + np.array([0, 0, 0, 0, direct.omega0, 0])
                x = robot_state(c_, direct.radius, direct.frame_angle)
                a, b = direct.kappa_fb(x), disp.kappa_fb(x)
                worst_fb = max(worst_fb, np.abs(a - b).max() / np.abs(a).max())
                a, b = direct.empc_terminal(x), disp.empc_terminal(x)
                assert np.isnan(a).any() == np.isnan(b).any()
                if not np.isnan(a).any():
                    n_em += 1
                    worst_em = max(worst_em, np.abs(a - b).max() / np.abs(a).max())
            assert worst_fb <= 1e-9 and worst_em <= 1e-9 and n_em >= 900, (m.faults, worst_fb, worst_em, n_em)
            checked += 1
    assert checked >= 5
    # reflected members: the same orbit data up to the isometry (the dispatched controller orbits
    # at -omega0 in the robot's own frame, the mirror image of the representative's, READINGS L2)
    assert reflected
    from design.orbit.stage import orbit_stage
    from design.case import load_case
    import yaml
    for m, d, rep_summary in reflected[:2]:
        path = tmp_path / "mirror.yaml"
        path.write_text(yaml.safe_dump({"name": "mirror", "robot": str(KTH), "tuning": tuning,
                                        "faults": {robot.thrusters[i].name: f for i, f in m.faults}}))
        v = orbit_stage(load_case(path))["virtual_fault"]
        rv = rep_summary["virtual_fault"]
        assert np.allclose(d.isometry.body_force_out(rv["F_virt"]), v["F_virt"], rtol=1e-9, atol=1e-12)
        assert v["omega0"] == pytest.approx(rv["omega0"], rel=1e-12)


@pytest.mark.integration        # the command line over a whole artifact folder, `check` twice
def test_k1_library_cli_and_check(tmp_path):
    """K = 1 on the KTH robot: every class is nominal, nothing to design (fast); `check` rebuilds the
    committed library and reports drift in it."""
    art = tmp_path / "art"
    assert run_cli("scenarios", "--robot", KTH, "--out", art).returncode == 0
    r = run_cli("library", "--robot", KTH, "--max-failures", "1", "--out", art, "--json")
    assert r.returncode == 0, r.stderr
    data = json.loads(r.stdout)
    assert (data["scenarios"], data["classes"], data["kinds"]["micro_orbit"]["classes"]) == (17, 3, 0)
    path = art / "kth_freeflyer" / "library.json"
    assert json.loads(path.read_text()) == data
    r = run_cli("check", "--artifacts", art)
    assert r.returncode == 0, r.stdout + r.stderr
    data["entries"][1]["members"] += 1
    path.write_text(json.dumps(data))
    r = run_cli("check", "--artifacts", art, "--only", "kth_freeflyer")
    assert r.returncode == 1 and "library.json/entries[1]/members" in r.stdout
    r = run_cli("check", "--artifacts", art, "--only", "no_such_robot")
    assert r.returncode == 2 and "--only: no_such_robot" in r.stderr


# ----------------------------------------------------------------- committed libraries, make, shared tables
def test_committed_libraries_have_make_rules(tmp_path):
    """design/libraries.yaml -> one `make artifacts` target per robot, with content-hash inputs: the
    robot, the tuning, the list itself, every stage module and the library's own code, the templates."""
    from design.errors import InputError
    from design.library.committed import committed_libraries
    from design.makerules import all_targets, make_rules
    specs = committed_libraries()
    assert specs["kth_freeflyer"].max_failures == 2 and specs["kth_freeflyer"].tuning_file == APPENDIX_B.resolve()
    targets = {t.outputs[0]: t for t in all_targets()}
    t = targets["artifacts/kth_freeflyer/library.json"]
    for f in ("design/robots/kth_freeflyer.yaml", "design/cases/appendix_b.yaml", "design/libraries.yaml",
              "design/library/tables.py", "design/kappa2/stage.py", "design/codegen/library.py",
              "templates/library/fsmpc_library.c", "templates/fsmpc_case.c.j2", "pipeline.py"):
        assert f in t.inputs, f
    assert "--max-failures 2" in t.command and t.stamp == "artifacts/kth_freeflyer/.library.inputs"
    assert "artifacts/kth_freeflyer/library.json" in targets["artifacts/REPORT.md"].reads
    assert "library-kth_freeflyer: artifacts/kth_freeflyer/library.json" in make_rules(list(targets.values()))
    bad = tmp_path / "libraries.yaml"
    bad.write_text(f"libraries:\n  kth_freeflyer: {{max_failures: two, tuning: {APPENDIX_B.resolve()}}}\n")
    with pytest.raises(InputError, match="libraries.kth_freeflyer.max_failures"):
        committed_libraries(bad)


def test_shared_table_reference_is_checked(tmp_path):
    """An entry's reference to the library's shared table (READINGS S13.4): resolved to the table
    with the entry's scale; a missing file or a table of another key is an error naming the files."""
    from design.errors import DesignError
    from design.library.tables import resolve_shared, shared_key
    key = "ab" * 32
    entry = tmp_path / "library" / "entries" / "e"
    entry.mkdir(parents=True)
    data = {"axes": "separable", "regions": 3, "table": {"kind": "normalized", "key": key},
            "law_table": {"shared": {"key": key, "file": f"../../tables/empc_{key}.json"}, "scale_a": 0.5}}
    path = entry / "empc_partition.json"
    assert shared_key(data) == key
    with pytest.raises(DesignError, match="is missing"):
        resolve_shared(data, path)
    table = tmp_path / "library" / "tables" / f"empc_{key}.json"
    table.parent.mkdir()
    doc = {"schema": "fsmpc.empc_shared_table", "schema_version": 1, "key": key, "axes": "separable",
           "regions": 3, "law_table": {"laws": [], "nx": 2}}
    table.write_text(json.dumps(doc))
    out = resolve_shared(data, path)
    assert out["law_table"] == {"laws": [], "nx": 2, "scale_a": 0.5, "shared": key}
    assert resolve_shared(out, path) is out                   # inlined once
    table.write_text(json.dumps(dict(doc, key="cd" * 32)))
    with pytest.raises(DesignError, match="is not the key"):
        resolve_shared(data, path)
