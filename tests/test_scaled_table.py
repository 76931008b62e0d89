"""Issue 13/14: a law table with a scale (READINGS S13.1). A table stored normalized (a = 1: planes
h.x <= d, laws F, g) with ``scale_a`` = a is the table of u = a k(x/a): planes h.x <= a d, box
a [lo, hi], laws u0 = F x + a g. Checked here: the Python reference (design/empc/laws.py
table_evaluate) and the compiled C (templates/runtime/fsmpc_empc.c, the `scale` member) of the
scaled table agree at >= 1 000 states, and both equal, bit for bit in double, the same table with
the scale written out (planes, box and g multiplied by a, scale 1); the reader refuses a bad
scale and the C refuses one with FSMPC_CORRUPT_TABLE.
"""
from __future__ import annotations

import copy
import hashlib
import json
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from design.artifacts import dumps  # noqa: E402
from design.case import load_case  # noqa: E402
from design.codegen.stage import render  # noqa: E402
from design.codegen.synth import voronoi_partition  # noqa: E402
from design.empc.artifact import read_empc_partition  # noqa: E402
from design.empc.c_check import compiled_evaluator  # noqa: E402
from design.empc.laws import scaled_table, table_evaluate  # noqa: E402
from design.errors import DesignError  # noqa: E402
from design.orbit.stage import orbit_stage  # noqa: E402

A = 0.0372                     # the scale: not a power of two, so a d and a g round
N = 1500
OK, OUTSIDE, CORRUPT = 0, 1, 6


def _scaled(d, a):
    """The normalized partition ``d`` for the problem of input bound a |u| <= a u_b: scale_a = a."""
    s = copy.deepcopy(d)
    s["law_table"]["scale_a"] = a
    s["table"] = {"kind": "normalized", "scale": a,
                  "key": hashlib.sha256(json.dumps(d["problem"], sort_keys=True).encode()).hexdigest()}
    s["problem"]["input_constraints"]["b"] = [a * b for b in d["problem"]["input_constraints"]["b"]]
    return s


def _explicit(d, a):
    """The same table with the scale written out (scale 1): d, box, eps and g times a."""
    s = copy.deepcopy(d)
    lt = s["law_table"]
    for p in lt["planes"]:
        p["d"] = a * p["d"]
    for law in lt["laws"]:
        law["g"] = [a * g for g in law["g"]]
    lt["box_lo"], lt["box_hi"] = [a * v for v in lt["box_lo"]], [a * v for v in lt["box_hi"]]
    lt["eps"] = a * lt["eps"]
    s["problem"]["input_constraints"]["b"] = [a * b for b in d["problem"]["input_constraints"]["b"]]
    return s


@pytest.fixture(scope="module")
def tables(tmp_path_factory):
    """(normalized partition JSON, {name: (partition JSON, C evaluator)}) for the scaled and the
    explicitly scaled table, rendered into appendix_b's orbit stage and compiled (double)."""
    tmp = tmp_path_factory.mktemp("scaled")
    orbit = json.loads(dumps(orbit_stage(load_case(ROOT / "design/cases/appendix_b.yaml"))))
    d = json.loads(dumps(voronoi_partition(2, 120, seed=4, provenance=orbit["provenance"])))
    out = {}
    for name, part in (("scaled", _scaled(d, A)), ("explicit", _explicit(d, A))):
        files, _ = render(name, "double", {"orbit": orbit, "empc": part})
        folder = tmp / name
        folder.mkdir()
        for rel, text in files.items():
            (folder / Path(rel).name).write_text(text)
        out[name] = (part, compiled_evaluator(folder, name, "double"))
    return d, out


def _states(table, rng):
    """N states: 2/3 uniform in the scaled root box widened by 20 %, 1/3 within 1e-9 of a plane."""
    t = scaled_table(table)["tree"]
    lo, hi = np.asarray(t["box_lo"]), np.asarray(t["box_hi"])
    mid, half = (lo + hi) / 2, (hi - lo) / 2 * 1.2
    X = rng.uniform(mid - half, mid + half, size=(N, 2))
    k = N // 3
    H, dd = np.asarray(t["planes_h"]), np.asarray(t["planes_d"])
    j = rng.integers(len(dd), size=k)
    X[:k] -= ((np.einsum("ij,ij->i", H[j], X[:k]) - dd[j]) + rng.uniform(-1e-9, 1e-9, size=k))[:, None] * H[j]
    return X


def test_scaled_table_python_and_c_agree_and_equal_the_explicit_table(tables):
    d, out = tables
    sc = read_empc_partition(out["scaled"][0]).table
    ex = read_empc_partition(out["explicit"][0]).table
    assert sc["scale_a"] == A and "scale_a" not in ex
    X = _states(sc, np.random.default_rng(3))
    law_s, u_s = table_evaluate(sc, X)
    law_e, u_e = table_evaluate(ex, X)
    law_w, u_w = table_evaluate(scaled_table(sc), X)
    assert np.array_equal(law_s, law_e) and np.array_equal(law_s, law_w)
    inside = law_s >= 0
    assert N // 4 < inside.sum() < N - N // 10           # both answers are exercised
    assert np.array_equal(u_s[inside], u_e[inside]) and np.array_equal(u_w[inside], u_e[inside])
    # the normalized table at x / a, times a: the same law (u = a k(x/a)), to rounding
    law_n, u_n = table_evaluate(read_empc_partition(d).table, X / A)
    away = np.abs(X @ np.asarray(sc["tree"]["planes_h"]).T - A * np.asarray(sc["tree"]["planes_d"])).min(axis=1) > 1e-12
    assert np.array_equal(law_n[away], law_s[away])
    assert np.max(np.abs(A * u_n[inside & away] - u_s[inside & away])) <= 1e-15
    st_s, U_s = out["scaled"][1](X, 1)
    st_e, U_e = out["explicit"][1](X, 1)
    assert np.array_equal(st_s, st_e) and np.array_equal(U_s[st_s == OK], U_e[st_e == OK])
    assert np.array_equal(st_s == OK, inside) and np.all(st_s[~inside] == OUTSIDE)
    u_b = A * 0.05                                       # the C truncates into |u| <= a u_b (Def. 10)
    assert np.max(np.abs(U_s[inside] - np.clip(u_s[inside], -u_b, u_b))) <= 1e-16


def test_bad_scale_is_refused(tables):
    d, out = tables
    for bad in (0.0, -0.5, float("nan"), "x"):
        s = copy.deepcopy(out["scaled"][0])
        s["law_table"]["scale_a"] = bad
        with pytest.raises(DesignError, match="scale_a"):
            read_empc_partition(s, "bad.json")
    with pytest.raises(DesignError, match="scale_a"):
        scaled_table(dict(read_empc_partition(d).table, scale_a=float("inf")))
    for field, value, match in (("kind", "own", "kind 'own'"), ("scale", 2 * A, "table.scale"),
                                ("key", "abc", "table.key")):
        s = copy.deepcopy(out["scaled"][0])
        s["table"][field] = value
        with pytest.raises(DesignError, match=match):
            read_empc_partition(s, "bad.json")


C_DRIVER = r"""
#include <math.h>
#include <stdio.h>
#include "fsmpc_scaled.h"
int main(void)
{
    const double bad[4] = {0.0, -1.0, NAN, INFINITY};
    fsmpc_real x[2] = {0.0, 0.0}, u[1];
    int32_t law;
    int k;
    for (k = 0; k < 4; ++k) {
        fsmpc_empc m = fsmpc_scaled_empc;
        m.scale = (fsmpc_real)bad[k];
        printf("%d %d\n", (int)fsmpc_rt_empc_evaluate(&m, x, u, &law), (int)fsmpc_rt_empc_locate(&m, x, &law));
    }
    return 0;
}
"""


def test_c_refuses_a_bad_scale(tables, tmp_path):
    import shutil
    import subprocess
    from design.codegen.stage import RUNTIME_SOURCES
    part, _ = tables[1]["scaled"]
    orbit = json.loads(dumps(orbit_stage(load_case(ROOT / "design/cases/appendix_b.yaml"))))
    files, _ = render("scaled", "double", {"orbit": orbit, "empc": part})
    for rel, text in files.items():
        (tmp_path / Path(rel).name).write_text(text)
    (tmp_path / "drv.c").write_text(C_DRIVER)
    cmd = [shutil.which("cc"), "-std=c99", "-O2", "-Wall", "-Wextra", "-Wconversion", "-Werror", "-pedantic",
           "-I", str(tmp_path), "-o", str(tmp_path / "drv"), str(tmp_path / "drv.c"), str(tmp_path / "fsmpc_scaled.c"),
           *[str(tmp_path / f) for f in RUNTIME_SOURCES], "-lm"]
    res = subprocess.run(cmd, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    got = subprocess.run([str(tmp_path / "drv")], capture_output=True, text=True).stdout.split()
    assert got == [str(CORRUPT)] * 8, got
