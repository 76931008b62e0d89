"""empc_partition.json as the law partition (issue 14 item 3; design/empc/artifact.py, verify.py):
the written table reads back bit-exactly and deterministically, the one reader refuses a wrong
schema version, a corrupt index and foreign provenance naming the file and the field, and the
law-table verification against direct QP solves passes on a solved partition and catches a wrong
law and a hole."""
import copy
import json
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from design.artifacts import dumps, jsonable  # noqa: E402
from design.codegen.synth import voronoi_partition, voronoi_regions  # noqa: E402
from design.empc.artifact import (SCHEMA_VERSION, empc_table_of, load_empc_partition,  # noqa: E402
                                  partition_json, read_empc_partition)
from design.empc.laws import law_table, table_evaluate  # noqa: E402
from design.empc.verify import verify_law_table  # noqa: E402
from design.errors import DesignError, InputError  # noqa: E402
from design.mpqp.explorer import solve_mpqp  # noqa: E402
from design.mpqp.problems import one_axis_problem  # noqa: E402

# on the worker of the codegen tests: the session's voronoi_4d partition (~5 CPU s) is built once
pytestmark = pytest.mark.xdist_group("codegen_cases")

U_MAX = 0.5
PROV = {"inputs_sha256": "test", "tool_version": "test"}


@pytest.fixture(scope="module")
def solved():
    prob = one_axis_problem(5, u_max=U_MAX)
    part = solve_mpqp(prob)
    table = law_table(part.regions)
    text = dumps(partition_json("separable", {"kind": "own", "scale": U_MAX}, prob.to_json(), table, PROV))
    return prob, part, table, text


def test_round_trip_is_exact_and_deterministic(solved):
    prob, part, table, text = solved
    again = dumps(partition_json("separable", {"kind": "own", "scale": U_MAX}, prob.to_json(),
                                 law_table(part.regions), PROV))
    assert again == text                                      # same inputs, same bytes
    read = read_empc_partition(json.loads(text), "x.json")
    assert read.n_regions == len(part.regions)
    t = read.table
    for k in ("law_F", "law_g"):
        assert np.array_equal(np.asarray(t[k]), np.asarray(table[k])), k
    for k in ("planes_h", "planes_d", "node_plane", "node_left", "node_right", "box_lo", "box_hi"):
        assert np.array_equal(np.asarray(t["tree"][k]), np.asarray(table["tree"][k])), k
    assert t["label_law"] == table["label_law"]
    X = np.random.default_rng(0).uniform(-3, 3, (3000, 2))
    for a, b in zip(table_evaluate(table, X), table_evaluate(empc_table_of(json.loads(text)), X)):
        assert np.array_equal(a, b, equal_nan=True)
    # the reviewer fields: per-law region counts add up; saturated laws are constant at the bound
    assert sum(r for r, _, _ in read.laws) == len(part.regions)
    for (n, const, sat), F, g in zip(read.laws, t["law_F"], t["law_g"]):
        assert n >= 1 and (not sat or (const and abs(abs(g[0]) - U_MAX) <= 1e-12 and np.abs(F).max() <= 1e-10))
    assert any(sat for _, _, sat in read.laws)
    # no per-region polytope in the file: one line per law, label, piece, plane, node
    lines = text.count("\n")
    assert lines < 80 + len(t["law_g"]) + len(t["label_law"]) + len(t["tree"]["planes_d"]) \
        + len(t["tree"]["node_plane"])


def _fails(data, match):
    with pytest.raises(DesignError, match=match):
        read_empc_partition(data, "case/empc_partition.json")


def test_reader_refuses_bad_files(solved, tmp_path):
    d = json.loads(solved[3])
    _fails(dict(d, schema_version=1), r"case/empc_partition.json: schema_version: 1, this tool reads "
                                      f"{SCHEMA_VERSION}")
    _fails({"axes": "separable", "problem": d["problem"], "regions": [{"A": [[1.0, 0.0]], "b": [1.0]}]},
           r"schema: missing: the per-region partition of schema version 1")
    old = {k: v for k, v in d.items() if k != "law_table"}
    _fails(dict(old, schema_version=SCHEMA_VERSION), r"empc_partition.json: law_table: missing")
    bad = copy.deepcopy(d)
    bad["law_table"]["nodes"][0]["plane"] = len(bad["law_table"]["planes"])
    _fails(bad, r"law_table.nodes\[\].plane: outside")
    bad = copy.deepcopy(d)
    bad["law_table"]["labels"][0]["law"] = len(bad["law_table"]["laws"])
    _fails(bad, r"law_table.labels\[\].law")
    bad = copy.deepcopy(d)
    bad["law_table"]["nodes"][-1]["left"] = -len(bad["law_table"]["labels"]) - 1
    _fails(bad, r"law_table.nodes\[\].left/right")
    bad = copy.deepcopy(d)
    bad["law_table"]["planes"][3]["h"] = [1.0, "x"]
    _fails(bad, r"law_table.planes\[\].h: is not numeric")
    bad = copy.deepcopy(d)
    del bad["law_table"]["laws"][2]["g"]
    _fails(bad, r"law_table.laws\[2\].g: missing")
    _fails(dict(d, regions=d["regions"] + 1), r"regions: .* does not match")
    _fails({k: v for k, v in d.items() if k != "provenance"}, r"provenance: missing")
    # provenance against the case (the file and field named; InputError: exit 2 on the CLI)
    path = tmp_path / "empc_partition.json"
    path.write_text(solved[3])
    case = type("Case", (), {"inputs_sha256": "other", "source": "c.yaml"})()
    with pytest.raises(InputError, match="provenance.tool_version|provenance.inputs_sha256"):
        load_empc_partition(path, case)


def test_verify_law_table_passes_and_catches_errors(solved):
    prob, part, table, _ = solved
    rep = verify_law_table(prob, table, samples=600, seed=1)
    assert rep["ok"] and rep["feasible"] > 60 and rep["holes"] == 0 and rep["max_law_error"] <= 1e-8, rep
    assert rep["origin_unconstrained"] is True
    wrong = dict(table, law_g=np.asarray(table["law_g"]) + 1e-4)              # every law shifted
    assert verify_law_table(prob, wrong, samples=300, seed=2)["law_failures"] > 0
    t = copy.deepcopy(table)                     # every leaf of some law says "outside": holes
    law0 = int(table_evaluate(table, np.zeros((1, 2)))[0][0])     # the LQR law of the central region
    out = t["tree"]["outside_label"]
    for side in ("node_left", "node_right"):
        t["tree"][side] = [(-out - 1) if c < 0 and t["label_law"][-c - 1] == law0 else c for c in t["tree"][side]]
    assert verify_law_table(prob, t, samples=300, seed=3)["holes"] > 0


def test_synthetic_partitions_read_back(voronoi_4d):
    """The written synthetic partitions (2-D, and the shared 4-D one of conftest) read back to the
    same law table, evaluated at random states."""
    for nx, seed in ((2, 5), (4, 3)):
        regs, t = (voronoi_regions(nx, 40, seed=seed)[0], None) if nx == 2 else voronoi_4d
        t = law_table(regs) if t is None else t
        d = json.loads(dumps(voronoi_partition(nx, 40, seed=seed, table=t)))
        X = np.random.default_rng(nx).uniform(-6, 6, (2000, nx))
        assert np.array_equal(table_evaluate(t, X)[0], table_evaluate(empc_table_of(d), X)[0])
        assert jsonable(read_empc_partition(d).table["law_F"]) == jsonable(t["law_F"])
