"""The stage table (design/stages.py), the make rules derived from it (design/makerules.py) and the
command line that lists it (in this process: conftest.run_main; the process itself is tested by
test_bad_input, test_check and test_scenarios through run_cli)."""
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from conftest import run_main  # noqa: E402
from design.artifacts import CreatedDirs  # noqa: E402
from design.makerules import Target, all_targets, fresh_targets, inputs_hash, make_rules  # noqa: E402
from design.stages import FILES, PRODUCER, STAGES  # noqa: E402

APPENDIX_B = ROOT / "design" / "cases" / "appendix_b.yaml"


def test_table_is_ordered_and_closed():
    seen = set()
    for s in STAGES:
        for key in (*s.inputs, *s.optional):
            assert key in seen, f"stage {s.name} reads {key} before a stage writes it"
        seen |= {k for k, _ in s.outputs}
    assert len({s.name for s in STAGES}) == len(STAGES)
    assert len(set(FILES.values())) == len(FILES)


def test_help_lists_every_stage():
    r = run_main("run", "--help")
    assert r.returncode == 0
    out = r.stdout
    for s in STAGES:
        assert f"{s.name}:" in out


def test_stage_sources_follow_imports():
    by_output = {t.outputs[0]: t for t in all_targets()}
    k1 = by_output["artifacts/appendix_b/kappa1.json"]
    assert "design/kappa1/stage.py" in k1.inputs and "artifacts/appendix_b/virtual_fault.json" in k1.inputs
    assert not any(f.startswith(("design/codegen/", "design/kappa2/", "templates/")) for f in k1.inputs)
    cg = by_output["artifacts/appendix_b/c/codegen.json"]
    assert any(f.startswith("templates/") for f in cg.inputs)
    assert by_output["artifacts/REPORT.md"].reads      # the report waits for the simulations


def _chain(tmp_path):
    a, out1, out2 = tmp_path / "a.txt", tmp_path / "out1", tmp_path / "out2"
    for p, text in ((a, "1"), (out1, "x"), (out2, "y")):
        p.write_text(text)
    t1 = Target((str(out1),), (str(a),), (), "make out1", str(tmp_path / ".out1.inputs"))
    t2 = Target((str(out2),), (str(out1),), (str(out1),), "make out2", str(tmp_path / ".out2.inputs"))
    return a, t1, t2


def test_freshness_by_content_and_transitive(tmp_path):
    a, t1, t2 = _chain(tmp_path)
    assert fresh_targets([t1, t2]) == set()                  # no stamps yet
    for t in (t1, t2):
        Path(t.stamp).write_text(inputs_hash(t) + "\n")
    assert fresh_targets([t1, t2]) == {t1.outputs[0], t2.outputs[0]}
    rules = make_rules([t1, t2])
    assert "FORCE" not in rules and f"{t2.outputs[0]} : | {t1.outputs[0]}" in rules
    a.write_text("2")                                        # new bytes: t1 stale, and t2 reads t1
    assert fresh_targets([t1, t2]) == set()
    assert make_rules([t1, t2]).count("FORCE") == 2
    a.write_text("1")                                        # same bytes again (any file time): fresh
    assert fresh_targets([t1, t2]) == {t1.outputs[0], t2.outputs[0]}
    changed = Target(t1.outputs, t1.inputs, (), "make out1 --other", t1.stamp)
    assert fresh_targets([changed]) == set()                 # the command is an input too


def test_created_dirs_removed_on_failure(tmp_path):
    target = tmp_path / "new" / "deeper" / "case"
    with pytest.raises(RuntimeError):
        with CreatedDirs(target):
            assert target.is_dir()
            raise RuntimeError("stage failed")
    assert not (tmp_path / "new").exists()
    (tmp_path / "kept").mkdir()
    with CreatedDirs(tmp_path / "kept" / "case"):
        pass
    assert (tmp_path / "kept" / "case").is_dir()


def test_failed_stage_run_leaves_nothing(tmp_path):
    out = tmp_path / "out"
    r = run_main("run", APPENDIX_B, "--stage", "kappa1", "--out", out)
    assert r.returncode == 2 and "virtual_fault.json" in r.stderr
    assert not out.exists()


def test_producer_of_every_file():
    assert PRODUCER["empc"].name == "kappa2" and FILES["manifest"] == "manifest.json"


def test_own_robot_and_case_never_write_into_artifacts(tmp_path):
    robot = tmp_path / "my_robot.yaml"
    robot.write_text((ROOT / "design" / "robots" / "astrobee_planar.yaml").read_text())
    before = sorted(p.name for p in (ROOT / "artifacts").iterdir())
    r = run_main("scenarios", "--robot", robot)
    assert r.returncode == 0 and "not written" in r.stderr
    case = tmp_path / "my_case.yaml"
    case.write_text(APPENDIX_B.read_text().replace("../robots/kth_freeflyer.yaml",
                                                   str(ROOT / "design" / "robots" / "kth_freeflyer.yaml")))
    r = run_main("run", case, "--stage", "orbit")
    assert r.returncode == 2 and "--out" in r.stderr
    assert sorted(p.name for p in (ROOT / "artifacts").iterdir()) == before


def test_status_line_is_not_one_line_per_message():
    import io
    from design.progress import StatusLine
    log = io.StringIO()
    line = StatusLine(log, interval=3600)
    for n in range(500):
        line(f"kappa2: eMPC partition {n} regions")
    line("kappa2: P_bar iteration 1")
    assert log.getvalue().splitlines() == ["  kappa2: eMPC partition 0 regions", "  kappa2: eMPC partition 499 regions",
                                           "  kappa2: P_bar iteration 1"]


def test_summary_without_stage_files_is_an_input_error(tmp_path):
    r = run_main("run", APPENDIX_B, "--stage", "summary", "--out", tmp_path / "out")
    assert r.returncode == 2 and "stage summary needs virtual_fault.json" in r.stderr, r.stderr
