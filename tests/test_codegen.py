"""Tests of the C code generator (issue 5, items 1-3), part 1: the orbit-centre and error states,
the truncation and kappa_fb, the frames and the allocators, evaluate_kfb, and the packages (absent
parts, NULL arguments, exported symbols and metadata, a byte-identical runtime, one binary of all
cases, the example under valgrind/sanitizers, the Makefile fragment, strict templates). The cases
and the comparison harness: tests/codegen_harness.py; part 2: tests/test_codegen_terminal.py.
"""
from __future__ import annotations

import json
import re
import shutil
import subprocess
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from codegen_harness import (ALL, CFLAGS, INFEASIBLE, N, NONFINITE, NULL_ARG, OK, ROOT, RUNTIME_C,
                             SENTINEL, Tally, case_sources, compare_function, expect_untouched, finite,
                             prec, pyguard, require, run, samples, wrap_alpha)
from design.orbit import allocator as alloc_mod
from design.orbit import kappa_fb as kfb_mod
from design.orbit import orbit_model
from design.artifacts import dumps
from design.codegen.stage import DesignError, codegen_stage, environment, render

# one pytest-xdist worker builds the session's compiled cases (conftest `cases`, ~9 CPU s) for both modules
pytestmark = pytest.mark.xdist_group("codegen_cases")


@pytest.mark.parametrize("name", ALL)
def test_centre_and_error_state(cases, name):
    g = cases[name]
    vf = g.upstream["orbit"]["virtual_fault"]
    rng = np.random.default_rng(1)
    X = samples(rng, N, [5, 5, 7, 2, 2, 2], prec(g))
    t = compare_function(g, "centre_state", [X], [6], pyguard(
        lambda x: (OK, [wrap_alpha(orbit_model.centre_state(x, vf["radius"], vf["frame_angle"]), prec(g))])))
    assert t.statuses.get(OK, 0) > N // 2
    C = samples(rng, N, [5, 5, 2, 2, 2, 7], prec(g))
    R = samples(rng, N, [5, 5, 2, 2], prec(g))
    compare_function(g, "error_state", [C, R], [6], pyguard(
        lambda c, r: (OK, [wrap_alpha(orbit_model.error_state(c, vf["omega0"], r[:2], r[2:]), prec(g))])))
    compare_function(g, "error_state", [C, None], [6], pyguard(
        lambda c, r: (OK, [wrap_alpha(orbit_model.error_state(c, vf["omega0"]), prec(g))])))


def _U(g):
    U = g.upstream["orbit"]["sets"]["U"]
    return SimpleNamespace(A=np.array(U["A"]), b=np.array(U["b"]))


def _gains(g):
    k = g.upstream["orbit"]["kappa_fb"]
    return kfb_mod.FeedbackGains(k["k1"], k["k2"], k["k3"])


@pytest.mark.parametrize("name", ALL)
def test_truncate_and_kappa_fb(cases, name):
    g = cases[name]
    o = g.upstream["orbit"]
    U, gains, vf, M = _U(g), _gains(g), o["virtual_fault"], np.array(o["M"])
    rng = np.random.default_rng(2)
    F = samples(rng, N, [4, 4, 1], prec(g))

    def py_trunc(f):
        ft, gam = kfb_mod.truncate(f, U)
        return OK, [ft, [gam]]
    compare_function(g, "truncate", [F], [3, 1], pyguard(py_trunc))
    E = samples(rng, N, [5, 5, 2, 2, 1, 7], prec(g))
    A = samples(rng, N, [0.2, 0.2], prec(g))

    def py_kfb(e, a):
        Fo, u, gam = kfb_mod.kappa_fb(e, gains, vf["omega0"], vf["radius"], M, U, chi_ddot=a if a is not None else (0, 0))
        return OK, [Fo, u, [gam]]
    compare_function(g, "kappa_fb", [E, A], [3, 3, 1], pyguard(py_kfb))
    compare_function(g, "kappa_fb", [E, None], [3, 3, 1], pyguard(lambda e, a: py_kfb(e, None)))


def _pair_allocator(o):
    ex = o["allocator"]["explicit"]
    return alloc_mod.PairAllocator(tuple(tuple(p) for p in ex["pairs"]), np.array(ex["V"]), np.array(ex["V_pinv"]),
                                   np.array(ex["null"]), np.array(ex["lo"]), np.array(ex["hi"]),
                                   np.array(ex["F_fault"]), np.array(ex["stuck"]))


def _to_body(o, F):
    vf = o["virtual_fault"]
    return np.array(vf["frame_rotation"]).T @ (np.asarray(F) + np.array(vf["F_virt_local"]))


@pytest.mark.parametrize("name", ALL)
def test_frames_and_allocator(cases, name):
    g = cases[name]
    o = g.upstream["orbit"]
    rng = np.random.default_rng(3)
    F = samples(rng, N, [4, 4, 1], prec(g))
    compare_function(g, "local_to_body", [F], [3], pyguard(lambda f: (OK, [_to_body(o, f)])))
    D = np.array(o["robot"]["D"])
    n = D.shape[1]
    T = samples(rng, N, [2] * n, prec(g))
    compare_function(g, "thrust_resultant", [T], [3], pyguard(lambda t: (OK, [D @ t])))
    syms = g.meta["symbols"]
    if o["allocator"]["kind"] != "pairs":    # the QP (A.1): tests/test_allocator_qp.py
        assert f"fsmpc_{name}_allocate" in syms and f"fsmpc_{name}_allocate_qp" in syms
        assert f"#define FSMPC_{name.upper()}_HAS_EXPLICIT_ALLOCATOR 0" in g.files[f"c/fsmpc_{name}.h"]
        return
    pa = _pair_allocator(o)
    # demands: realisable ones (truncated kappa_fb-like forces in U, mapped to the body frame),
    # random ones (many infeasible) and bad ones
    inside = np.array([_to_body(o, kfb_mod.truncate(f, _U(g))[0]) for f in rng.uniform(-4, 4, (N // 2, 3))])
    rand = samples(rng, N - N // 2, [4, 5, 1.5], prec(g))
    demands = np.vstack([inside, rand])
    if prec(g) == "float":
        demands = demands.astype(np.float32).astype(float)

    def py_alloc(f):
        a = pa.allocate(f)
        return (OK, [a.forces]) if a.feasible else (INFEASIBLE, None)
    t = compare_function(g, "allocate", [demands], [n], pyguard(py_alloc)) if prec(g) == "double" else None
    if t is None:   # float: statuses may differ right at the feasibility boundary; realisable ones must agree
        t = Tally(g, "allocate")
        for i, f in enumerate(demands):
            out = g.c.out(n)
            st = g.c(f"fsmpc_{name}_allocate", np.ascontiguousarray(f, np.float32), out)
            t.status(st)
            with np.errstate(all="ignore"):
                pst, pout = pyguard(py_alloc)(f)
            if i < N // 2 and st != OK:
                t.fail(i, f"realisable demand {f.tolist()} gave status {st}")
            if st == OK and pst == OK:
                t.compare(i, out, pout[0])
            elif st == OK:
                if not (finite(out) and np.abs(D @ out - f).max() <= 1e-4 * max(1, np.abs(f).max())):
                    t.fail(i, f"C allocated {out.tolist()} for {f.tolist()}, Python infeasible")
            else:
                expect_untouched(t, i, [out])
        t.done()
    assert t.statuses.get(OK, 0) >= N // 2 and t.statuses.get(INFEASIBLE, 0) > 100


def _py_evaluate(o, U, gains, pa, precision, case=None):
    """Reference of evaluate_kfb; allocation by the pair allocator, else by the QP (A.1) of ``case``."""
    vf, M = o["virtual_fault"], np.array(o["M"])
    robot = case.robot if case is not None else None
    faults = {robot.index(k): v for k, v in o["failed"].items()} if case is not None else None

    def f(x, ref):
        r = np.zeros(6) if ref is None else ref
        c = wrap_alpha(orbit_model.centre_state(x, vf["radius"], vf["frame_angle"]), precision)
        e = orbit_model.error_state(c, vf["omega0"], r[:2], r[2:4])
        F, _, gam = kfb_mod.kappa_fb(e, gains, vf["omega0"], vf["radius"], M, U, chi_ddot=r[4:])
        Fb = _to_body(o, F)
        parts = [e, F, [gam], Fb]
        if not finite(*parts):
            return NONFINITE, None
        if pa is not None:
            a = pa.allocate(Fb)
        else:
            # a truncated F lies on the boundary of U, where the QP's verdict is a question of
            # roundoff (Clarabel may not converge there); the C truncation keeps F inside U by a
            # few roundoffs (READINGS C2): the reference allocates F just inside too
            a = alloc_mod.allocate_qp(robot, faults, _to_body(o, F * (1 - 1e-13)) if gam < 1 else Fb)
        if not a.feasible:
            return INFEASIBLE, None
        parts.append(a.forces)
        return OK, [np.concatenate([np.ravel(p) for p in parts])]
    return f


@pytest.mark.parametrize("name", ALL)
def test_evaluate_kfb(cases, name):
    g = cases[name]
    o = g.upstream["orbit"]
    pa = _pair_allocator(o) if o["allocator"]["kind"] == "pairs" else None
    n_out = 6 + 3 + 1 + 3 + len(o["robot"]["thrusters"])
    # the QP reference (Clarabel) costs ~2 ms a call: fewer samples for a layout without pairs
    n = N if pa is not None else N // 2
    rng = np.random.default_rng(4)
    X = samples(rng, n, [5, 5, 7, 2, 2, 2], prec(g))
    R = samples(rng, n, [5, 5, 1, 1, 0.2, 0.2], prec(g))
    py = pyguard(_py_evaluate(o, _U(g), _gains(g), pa, prec(g), g.case))
    t = compare_function(g, "evaluate_kfb", [X, R], [n_out], py, n_min=n)
    assert t.statuses.get(INFEASIBLE, 0) == 0, "kappa_fb's truncated demand must always be realisable"
    compare_function(g, "evaluate_kfb", [X, None], [n_out], py, n_min=n)



def test_absent_parts_are_not_emitted(cases):
    g = cases["astrobee_c2"]
    h = g.files["c/fsmpc_astrobee_c2.h"]
    for part in ("KAPPA1", "KAPPA2", "EMPC", "EXPLICIT_ALLOCATOR"):
        assert f"#define FSMPC_ASTROBEE_C2_HAS_{part} 0" in h
    assert "#define FSMPC_ASTROBEE_C2_HAS_ALLOCATOR 1" in h          # the QP (A.1), any layout
    assert not any(re.search(r"kappa1|kappa2|empc", s) for s in g.meta["symbols"])
    assert g.meta["parts"] == {"allocator": True, "explicit_allocator": False, "empc": False, "kappa1": False,
                               "kappa2": False}
    for part in ("KAPPA1", "KAPPA2", "EMPC", "ALLOCATOR", "EXPLICIT_ALLOCATOR"):
        assert f"#define FSMPC_APPENDIX_B_HAS_{part} 1" in cases["appendix_b"].files["c/fsmpc_appendix_b.h"]


@pytest.mark.parametrize("name", ALL)
def test_null_arguments(cases, name):
    g = cases[name]
    x = np.zeros(6, g.c.dtype)
    o = g.c.out(32)
    p = f"fsmpc_{name}_"
    calls = [("centre_state", (None, o)), ("centre_state", (x, None)), ("error_state", (None, None, o)),
             ("truncate", (None, o, None)), ("kappa_fb", (x, None, None, None, None)),
             ("local_to_body", (None, o)), ("thrust_resultant", (x, None)), ("evaluate_kfb", (x, None, None))]
    calls += [("allocate", (None, o)), ("allocate", (x, None)), ("allocate_qp", (None, o))]
    if g.meta["parts"]["empc"]:
        calls += [("empc_locate", (x, None)), ("empc_evaluate", (x, None, None)), ("empc_mu", (None, o))]
    if g.meta["parts"]["kappa1"]:
        calls += [("kappa1_terminal_cost", (x, None)), ("kappa1_in_terminal_set", (None, None, None)),
                  ("kappa1_in_terminal_set", (x, None, o))]
    for fn, args in calls:
        assert g.c(p + fn, *args) == NULL_ARG, fn
    assert np.all(o == SENTINEL)


@pytest.mark.parametrize("name", ALL)
def test_exported_symbols_and_metadata(cases, name):
    g = cases[name]
    nm = run([require("nm"), "-D", "--defined-only", g.lib]).stdout
    src = g.files[f"c/fsmpc_{name}.c"]
    exported = sorted(line.split()[-1] for line in nm.splitlines() if " T " in line)
    case_api = [s for s in exported if s.startswith(f"fsmpc_{name}_")]
    # the library is built with -DFSMPC_ENABLE_TEST_API: the test-only functions are there too
    assert case_api == sorted(g.meta["symbols"] + g.meta["test_symbols"]["symbols"])
    assert all(s.startswith("fsmpc_rt_") for s in exported if s not in case_api)
    suffix = "_f" if prec(g) == "float" else "_d"           # the runtime's link names carry the precision
    assert all(s.endswith(suffix) for s in exported if s not in case_api)
    assert "fsmpc_rt_empc_locate" + suffix in exported and "fsmpc_rt_empc_path_cost" + suffix in exported
    # the scenario description is exported const data (in a PIC library, const data holding
    # pointers lives in .data.rel.ro, read-only after relocation: nm shows D)
    assert re.search(rf" [RD] fsmpc_{name}_scenario$", nm, re.M)
    assert f"const fsmpc_scenario fsmpc_{name}_scenario = {{" in src
    code = re.sub(r"/\*.*?\*/", "", src, flags=re.S)
    assert not re.search(r"\b(for|while|do|goto)\b", code), "a loop in the generated data file"
    # no mutable file-scope state: every file-scope object is static const
    for line in src.splitlines():
        if re.match(r"^(static\s+)?(fsmpc_real|int32_t|int|double|float)\s+\w+\s*(\[|=|;)", line):
            pytest.fail(f"mutable file-scope object: {line}")
    assert "malloc" not in src and "free(" not in src
    assert re.findall(r"static (?!const)(\w+) (\w+)\[", src) == []
    h = g.files[f"c/fsmpc_{name}.h"]
    P = f"FSMPC_{name.upper()}_"
    prov = g.upstream["orbit"]["provenance"]
    assert f'#define {P}INPUTS_SHA256 "{prov["inputs_sha256"]}"' in h
    assert f'#define {P}TOOL_VERSION "{prov["tool_version"]}"' in h
    assert f'#define {P}PRECISION "{prec(g)}"' in h
    for sym in g.meta["symbols"]:
        assert re.search(r"/\*\*(?:(?!\*/).)*\*/\s*fsmpc_status " + sym + r"\(", h, re.S), f"{sym} undocumented"
    assert g.meta["precision"] == prec(g) and g.meta["provenance"] == prov
    assert sorted(g.meta["files"]) == sorted(k for k in g.files if k != "c/codegen.json")
    macros = re.findall(r"^#define (\w+)", h, re.M)
    assert all(m.startswith(P) or m in ("FSMPC_REAL_IS_FLOAT",) for m in macros if m != f"FSMPC_{name.upper()}_H")


def test_runtime_identical_and_deterministic(cases):
    runtime = sorted(cases["appendix_b"].meta["runtime"]["files"])
    assert runtime == sorted(f"c/{f.name}" for f in (ROOT / "templates/runtime").iterdir())
    for rel in runtime:       # byte-identical in every case package, and equal to the template
        assert {g.files[rel] for g in cases.values()} == {(ROOT / "templates/runtime" / rel[2:]).read_text()}
    assert all(sorted(g.meta["runtime"]["files"]) == runtime for g in cases.values())
    for g in cases.values():
        again = codegen_stage(g.case, g.upstream)
        assert dumps(again) == dumps(g.files), f"{g.name}: rendering twice differs"
        for rel, text in g.files.items():
            text = text if isinstance(text, str) else dumps(text)
            assert str(ROOT) not in text and "/tmp" not in text, f"{rel} contains an absolute path"
            assert not re.search(r"\d{4}-\d\d-\d\d[ T]\d\d:\d\d", text), f"{rel} contains a timestamp"
    # floats round-trip: every literal in the double source parses back to the JSON value
    g = cases["appendix_b"]
    src = g.files["c/fsmpc_appendix_b.c"]
    omega0 = g.upstream["orbit"]["virtual_fault"]["omega0"]
    assert f"#define FSMPC_APPENDIX_B_OMEGA0 {omega0!r}" in g.files["c/fsmpc_appendix_b.h"]
    K = re.search(r"_K\[15\] = \{\n\s*([^\n]*),\n", src).group(1)      # first row, row-major
    assert [float(v) for v in K.split(",")] == g.upstream["orbit"]["kappa_fb"]["K"][0]
    f32 = cases["appendix_b_f32"].files["c/fsmpc_appendix_b_f32.c"]
    assert re.search(r"\n    14\.5f, 0\.0f, 7\.25f,\n", f32)


def test_link_all_cases_into_one_binary(cases, tmp_path):
    cc = require("cc")
    names = ["appendix_b", "kth_diag", "astrobee_c2"]            # the double-precision cases
    main = ['#include <stdio.h>', *[f'#include "fsmpc_{n}.h"' for n in names], "int main(void)", "{",
            "    fsmpc_real x[6] = {1.0, 2.0, 0.3, 0.1, 0.2, 0.4}, c[6];", "    int bad = 0;"]
    main += [f"    bad += fsmpc_{n}_centre_state(x, c) != FSMPC_OK;" for n in names]
    main += ['    printf("%d\\n", bad);', "    return bad;", "}", ""]
    (tmp_path / "main.c").write_text("\n".join(main))
    inc = []
    for n in names:
        inc += ["-I", cases[n].dir]
    # one copy of the runtime (byte-identical in every package) serves every case
    srcs = [cases[n].dir / f"fsmpc_{n}.c" for n in names] + [cases[names[0]].dir / f for f in RUNTIME_C]
    run([cc, *CFLAGS, *inc, "-o", tmp_path / "all", tmp_path / "main.c", *srcs, "-lm"])
    assert run([tmp_path / "all"]).stdout.strip() == "0"
    # a header of another precision in the same translation unit is refused at compile time
    (tmp_path / "mixed.c").write_text('#include "fsmpc_appendix_b.h"\n#include "fsmpc_appendix_b_f32.h"\n'
                                      'int main(void) { return 0; }\n')
    res = subprocess.run([cc, *CFLAGS, "-I", cases["appendix_b"].dir, "-I", cases["appendix_b_f32"].dir, "-c",
                          "-o", str(tmp_path / "mixed.o"), str(tmp_path / "mixed.c")], capture_output=True, text=True)
    assert res.returncode != 0 and "generated for float" in res.stderr


def _final_error(stdout):
    return float(re.search(r"final \|e1..e5\|\^2 = (\S+)", stdout).group(1))


@pytest.mark.integration        # the example program of whole packages under valgrind and ASan/UBSan (end to end) (pytest.ini)
def test_example_under_valgrind_and_sanitizers(cases, tmp_path):
    cc, vg = require("cc"), require("valgrind")
    g = cases["appendix_b"]
    exe = tmp_path / "example"
    others = ("kth_diag", "astrobee_c2", "appendix_b_f32")
    builds = [[cc, *CFLAGS, "-g", "-O1", "-I", g.dir, "-o", exe, g.dir / "example_main.c",
               *case_sources(g.dir, "appendix_b"), "-lm"]]
    builds += [[cc, *cases[n].flags, "-g", "-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-I",
                cases[n].dir, "-o", tmp_path / f"example_{n}", cases[n].dir / "example_main.c",
                *case_sources(cases[n].dir, n), "-lm"] for n in others]
    with ThreadPoolExecutor(2) as pool:             # the compilers run side by side (2 cores)
        list(pool.map(run, builds))
    res = run([vg, "--error-exitcode=1", "--leak-check=full", "--errors-for-leak-kinds=all", "-q", exe])
    assert _final_error(res.stdout) < 1e-6, res.stdout
    # the example exercises the terminal ingredients and the eMPC (inside at the final error
    # state, outside at the offset one)
    for what in ("kappa1 terminal set (margin): status 0, inside 1", "kappa1 terminal set (margin): status 0, inside 0",
                 "kappa2 terminal set (margin): status 0, inside 1", "kappa2 terminal set (margin): status 0, inside 0",
                 "kappa1 terminal cost: status 0", "kappa2 terminal cost: status 0", "eMPC mu1: status 0"):
        assert what in res.stdout, res.stdout
    for name in others:
        h = cases[name]
        res = run([tmp_path / f"example_{name}"])
        assert _final_error(res.stdout) < (1e-6 if prec(h) == "double" else 1e-4), res.stdout


@pytest.mark.integration        # make builds and runs a whole package from another folder (end to end) (pytest.ini)
def test_makefile_fragment_relative_paths(cases, tmp_path):
    make = require("make")
    g = cases["astrobee_c2"]
    text = g.files["c/Makefile.inc"]
    assert not re.search(r"(^|\s)/", text.replace("$(@D)", "")), "absolute path in Makefile.inc"
    # use it from another directory through a relative include path
    work = tmp_path / "app"
    work.mkdir()
    rel = Path("..") / g.dir.relative_to(tmp_path) if g.dir.is_relative_to(tmp_path) else None
    if rel is None:
        shutil.copytree(g.dir, tmp_path / "gen")
        rel = Path("..") / "gen"
    (work / "Makefile").write_text(f"include {rel.as_posix()}/Makefile.inc\nall: fsmpc_astrobee_c2_example\n")
    run([make, "-s", "fsmpc_astrobee_c2_run"], cwd=work)
    assert (work / "build/fsmpc_astrobee_c2/example").exists()
    # examples/Makefile drives the same fragment (build output kept out of the repository)
    res = run([make, "-s", "-C", ROOT / "examples", f"ARTIFACTS={g.dir.parent.parent}", "CASE=astrobee_c2",
               f"FSMPC_ASTROBEE_C2_BUILD={tmp_path / 'ex'}"])
    assert _final_error(res.stdout) < 1e-6, res.stdout


def test_strict_templates_and_bad_inputs(cases):
    env = environment()
    assert env.undefined.__name__ == "StrictUndefined" and env.trim_blocks and env.lstrip_blocks
    with pytest.raises(Exception, match="undefined"):
        env.get_template("fsmpc_case.h.j2").render({})
    g = cases["appendix_b"]
    with pytest.raises(DesignError, match="orbit stage"):
        render("x", "double", {})
    stale = dict(g.upstream, kappa1=dict(g.upstream["kappa1"], provenance={"inputs_sha256": "0" * 64,
                                                                             "tool_version": "0"}))
    with pytest.raises(DesignError, match="different inputs"):
        render("appendix_b", "double", stale)
    broken = json.loads(json.dumps(g.upstream["kappa2"]))
    broken["terminal_set"]["b"] = broken["terminal_set"]["b"][:-1]
    with pytest.raises(DesignError, match="kappa2.json terminal_set.b"):
        render("appendix_b", "double", dict(g.upstream, kappa2=broken))
    with pytest.raises(DesignError, match="precision"):
        render("appendix_b", "half", g.upstream)
    # one schema, no searching: u3_max lives in kappa2.json's "cylinder", k_w in its "weights"
    no_cylinder = {k: v for k, v in g.upstream["kappa2"].items() if k != "cylinder"}
    with pytest.raises(DesignError, match="kappa2.json has no object 'cylinder'"):
        render("appendix_b", "double", dict(g.upstream, kappa2=no_cylinder))
    with pytest.raises(DesignError, match="kappa2.json: weights.k_w: missing or not > 0"):
        render("appendix_b", "double", dict(g.upstream, kappa2=dict(g.upstream["kappa2"], weights={}, k_w=0.1)))
    with pytest.raises(DesignError, match="expected the kappa1 stage"):
        render("appendix_b", "double", dict(g.upstream, kappa1=dict(g.upstream["kappa1"], stage="kappa2")))
