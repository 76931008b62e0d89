"""Bad input: one clear line naming file, field and problem; exit 2; nothing written."""
import copy

import pytest
import yaml

from conftest import KTH, run_cli, run_main

GOOD_ROBOT = yaml.safe_load(KTH.read_text())


def _robot(tmp_path, mutate):
    data = copy.deepcopy(GOOD_ROBOT)
    mutate(data)
    path = tmp_path / "robot.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def _assert_clean_failure(result, out_dir, *words):
    assert result.returncode == 2, (result.returncode, result.stdout, result.stderr)
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, result.stderr
    assert "Traceback" not in result.stderr
    for w in words:
        assert w in lines[0], (w, lines[0])
    assert not out_dir.exists() or not any(out_dir.rglob("*")), list(out_dir.rglob("*"))


ROBOT_CASES = {
    "missing field": (lambda d: d.pop("mass"), ["robot.yaml", "mass", "missing"]),
    "misspelled field": (lambda d: d.update(inertai=d.pop("inertia")), ["inertai", "unknown field"]),
    "wrong type": (lambda d: d.update(mass="heavy"), ["mass", "must be a number"]),
    "negative mass": (lambda d: d.update(mass=-1.0), ["mass", "> 0"]),
    "zero direction": (lambda d: d["thrusters"][2].update(direction=[0, 0]), ["thrusters[2].direction", "zero"]),
    "non-unit direction": (lambda d: d["thrusters"][0].update(direction=[1.0, 1e-4]), ["thrusters[0].direction", "unit"]),
    "duplicate names": (lambda d: d["thrusters"][1].update(name="F11"), ["thrusters[1].name", "duplicate"]),
    "rank deficient": (lambda d: d.update(thrusters=d["thrusters"][:4]), ["thrusters", "rank-deficient"]),
    "thruster missing f_max": (lambda d: d["thrusters"][5].pop("f_max"), ["thrusters[5].f_max", "missing"]),
    "not a list": (lambda d: d.update(thrusters={"a": 1}), ["thrusters", "list"]),
}


@pytest.mark.parametrize("name", list(ROBOT_CASES))
def test_bad_robot(tmp_path, name):
    mutate, words = ROBOT_CASES[name]
    out = tmp_path / "out"
    r = run_main("scenarios", "--robot", _robot(tmp_path, mutate), "--out", out)     # in-process
    _assert_clean_failure(r, out, *words)


def test_normalise_when_told(tmp_path):
    def mutate(d):
        d["normalise_directions"] = True
        d["thrusters"][0]["direction"] = [2.0, 0.0]
    r = run_main("scenarios", "--robot", _robot(tmp_path, mutate), "--out", tmp_path / "out", "--json")
    assert r.returncode == 0, r.stderr


def test_invalid_yaml(tmp_path):
    p = tmp_path / "robot.yaml"
    p.write_text("name: [unclosed\n")
    r = run_main("scenarios", "--robot", p, "--out", tmp_path / "out")
    _assert_clean_failure(r, tmp_path / "out", "robot.yaml", "YAML")


def test_missing_file(tmp_path):
    r = run_main("scenarios", "--robot", tmp_path / "nope.yaml", "--out", tmp_path / "out")
    _assert_clean_failure(r, tmp_path / "out", "nope.yaml", "cannot read")


CASE_CASES = {
    "unknown top key": (lambda d: d.update(fualts={}), ["case.yaml", "fualts", "unknown field"]),
    "unknown thruster": (lambda d: d["faults"].update(F99=1.0), ["faults.F99", "unknown thruster"]),
    "stuck force above f_max": (lambda d: d["faults"].update(F31=2.0), ["faults.F31", "[0.0, 1.75]"]),
    "negative stuck force": (lambda d: d["faults"].update(F31=-0.1), ["faults.F31"]),
    "radius zero": (lambda d: d["tuning"].update(radius=0), ["tuning.radius", "> 0"]),
    "radius negative": (lambda d: d["tuning"].update(radius=-0.5), ["tuning.radius", "> 0"]),
    "matrix wrong shape": (lambda d: d["tuning"]["kappa1"].update(Q_e=[1, 2, 3]), ["tuning.kappa1.Q_e", "5"]),
    "matrix not PD": (lambda d: d["tuning"]["kappa_fb"].update(R=[[1, 2, 0], [2, 1, 0], [0, 0, 1]]),
                      ["tuning.kappa_fb.R", "positive definite"]),
    "matrix zero diag": (lambda d: d["tuning"]["kappa2"].update(Q_u=[0.1, 0, 0.1]), ["tuning.kappa2.Q_u", "positive definite"]),
    "unknown tuning key": (lambda d: d["tuning"].update(raduis=1.0), ["tuning.raduis", "unknown field"]),
    "k_w out of range": (lambda d: d["tuning"]["kappa2"].update(k_w=1.5), ["tuning.kappa2.k_w", "(0, 1)"]),
    "horizon not int": (lambda d: d["tuning"]["kappa1"].update(horizon=2.5), ["tuning.kappa1.horizon", "integer"]),
    "robot file missing": (lambda d: d.update(robot="nowhere.yaml"), ["robot", "does not exist"]),
    "C1 scenario": (lambda d: d.update(faults={"F31": 1.75}), ["faults", "C1", "micro-orbiting does not apply"]),
    "C2 without torque control (Fig. 3.5e)": (
        lambda d: d.update(faults={"F11": 1.75, "F22": 1.75, "F31": 1.75, "F42": 1.75}),
        ["faults", "C2 without torque control", "micro-orbiting does not apply"]),
    "C4 scenario": (lambda d: d.update(faults={"F11": 1.75, "F12": 0.0, "F21": 0.0, "F22": 0.0}),
                    ["faults", "C4", "micro-orbiting does not apply"]),
    "bad name": (lambda d: d.update(name="appendix-b"), ["name", "identifier"]),
}


@pytest.mark.parametrize("name", list(CASE_CASES))
def test_bad_case(tmp_path, write_case, appendix_b_dict, name):
    mutate, words = CASE_CASES[name]
    data = copy.deepcopy(appendix_b_dict)
    mutate(data)
    out = tmp_path / "out"
    r = run_main("run", write_case(data), "--out", out)       # in-process
    _assert_clean_failure(r, out, *words)


def test_failed_run_keeps_previous_artifacts(tmp_path, write_case, appendix_b_dict):
    out = tmp_path / "out"
    good = write_case(appendix_b_dict)
    assert run_main("run", good, "--out", out, "--stage", "orbit").returncode == 0      # in-process
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    bad = copy.deepcopy(appendix_b_dict)
    bad["faults"] = {"F31": 1.75}
    r = run_cli("run", write_case(bad), "--out", out)
    assert r.returncode == 2
    after = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert before == after
