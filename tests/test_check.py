"""Issue 5: `pipeline.py check` passes on the committed artifacts and fails, with a
readable diff, when a committed artifact is edited by hand (robot tables and the
orbit/kappa1 stages: fast; the full check runs in `make test`)."""
import json
import shutil

from conftest import ROOT, run_cli, run_main


def _copy(tmp_path, name):
    """The committed folder without its fault library (issue 13: tests/test_library.py checks it)."""
    dst = tmp_path / "artifacts" / name
    shutil.copytree(ROOT / "artifacts" / name, dst, ignore=shutil.ignore_patterns("library", "library.json"))
    return dst


def test_check_passes_then_flags_hand_edits(tmp_path):
    folder = _copy(tmp_path, "kth_freeflyer")
    art = tmp_path / "artifacts"
    r = run_cli("check", "--artifacts", art)
    assert r.returncode == 0, r.stdout + r.stderr
    data = json.loads((folder / "scenarios.json").read_text())
    data["by_failures"][2]["unique"] = 7             # a combinatorial number: exact
    data["group"][1]["Q"][0][1] += 1e-3              # a float beyond tolerance
    (folder / "scenarios.json").write_text(json.dumps(data, indent=1))
    r = run_main("check", "--artifacts", art)           # in-process (the exit status of the process: above)
    assert r.returncode == 1
    assert "scenarios.json/by_failures[2]/unique: committed 7, regenerated 6" in r.stdout
    assert "group[1]/Q[0][1]" in r.stdout and "beyond tolerance" in r.stdout


def test_check_float_tolerance_and_missing_files(tmp_path):
    folder = _copy(tmp_path, "kth_freeflyer")
    data = json.loads((folder / "scenarios.json").read_text())
    q = data["group"][1]["Q"][0][1]
    data["group"][1]["Q"][0][1] = q * (1 + 1e-9) if q else 1e-12   # within tolerance
    (folder / "scenarios.json").write_text(json.dumps(data, indent=1))
    (folder / "extra.json").write_text("{}")
    r = run_main("check", "--artifacts", tmp_path / "artifacts")
    assert r.returncode == 1
    assert "extra.json: only in the committed artifacts" in r.stdout
    assert "Q[0][1]" not in r.stdout


def test_check_c_text_drift(tmp_path):
    from design.check import diff_text
    out = []
    diff_text("static const double a = 1.0;\n", "static const double a = 1.0000000000000002;\n", "f.c", out)
    assert out == []
    diff_text("static const double a = 1.0;\n", "static const float a = 1.0;\n", "f.c", out)
    assert len(out) == 1 and "f.c:1" in out[0]
    out = []
    diff_text("x = 1.0;\n", "x = 1.1;\n", "f.c", out)
    assert out and "beyond tolerance" in out[0]


def test_artifact_json_is_compact_diffable_and_round_trips():
    """design.artifacts.dumps: numeric arrays and table records on one line each (one line per
    eMPC region), floats by repr (bit-exact round trip), no NaN, deterministic bytes."""
    import math
    import pytest
    from design.artifacts import dumps
    x = 0.1 + 0.2                                        # 0.30000000000000004: repr digits matter
    obj = {"provenance": {"inputs_sha256": "ab", "tool_version": "0"},
           "regions": [{"A": [[1.0, -0.0], [x, 2.5e-300]], "b": [x, 1e308], "c": 0.0},
                       {"A": [[3.0, 4.0]], "b": [5.0], "c": -1.5}],
           "empty": [], "nested": [[1, 2], [3]], "flag": True}
    text = dumps(obj)
    assert json.loads(text)["regions"][0]["A"][1][0] == x
    assert text == dumps(json.loads(text))               # stable under a re-read
    lines = text.splitlines()
    assert lines[0] == "{" and lines[-1] == "}" and text.endswith("}\n")
    rows = [ln.strip().rstrip(",") for ln in lines if ln.strip().startswith('{"A"')]
    assert len(rows) == 2 and all(json.loads(r)["A"] for r in rows)   # one region per line
    assert ' "nested": [[1, 2], [3]],' in lines
    assert "-0.0" not in text                            # no -0.0 churn
    with pytest.raises(ValueError):
        dumps({"x": [math.nan]})


def test_check_recorded_hashes_follow_their_files(tmp_path):
    """codegen.json's sha256 sums are checked against the files on each side, not compared with
    each other: a last digit flipped by rounding noise (issue 14 item 5) is no drift, a sum that
    does not match its file is."""
    import hashlib
    from design.check import diff_folders
    for side, text in (("a", "static const double x = 1.0000000000001;\n"), ("b", "static const double x = 1.0000000000002;\n")):
        (tmp_path / side / "c").mkdir(parents=True)
        (tmp_path / side / "c" / "f.c").write_text(text)
        digest = hashlib.sha256(text.encode()).hexdigest()
        (tmp_path / side / "c" / "codegen.json").write_text(json.dumps({"sha256": {"c/f.c": digest}}))
    assert diff_folders(tmp_path / "a", tmp_path / "b", "x") == []
    (tmp_path / "b" / "c" / "codegen.json").write_text(json.dumps({"sha256": {"c/f.c": "0" * 64}}))
    out = diff_folders(tmp_path / "a", tmp_path / "b", "x")
    assert len(out) == 1 and "(regenerated)/sha256/c/f.c: does not match the file" in out[0]
    (tmp_path / "b" / "c" / "codegen.json").write_text(json.dumps({"sha256": {"c/g.c": "0" * 64}}))
    out = diff_folders(tmp_path / "a", tmp_path / "b", "x")
    assert any("names no file" in o for o in out) and any("sha256" in o and "committed" in o for o in out)
