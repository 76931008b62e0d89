"""Issue 10, item 3: the findings of the flight-software review of the generated C, each
reproduced by a test that fails on the pre-issue-10 code.

  - corrupted tables: random bit flips in the eMPC tables give a status (FSMPC_CORRUPT_TABLE or a
    valid answer), never a hang or an out-of-bounds read (AddressSanitizer, UBSan, timeout);
  - -ffast-math / -ffinite-math-only builds are refused (#error);
  - truncate's output lies in U and empc_evaluate's u0 in the eMPC input set, in exact arithmetic
    (fractions), in float and double builds;
  - alpha is wrapped to (-pi, pi], |alpha| > FSMPC_ALPHA_MAX is refused; a long float closed loop
    (the body angle grows past 2500 rad) stays converged;
  - `pipeline.py run --stage codegen` rejects an upstream JSON made from another case's inputs
    (exit 2, naming the file), writing nothing.
"""
from __future__ import annotations

import ctypes
import json
import math
import os
import re
import shutil
import subprocess
import sys
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from design.artifacts import dumps  # noqa: E402
from design.case import load_case  # noqa: E402
from design.codegen.stage import RUNTIME_SOURCES, render  # noqa: E402
from design.codegen.synth import voronoi_partition  # noqa: E402
from design.orbit.stage import orbit_stage  # noqa: E402

CFLAGS = ["-std=c99", "-Wall", "-Wextra", "-Wconversion", "-Werror", "-pedantic"]
OK, OUTSIDE_PARTITION, NONFINITE, CORRUPT = 0, 1, 3, 6
ALPHA_MAX = {"double": 2.0 ** 40, "float": 2.0 ** 20}


def cc():
    path = shutil.which("cc")
    if path is None:
        pytest.fail("'cc' is not on PATH: these tests compile the generated C")
    return path


def run(cmd, **kw):
    res = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, **kw)
    assert res.returncode == 0, f"{' '.join(map(str, cmd))}\n{res.stdout}\n{res.stderr}"
    return res


@pytest.fixture(scope="module")
def packages(tmp_path_factory):
    """appendix_b's orbit stage with a synthetic separable eMPC partition (input bound 0.05),
    rendered in double and float: {precision: (folder, files, upstream)}."""
    tmp = tmp_path_factory.mktemp("rt")
    case = load_case(ROOT / "design/cases/appendix_b.yaml")
    orbit = json.loads(dumps(orbit_stage(case)))
    up = {"orbit": orbit, "empc": voronoi_partition(2, 120, seed=4, provenance=orbit["provenance"])}
    out = {}
    for prec in ("double", "float"):
        files, _ = render("rtc", prec, up)
        d = tmp / prec
        d.mkdir()
        for rel, text in files.items():
            (d / Path(rel).name).write_text(text)
        out[prec] = (d, files, up)
    return out


def _lib(d, prec, extra=()):
    lib = d / "librtc.so"
    if not lib.exists():
        run([cc(), *CFLAGS, *extra, "-O1", "-fPIC", "-shared", f"-DFSMPC_REAL_IS_FLOAT={int(prec == 'float')}",
             "-o", lib, d / "fsmpc_rtc.c", *[d / f for f in RUNTIME_SOURCES], "-lm"])
    return ctypes.CDLL(str(lib))


def _call(lib, name, *args):
    fn = getattr(lib, name)
    fn.restype = ctypes.c_int
    return fn(*[a.ctypes.data_as(ctypes.c_void_p) if isinstance(a, np.ndarray) else a for a in args])


FAULT_DRIVER = r"""
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "fsmpc_rtc.h"

/* a heap copy of n elements: AddressSanitizer catches any read outside it */
static void *heap_copy(const void *src, size_t size)
{
    void *p = malloc(size);
    memcpy(p, src, size);
    return p;
}

static unsigned long long lcg = 88172645463325252ULL;
static unsigned long long next_random(void)
{
    lcg = lcg * 6364136223846793005ULL + 1442695040888963407ULL;
    return lcg >> 17;
}

int main(void)
{
    const fsmpc_empc *m0 = fsmpc_rtc_scenario.empc;
    long counts[8] = {0, 0, 0, 0, 0, 0, 0, 0}, trial, q;
    for (trial = 0; trial < 2000; ++trial) {
        fsmpc_empc m = *m0;
        int32_t *tabs[5];
        size_t lens[5];
        fsmpc_real *rtabs[3];
        size_t rlens[3];
        int flips, f;
        tabs[0] = heap_copy(m0->nodes, sizeof(int32_t) * (size_t)(3 * m0->n_nodes));
        tabs[1] = heap_copy(m0->label_law, sizeof(int32_t) * (size_t)m0->n_labels);
        tabs[2] = heap_copy(m0->nodes, sizeof(int32_t) * (size_t)(3 * m0->n_nodes));   /* spare copies */
        tabs[3] = heap_copy(m0->nodes, sizeof(int32_t) * (size_t)(3 * m0->n_nodes));
        tabs[4] = heap_copy(m0->nodes, sizeof(int32_t) * (size_t)(3 * m0->n_nodes));
        lens[0] = lens[2] = lens[3] = lens[4] = (size_t)(3 * m0->n_nodes);
        lens[1] = (size_t)m0->n_labels;
        rtabs[0] = heap_copy(m0->planes, sizeof(fsmpc_real) * (size_t)(m0->n_planes * (m0->nx + 1)));
        rtabs[1] = heap_copy(m0->law_g, sizeof(fsmpc_real) * (size_t)(m0->n_laws * m0->nu));
        rtabs[2] = heap_copy(m0->law_F, sizeof(fsmpc_real) * (size_t)(m0->n_laws * m0->nx * m0->nu));
        rlens[0] = (size_t)(m0->n_planes * (m0->nx + 1));
        rlens[1] = (size_t)(m0->n_laws * m0->nu);
        rlens[2] = (size_t)(m0->n_laws * m0->nx * m0->nu);
        flips = 1 + (int)(next_random() % 4);
        for (f = 0; f < flips; ++f) {          /* flip one bit of one word of one table */
            if (next_random() % 4 != 0) {
                int t = (int)(next_random() % 2);
                size_t k = (size_t)(next_random() % lens[t]);
                tabs[t][k] ^= (int32_t)(1u << (next_random() % 31));
            } else {
                int t = (int)(next_random() % 3);
                size_t k = (size_t)(next_random() % rlens[t]);
                unsigned char *b = (unsigned char *)&rtabs[t][k];
                size_t j = (size_t)(next_random() % sizeof(fsmpc_real));
                b[j] = (unsigned char)(b[j] ^ (1u << (next_random() % 8)));
            }
        }
        m.nodes = tabs[0];
        m.label_law = tabs[1];
        m.planes = rtabs[0];
        m.law_g = rtabs[1];
        m.law_F = rtabs[2];
        for (q = 0; q < 20; ++q) {
            fsmpc_real x[2], u[1];
            int32_t region = -7;
            fsmpc_status st;
            x[0] = (fsmpc_real)((double)(next_random() % 20001) / 2000.0 - 5.0);
            x[1] = (fsmpc_real)((double)(next_random() % 20001) / 6000.0 - 1.5);
            st = fsmpc_rt_empc_evaluate(&m, x, u, &region);
            if (st < 0 || st > 7 || (st == FSMPC_OK && (region < 0 || region >= m.n_laws))) {
                printf("bad: status %d region %d\n", (int)st, (int)region);
                return 1;
            }
            counts[st] += 1;
        }
        for (f = 0; f < 5; ++f) {
            free(tabs[f]);
        }
        for (f = 0; f < 3; ++f) {
            free(rtabs[f]);
        }
    }
    printf("ok %ld outside %ld corrupt %ld nonfinite %ld\n", counts[0], counts[1], counts[6], counts[3]);
    return 0;
}
"""


@pytest.mark.parametrize("prec", ["double", "float"])
def test_corrupted_tables_give_a_status(packages, prec, tmp_path):
    d, files, _ = packages[prec]
    (tmp_path / "fault.c").write_text(FAULT_DRIVER)
    exe = tmp_path / "fault"
    run([cc(), *CFLAGS, "-g", "-O1", "-fsanitize=address,undefined", "-fno-sanitize-recover=all",
         f"-DFSMPC_REAL_IS_FLOAT={int(prec == 'float')}", "-I", d, "-o", exe, tmp_path / "fault.c",
         d / "fsmpc_rtc.c", *[d / f for f in RUNTIME_SOURCES], "-lm"])
    res = run([exe], timeout=300)
    counts = dict(zip(res.stdout.split()[0::2], map(int, res.stdout.split()[1::2])))
    assert counts["corrupt"] > 200 and counts["ok"] > 1000, res.stdout


def test_fast_math_refused(packages):
    d, _, _ = packages["double"]
    for flag in ("-ffast-math", "-ffinite-math-only"):
        for src in ["fsmpc_rtc.c", *RUNTIME_SOURCES]:
            res = subprocess.run([cc(), "-std=c99", flag, "-c", "-o", "/dev/null", str(d / src)],
                                 capture_output=True, text=True)
            assert res.returncode != 0 and "fsmpc: do not compile with" in res.stderr, (flag, src)


def _exact_max(A, b, x):
    """max_i (A_i x - b_i) in exact rational arithmetic."""
    return max(sum(Fraction(float(a)) * Fraction(float(v)) for a, v in zip(row, x)) - Fraction(float(bi))
               for row, bi in zip(A, b))


@pytest.mark.parametrize("prec", ["double", "float"])
def test_outputs_satisfy_their_sets_exactly(packages, prec):
    d, _, up = packages[prec]
    lib = _lib(d, prec)
    dt = np.float32 if prec == "float" else np.float64
    U = up["orbit"]["sets"]["U"]
    A, b = np.array(U["A"]), np.array(U["b"])
    rng = np.random.default_rng(7)
    worst = -1.0
    for k in range(1500):
        F = (rng.uniform(-1, 1, 3) * [4, 4, 1] * 10 ** rng.uniform(0, 3)).astype(dt)
        out, gam = np.full(3, 7.0, dt), np.full(1, 7.0, dt)
        assert _call(lib, "fsmpc_rtc_truncate", F, out, gam) == OK
        m = _exact_max(A, b, out)
        assert m <= 0, f"truncate output {out.tolist()} leaves U by {float(m):.3g}"
        worst = max(worst, float(m))
    assert worst > -1e-3                      # the samples reach the boundary of U
    uc = up["empc"]["problem"]["input_constraints"]
    inside = 0
    for k in range(1500):
        x = (rng.uniform(-1, 1, 2) * [5, 1.5]).astype(dt)
        u, reg = np.full(1, 7.0, dt), ctypes.c_int32(-7)
        st = _call(lib, "fsmpc_rtc_empc_evaluate", x, u, ctypes.byref(reg))
        assert st in (OK, OUTSIDE_PARTITION), st
        if st == OK:
            inside += 1
            assert _exact_max(uc["A"], uc["b"], u) <= 0, f"u0 = {u[0]!r} leaves the input set"
    assert inside > 500, inside


@pytest.mark.parametrize("prec", ["double", "float"])
def test_alpha_wrapped(packages, prec):
    d, _, _ = packages[prec]
    lib = _lib(d, prec)
    dt = np.float32 if prec == "float" else np.float64
    fn = lib.fsmpc_rt_wrap_angle_f if prec == "float" else lib.fsmpc_rt_wrap_angle_d
    fn.restype = ctypes.c_int
    fn.argtypes = [ctypes.c_float if prec == "float" else ctypes.c_double, ctypes.c_void_p]
    pi = float(dt(math.pi))
    rng = np.random.default_rng(8)
    alphas = np.concatenate([rng.uniform(-10, 10, 2000), rng.uniform(-1, 1, 2000) * 10 ** rng.uniform(1, 6, 2000),
                             [pi, -pi, 2 * pi, -2 * pi, 3 * pi, 0.0, ALPHA_MAX[prec], -ALPHA_MAX[prec]]]).astype(dt)
    out = np.zeros(1, dt)
    for a in alphas:
        assert fn(float(a), out.ctypes.data_as(ctypes.c_void_p)) == OK
        w = float(out[0])
        assert -pi < w <= pi, (a, w)
        # the same angle: the difference is a multiple of 2 pi up to the rounding of alpha itself
        diff = math.remainder(float(a) - w, 2 * math.pi)
        assert abs(diff) <= 4 * float(np.spacing(dt(abs(a)))) + 1e-15, (a, w, diff)
    for a in (np.nextafter(dt(ALPHA_MAX[prec]), dt(np.inf)), np.inf, np.nan):
        assert fn(float(a), out.ctypes.data_as(ctypes.c_void_p)) == NONFINITE


def test_long_float_closed_loop(packages, tmp_path):
    """60000 samples (6000 s) of kappa_fb in float: the body angle passes 2500 rad, the error
    stays converged and every alpha the controller reports is wrapped."""
    d, _, _ = packages["float"]
    exe = tmp_path / "long"
    run([cc(), *CFLAGS, "-O2", "-DFSMPC_REAL_IS_FLOAT=1", "-DEXAMPLE_STEPS=60000", "-I", d, "-o", exe,
         d / "example_main.c", d / "fsmpc_rtc.c", *[d / f for f in RUNTIME_SOURCES], "-lm"])
    out = run([exe], timeout=300).stdout
    err = float(re.search(r"final \|e1..e5\|\^2 = (\S+)", out).group(1))
    alpha, body = map(float, re.search(r"final alpha = (\S+) rad .*x\[2\] = (\S+) rad", out).groups())
    assert abs(body) > 2500 and -math.pi < alpha <= math.pi and err < 1e-4, out


def test_codegen_rejects_upstream_of_another_case(tmp_path):
    """A kappa1.json from another case (appendix_b_long) in appendix_b's folder: exit 2, the
    message names the file and the field, and no C file is written."""
    art = tmp_path / "art"
    case = ROOT / "design/cases/appendix_b.yaml"
    env = {"OPENBLAS_NUM_THREADS": "1", "PATH": "/usr/bin:/bin"}
    cli = [sys.executable, str(ROOT / "pipeline.py")]
    from conftest import run_main
    res = run_main("run", case, "--out", art, "--stage", "orbit")      # set-up, in this process
    assert res.returncode == 0, res.stderr
    other = json.loads((ROOT / "artifacts/appendix_b_long/kappa1.json").read_text())
    assert other["provenance"]["inputs_sha256"] != load_case(case).inputs_sha256
    (art / "appendix_b/kappa1.json").write_text(json.dumps(other))
    res = subprocess.run([*cli, "run", str(case), "--out", str(art), "--stage", "codegen"], capture_output=True,
                         text=True, env=env)
    assert res.returncode == 2, res.stderr
    assert "kappa1.json" in res.stderr and "provenance.inputs_sha256" in res.stderr, res.stderr
    assert not (art / "appendix_b/c").exists()


def kappa2_value_cost_errors(folder, build, samples=120, seed=7):
    """Compile a case package whose kappa2 terminal cost is the closed-loop eMPC cost
    (design/empc/closed_loop.py) and compare its C l_N with the Python formula on states inside and
    outside X_t,1: returns (max relative error inside, statuses outside). The library is built in
    ``build``, never in the (committed) case folder. 120 states (seed 7: 73 inside, 47 outside;
    each Python path cost is ~0.09 CPU s on appendix_b_long)."""
    from design.empc.closed_loop import closed_loop_terminal
    from design.empc.artifact import empc_table_of
    c = folder / "c"
    k2 = json.loads((folder / "kappa2.json").read_text())
    tc = k2["terminal_cost"]
    assert tc["kind"] == "empc_closed_loop_cost", tc["kind"]
    value = closed_loop_terminal(tc, empc_table_of(json.loads((folder / "empc_partition.json").read_text())))
    name = folder.name
    lib = Path(build) / f"lib{name}_value.so"
    run([cc(), *CFLAGS, "-O0", "-fPIC", "-shared", "-o", lib, c / f"fsmpc_{name}.c",
         *[c / f for f in RUNTIME_SOURCES], "-lm"])
    so = ctypes.CDLL(str(lib))
    rng = np.random.default_rng(seed)
    W, a1, poly, scale = np.asarray(tc["W"]), tc["e5_abs"], tc["e5_poly"], tc["empc_cost_scale"]
    worst, outside = 0.0, []
    for _ in range(samples):
        e = np.concatenate([rng.uniform(-3.0, 3.0, 2), rng.uniform(-0.3, 0.3, 2), rng.uniform(-0.05, 0.05, 1)])
        got = np.zeros(1)
        st = _call(so, f"fsmpc_{name}_kappa2_terminal_cost", e, got)
        V = value.value(e)
        if math.isnan(V):
            outside.append(st)
            continue
        e5 = e[4]
        want = e @ W @ e + a1 * abs(e5) + poly[0] * e5 ** 2 + poly[1] * e5 ** 3 + poly[2] * e5 ** 4 + scale * V
        assert st == 0, (e, st)
        worst = max(worst, abs(got[0] - want) / max(1.0, abs(want)))
    return worst, outside


@pytest.mark.integration        # compiles the committed 28 541-region appendix_b_long package (pytest.ini)
def test_kappa2_value_terminal_cost_in_c(tmp_path):
    """appendix_b_long publishes l_N = c (J(e1, e3) + J(e2, e4)) + T(e5) (no quadratic certifies
    (5.58)): the C runtime's kappa2 terminal cost includes the closed-loop term (not silently the
    quadratic part only) and returns OUTSIDE_PARTITION outside X_t,1."""
    art = Path(os.environ.get("FSMPC_NMPC_TEST_ARTIFACTS", ROOT / "artifacts"))
    worst, outside = kappa2_value_cost_errors(art / "appendix_b_long", tmp_path)
    assert worst <= 1e-9, worst
    assert outside and all(s == 1 for s in outside), set(outside)
