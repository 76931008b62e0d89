"""Tests of the C code generator (issue 5, items 1-3).

Cases generated here:
  appendix_b        design/cases/appendix_b.yaml (KTH freeflyer, F31 = F41 = F_max, C2), double,
                    with kappa1/kappa2/eMPC: the real kappa1.json, kappa2.json and
                    empc_partition.json of artifacts/appendix_b; missing or stale ones (made from
                    other inputs) fail the tests (`pipeline.py run appendix_b` remakes them).
  appendix_b_f32    the same case in single precision (compiled with -Wconversion).
  kth_diag          KTH freeflyer with F12 = F32 = F_max (C2, frame angle 3 pi / 4), synthetic
                    kappa1/kappa2 and a coupled 4-state partition (n-D search tree).
  astrobee_c2       planar Astrobee with P_SIDE_F = P_SIDE_A = f_max (C2, frame angle -pi, no four
                    opposing pairs, so no explicit allocator); orbit stage only (no kappa1, kappa2,
                    eMPC: the HAS_* = 0 path).
Every online function is compared with the Python reference (design/orbit_model.py,
design/kappa_fb.py, design/allocator.py, design/terminal.py, a linear scan of the partition) on
N = 2 000 random inputs per function and case (N_EMPC = 10 000 for the point location), including
outside-domain, huge, NaN and inf inputs.
A missing compiler or valgrind fails the tests with a message; nothing is skipped.
"""
from __future__ import annotations

import ctypes
import dataclasses
import json
import math
import re
import shutil
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from design.orbit import allocator as alloc_mod  # noqa: E402
from design.orbit import kappa_fb as kfb_mod  # noqa: E402
from design.orbit import orbit_model  # noqa: E402
from design.terminal import ingredients as terminal  # noqa: E402
from design.artifacts import dumps  # noqa: E402
from design.case import load_case  # noqa: E402
from design.codegen.stage import RUNTIME_SOURCES, DesignError, codegen_stage, environment, render  # noqa: E402
from design.codegen.inputs import empc_context  # noqa: E402
from design.empc.laws import LAW_TOL, law_table, scaled_table, table_evaluate  # noqa: E402
from design.empc.pieces import region_vertices  # noqa: E402
from design.mpqp.partition import CriticalRegion, MPQPProblem  # noqa: E402
from design.empc.verify import table_samples, verify_law_table  # noqa: E402
from design.empc.artifact import partition_json  # noqa: E402
from design.codegen.synth import kappa1_fixture, kappa2_fixture, voronoi_partition, voronoi_regions  # noqa: E402
from design.orbit.stage import orbit_stage  # noqa: E402

N = 2_000                 # random inputs per function and case (each kind of input >= 100 times)
N_EMPC = 10_000           # point location: the real partition has 13 429 regions
CFLAGS = ["-std=c99", "-Wall", "-Wextra", "-Wconversion", "-Werror", "-pedantic"]
TEST_API = "-DFSMPC_ENABLE_TEST_API"
RUNTIME_C = list(RUNTIME_SOURCES)          # the runtime's .c files, as the package lists them
OK, OUTSIDE_PARTITION, OUTSIDE_TERMINAL_SET, NONFINITE, INFEASIBLE, NULL_ARG = range(6)
CORRUPT = 6
TOL = {"double": 1e-12, "float": 2e-4}
SENTINEL = 1234.5
REPORT = {}                       # function -> max error, printed at the end (pytest -s)


def require(tool):
    path = shutil.which(tool)
    if path is None:
        pytest.fail(f"'{tool}' is not on PATH: the code generator tests compile and run the generated C "
                    f"and need it (apt-get install gcc valgrind)")
    return path


def run(cmd, **kw):
    res = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, **kw)
    if res.returncode != 0:
        pytest.fail(f"command failed ({res.returncode}): {' '.join(map(str, cmd))}\n{res.stdout}\n{res.stderr}")
    return res


# --- generating the cases ----------------------------------------------------------------------
def _temp_case(tmp, name, robot, faults):
    text = (ROOT / "design/cases/appendix_b.yaml").read_text()
    text = text.replace("name: appendix_b", f"name: {name}")
    text = text.replace("../robots/kth_freeflyer.yaml", str(ROOT / "design/robots" / robot))
    text = re.sub(r"faults:\n(  .*\n)+", "faults:\n" + "".join(f"  {k}: {v}\n" for k, v in faults.items()), text)
    path = tmp / f"{name}.yaml"
    path.write_text(text)
    return load_case(path)


def _json(obj):
    return json.loads(dumps(obj))


def _appendix_b_upstream(case, orbit):
    """The committed kappa1/kappa2/eMPC artifacts of Appendix B, checked against the case's inputs."""
    up = {"orbit": orbit}
    for key, fname in (("kappa1", "kappa1.json"), ("kappa2", "kappa2.json"), ("empc", "empc_partition.json")):
        path = ROOT / "artifacts/appendix_b" / fname
        if not path.exists():
            pytest.fail(f"artifacts/appendix_b/{fname} is missing: run `pipeline.py run appendix_b`")
        real = json.loads(path.read_text())
        if real.get("provenance", {}).get("inputs_sha256") != case.inputs_sha256:
            pytest.fail(f"artifacts/appendix_b/{fname} is stale (made from other inputs): "
                        f"run `pipeline.py run appendix_b`")
        up[key] = real
    return up


@pytest.fixture(scope="module", autouse=True)
def report():
    """Prints the max C-vs-Python error per function after the module (run pytest -s to see it)."""
    yield REPORT
    if REPORT:
        width = max(len(k) for k in REPORT)
        print("\nC vs Python: max |C - Py| / max(1, |Py|) per function and case")
        for k in sorted(REPORT):
            v = REPORT[k]
            print(f"  {k:<{width}}  " + (f"{v['max_error']:.3e}  statuses {v['statuses']}" if isinstance(v, dict)
                                         else str(v)))


@pytest.fixture(scope="module")
def cases(tmp_path_factory, c_build, voronoi_4d):
    cc = require("cc")
    tmp = tmp_path_factory.mktemp("codegen")
    specs = {}
    base = load_case(ROOT / "design/cases/appendix_b.yaml")
    orbit = _json(orbit_stage(base))
    up = _appendix_b_upstream(base, orbit)
    specs["appendix_b"] = (base, up)
    f32 = dataclasses.replace(base, name="appendix_b_f32",
                              tuning=dataclasses.replace(base.tuning, precision="float"))
    specs["appendix_b_f32"] = (f32, up)
    kd = _temp_case(tmp, "kth_diag", "kth_freeflyer.yaml", {"F12": 1.75, "F32": 1.75})
    o = _json(orbit_stage(kd))
    specs["kth_diag"] = (kd, {"orbit": o, "kappa1": kappa1_fixture(o["provenance"], seed=11),
                              "kappa2": kappa2_fixture(o["provenance"], seed=12, sides=6),
                              "empc": voronoi_partition(4, 40, seed=3, provenance=o["provenance"],
                                                        table=voronoi_4d[1])})
    regions = {"kth_diag": voronoi_4d[0]}   # what the synthetic table was built from (conftest)
    ab = _temp_case(tmp, "astrobee_c2", "astrobee_planar.yaml", {"P_SIDE_F": 0.6, "P_SIDE_A": 0.6})
    specs["astrobee_c2"] = (ab, {"orbit": _json(orbit_stage(ab))})
    out = {}
    for name, (case, upstream) in specs.items():
        files = codegen_stage(case, upstream)
        folder = tmp / name
        for rel, content in files.items():
            (folder / rel).parent.mkdir(parents=True, exist_ok=True)
            (folder / rel).write_text(content if isinstance(content, str) else dumps(content))
        cdir = folder / "c"
        flags = CFLAGS + [f"-DFSMPC_REAL_IS_FLOAT={int(case.tuning.precision == 'float')}"]
        lib = cdir / f"libfsmpc_{name}.so"
        c_build(cc, [*flags, TEST_API, "-O1"], case_sources(cdir, name), lib)   # runtime objects shared
        out[name] = SimpleNamespace(name=name, case=case, upstream=upstream, files=files, dir=cdir,
                                    meta=files["c/codegen.json"], lib=lib, flags=flags, regions=regions.get(name))
    for g in out.values():
        g.c = CLib(g.lib, g.case.tuning.precision)
    return out


def case_sources(cdir, name):
    """The case's data file and the runtime sources of its package."""
    return [cdir / f"fsmpc_{name}.c", *[cdir / f for f in RUNTIME_C]]


# --- ctypes -----------------------------------------------------------------------------------
class CLib:
    def __init__(self, path, precision):
        self.dll = ctypes.CDLL(str(path))
        self.precision = precision
        self.dtype = np.float64 if precision == "double" else np.float32

    def __call__(self, name, *args):
        fn = getattr(self.dll, name)
        fn.restype = ctypes.c_int
        return fn(*[None if a is None else (ctypes.byref(a) if isinstance(a, ctypes.c_int32)
                                          else a.ctypes.data_as(ctypes.c_void_p)) for a in args])

    def out(self, n):
        return np.full(n, SENTINEL, dtype=self.dtype)


# --- random inputs ------------------------------------------------------------------------------
def samples(rng, n, scale, precision="double", nonfinite=True):
    """n x d inputs: 70 % in the domain, 10 % far outside, 5 % huge (overflow), 15 % NaN/inf."""
    scale = np.asarray(scale, float)
    d = len(scale)
    X = rng.uniform(-1, 1, (n, d)) * scale
    kind = rng.choice(4, n, p=[0.7, 0.1, 0.05, 0.15])
    far = kind == 1
    X[far] *= 10 ** rng.uniform(1, 6, (far.sum(), 1))
    huge = np.flatnonzero(kind == 2)
    top = 307 if precision == "double" else 37
    for i in huge:
        j = rng.integers(d)
        X[i, j] = rng.choice([-1, 1]) * 10 ** rng.uniform(top - 150 if precision == "double" else 20, top)
    if nonfinite:
        for i in np.flatnonzero(kind == 3):
            for j in rng.choice(d, rng.integers(1, d + 1), replace=False):
                X[i, j] = rng.choice([np.nan, np.inf, -np.inf])
    if precision == "float":
        with np.errstate(over="ignore"):
            X = X.astype(np.float32).astype(np.float64)
    return X


def err(c, py):
    c, py = np.asarray(c, float), np.asarray(py, float)
    return float(np.max(np.abs(c - py)) / max(1.0, float(np.max(np.abs(py)))))


class Tally:
    """Per-function comparison bookkeeping."""

    def __init__(self, g, fn):
        self.key = f"{g.name}:{fn}"
        self.tol = TOL[g.case.tuning.precision]
        self.max = 0.0
        self.statuses = {}
        self.bad = []

    def status(self, st):
        self.statuses[st] = self.statuses.get(st, 0) + 1

    def compare(self, i, c, py, scale=None):
        """scale: magnitude of the terms summed into py (for results with cancellation)."""
        e = err(c, py) if scale is None else float(np.max(np.abs(np.asarray(c, float) - py))) / max(1.0, scale)
        self.max = max(self.max, e)
        if not e <= self.tol:
            self.bad.append(f"sample {i}: error {e:.3g}, C {np.asarray(c).tolist()} Python {np.asarray(py).tolist()}")

    def fail(self, i, msg):
        self.bad.append(f"sample {i}: {msg}")

    def done(self, n_min=N):
        REPORT[self.key] = {"max_error": self.max, "statuses": dict(sorted(self.statuses.items()))}
        assert not self.bad, f"{self.key}: {len(self.bad)} mismatches, first: " + "; ".join(self.bad[:3])
        assert sum(self.statuses.values()) >= n_min or self.key.endswith("_null")


def finite(*xs):
    return all(np.all(np.isfinite(np.asarray(x, float))) for x in xs)


def expect_untouched(t, i, outs):
    for o in outs:
        if o is not None and not np.all(o == SENTINEL):
            t.fail(i, f"output written on a failing status: {o.tolist()}")


# --- generic runner -----------------------------------------------------------------------------
def compare_function(g, fn, inputs, n_out, py, ok_statuses=(OK,), n_min=N):
    """inputs: list of n x d arrays (or None for NULL); py(row inputs) -> (status, outputs or None).
    Outputs are compared when both sides return a status in ok_statuses; otherwise they must be
    untouched."""
    t = Tally(g, fn)
    sym = f"fsmpc_{g.name}_{fn}"
    for i in range(len(next(a for a in inputs if a is not None))):
        args_in = [None if a is None else np.ascontiguousarray(a[i], dtype=g.c.dtype) for a in inputs]
        outs = [g.c.out(k) if k else None for k in n_out]
        st = g.c(sym, *args_in, *outs)
        t.status(st)
        rows = [None if a is None else a[i] for a in inputs]
        with np.errstate(all="ignore"):
            pst, pout = py(*rows)
        if st != pst:
            if not (lenient(g, rows) and {st, pst} <= {OK, NONFINITE}):
                t.fail(i, f"status C {st}, Python {pst}, input {[None if r is None else r.tolist() for r in rows]}")
            elif st == NONFINITE:
                expect_untouched(t, i, outs)
            continue
        if st in ok_statuses:
            for o, p in zip(outs, pout):
                if o is None:
                    continue
                if not finite(o):
                    t.fail(i, f"non-finite output {o.tolist()} with status {st}")
                else:
                    t.compare(i, o, p)
        else:
            expect_untouched(t, i, outs)
    t.done(n_min)
    return t


def lenient(g, rows):
    """Float builds overflow where the double Python reference does not: for finite inputs beyond
    1e18 the status may be FSMPC_NONFINITE_INPUT in C and OK in Python (outputs then untouched)."""
    vals = np.concatenate([np.ravel(r) for r in rows if r is not None])
    vals = vals[np.isfinite(vals)]
    return _prec(g) == "float" and vals.size > 0 and np.abs(vals).max() > 1e18


def pyguard(fn):
    """Wrap a Python reference: non-finite input or output -> NONFINITE."""
    def wrapped(*rows):
        if not finite(*[r for r in rows if r is not None]):
            return NONFINITE, None
        st, outs = fn(*rows)
        if outs is not None and not finite(*outs):
            return NONFINITE, None
        return st, outs
    return wrapped


# --- the tests ------------------------------------------------------------------------------------
ALL = ["appendix_b", "appendix_b_f32", "kth_diag", "astrobee_c2"]


def _prec(g):
    return g.case.tuning.precision


ALPHA_MAX = {"double": 2.0 ** 40, "float": 2.0 ** 20}      # FSMPC_ALPHA_MAX of fsmpc_types.h


def wrap_alpha(v, precision):
    """v with v[5] = alpha wrapped to [-pi, pi] (the C runtime: (-pi, pi]); NaN (-> status
    FSMPC_NONFINITE_INPUT) beyond the accepted range |alpha| <= FSMPC_ALPHA_MAX."""
    v = np.array(v, float)
    a = v[5]
    v[5] = math.remainder(a, 2 * math.pi) if np.isfinite(a) and abs(a) <= ALPHA_MAX[precision] else np.nan
    return v


@pytest.mark.parametrize("name", ALL)
def test_centre_and_error_state(cases, name):
    g = cases[name]
    vf = g.upstream["orbit"]["virtual_fault"]
    rng = np.random.default_rng(1)
    X = samples(rng, N, [5, 5, 7, 2, 2, 2], _prec(g))
    t = compare_function(g, "centre_state", [X], [6], pyguard(
        lambda x: (OK, [wrap_alpha(orbit_model.centre_state(x, vf["radius"], vf["frame_angle"]), _prec(g))])))
    assert t.statuses.get(OK, 0) > N // 2
    C = samples(rng, N, [5, 5, 2, 2, 2, 7], _prec(g))
    R = samples(rng, N, [5, 5, 2, 2], _prec(g))
    compare_function(g, "error_state", [C, R], [6], pyguard(
        lambda c, r: (OK, [wrap_alpha(orbit_model.error_state(c, vf["omega0"], r[:2], r[2:]), _prec(g))])))
    compare_function(g, "error_state", [C, None], [6], pyguard(
        lambda c, r: (OK, [wrap_alpha(orbit_model.error_state(c, vf["omega0"]), _prec(g))])))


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
    F = samples(rng, N, [4, 4, 1], _prec(g))

    def py_trunc(f):
        ft, gam = kfb_mod.truncate(f, U)
        return OK, [ft, [gam]]
    compare_function(g, "truncate", [F], [3, 1], pyguard(py_trunc))
    E = samples(rng, N, [5, 5, 2, 2, 1, 7], _prec(g))
    A = samples(rng, N, [0.2, 0.2], _prec(g))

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
    F = samples(rng, N, [4, 4, 1], _prec(g))
    compare_function(g, "local_to_body", [F], [3], pyguard(lambda f: (OK, [_to_body(o, f)])))
    D = np.array(o["robot"]["D"])
    n = D.shape[1]
    T = samples(rng, N, [2] * n, _prec(g))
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
    rand = samples(rng, N - N // 2, [4, 5, 1.5], _prec(g))
    demands = np.vstack([inside, rand])
    if _prec(g) == "float":
        demands = demands.astype(np.float32).astype(float)

    def py_alloc(f):
        a = pa.allocate(f)
        return (OK, [a.forces]) if a.feasible else (INFEASIBLE, None)
    t = compare_function(g, "allocate", [demands], [n], pyguard(py_alloc)) if _prec(g) == "double" else None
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
    X = samples(rng, n, [5, 5, 7, 2, 2, 2], _prec(g))
    R = samples(rng, n, [5, 5, 1, 1, 0.2, 0.2], _prec(g))
    py = pyguard(_py_evaluate(o, _U(g), _gains(g), pa, _prec(g), g.case))
    t = compare_function(g, "evaluate_kfb", [X, R], [n_out], py, n_min=n)
    assert t.statuses.get(INFEASIBLE, 0) == 0, "kappa_fb's truncated demand must always be realisable"
    compare_function(g, "evaluate_kfb", [X, None], [n_out], py, n_min=n)


def _empc_data(g):
    """(the law partition JSON, its regions [(A, b)] where the test knows them (the synthetic
    partition), else None: the committed law partition stores no regions)."""
    d = g.upstream["empc"]
    regs = None if g.regions is None else [(r.A, r.b) for r in g.regions]
    return d, regs


class Margins:
    """Linear-scan reference for point location: the margin max_i (A_r x - b_r)_i of region r
    (<= 0 inside). ``batch`` finds, exactly, the first region containing x within tol: only regions
    whose tol-inflated polytope has x in its bounding box can (a prefilter, no approximation)."""

    def __init__(self, regs, tol):
        self.regs = regs
        self.tol = tol
        self.A = np.vstack([A for A, _ in regs])
        self.b = np.concatenate([b for _, b in regs])
        self.starts = np.cumsum([0] + [len(b) for _, b in regs[:-1]])
        boxes = [region_vertices(A, b + tol * np.linalg.norm(A, axis=1), 1.0) for A, b in regs]
        self.lo = np.array([V.min(axis=0) for V in boxes]) - 1e-12
        self.hi = np.array([V.max(axis=0) for V in boxes]) + 1e-12

    def __call__(self, x):
        return np.maximum.reduceat(self.A @ x - self.b, self.starts)

    def one(self, r, x):
        A, b = self.regs[r]
        return float(np.max(A @ x - b))

    def batch(self, X):
        """For each (finite) row of X: first region within tol (-1 if none), its margin, and the
        smallest margin over all regions if below tol (else +inf)."""
        if not hasattr(self, "Apad"):
            mmax = max(len(b) for _, b in self.regs)
            self.Apad = np.zeros((len(self.regs), mmax, self.A.shape[1]))
            self.bpad = np.full((len(self.regs), mmax), np.inf)
            for r, (A, b) in enumerate(self.regs):
                self.Apad[r, :len(b)], self.bpad[r, :len(b)] = A, b
        first, at_first, low = np.full(len(X), -1), np.full(len(X), np.inf), np.full(len(X), np.inf)
        step = max(1, 4_000_000 // len(self.regs))
        for k in range(0, len(X), step):
            P = X[k:k + step]
            cand = np.ones((len(P), len(self.regs)), bool)
            for j in range(P.shape[1]):
                cand &= (P[:, j, None] >= self.lo[None, :, j]) & (P[:, j, None] <= self.hi[None, :, j])
            pi, ri = np.nonzero(cand)                       # row-major: regions in order per point
            m = np.max(np.einsum("pkj,pj->pk", self.Apad[ri], P[pi]) - self.bpad[ri], axis=1)
            np.minimum.at(low, k + pi, m)
            hit = m <= self.tol
            pi_h, ri_h, m_h = pi[hit], ri[hit], m[hit]
            keep = np.r_[True, pi_h[1:] != pi_h[:-1]] if len(pi_h) else np.zeros(0, bool)
            first[k + pi_h[keep]], at_first[k + pi_h[keep]] = ri_h[keep], m_h[keep]
        low[low > self.tol] = np.inf
        return first, at_first, low


def _located(st, reg):
    """locate's result as the status of evaluate: region -1 (outside) -> FSMPC_OUTSIDE_PARTITION."""
    return OUTSIDE_PARTITION if st == OK and reg.value == -1 else st


def _input_set(d):
    uc = d["problem"].get("input_constraints") or {}
    return SimpleNamespace(A=np.array(uc["A"], float), b=np.array(uc["b"], float)) if uc.get("A") else None


def _law(g, r, x):
    """u0 = F x + g of region r of the synthetic partition, truncated (Def. 10) into the input set."""
    R = g.regions[r]
    u = R.F @ x + R.g
    U = _input_set(g.upstream["empc"])
    return u if U is None else kfb_mod.truncate(u, U)[0]


def _empc_points(g, table, regs, rng):
    """N_EMPC states: 10 % at region vertices (or near the tree's planes without regions), 40 %
    inside random regions (or uniform in the feasible set), the rest (with non-finite ones) around
    the box."""
    if regs is not None:
        verts = [region_vertices(A, b, 1.0) for A, b in regs]
        pts = np.vstack(verts)
        lo, hi = pts.min(axis=0), pts.max(axis=0)
    else:
        tree = scaled_table(table)["tree"]     # (a normalized table: its scale written out)
        lo, hi = np.asarray(tree["box_lo"]), np.asarray(tree["box_hi"])
    mid, half = (lo + hi) / 2, (hi - lo) / 2 * 1.25
    X = mid + samples(rng, N_EMPC, half, _prec(g))
    k = N_EMPC // 10
    if regs is not None:
        X[:k] = pts[rng.integers(len(pts), size=k)]
        for i in range(k, 5 * k):
            Vr = verts[rng.integers(len(regs))]
            X[i] = rng.dirichlet(np.ones(len(Vr))) @ Vr
    else:
        problem = MPQPProblem.from_json(g.upstream["empc"]["problem"])
        X[:k] = table_samples(problem, table, 4 * k, int(rng.integers(1 << 30)))[-k:]
        inside = []                            # inside the feasible set (the walk finds a law)
        while len(inside) < 4 * k:
            Y = rng.uniform(lo, hi, size=(4 * k, len(lo)))
            inside.extend(Y[table_evaluate(table, Y)[0] >= 0])
        X[k:5 * k] = np.array(inside[:4 * k])
    if _prec(g) == "float":
        with np.errstate(over="ignore"):
            X = X.astype(np.float32).astype(float)
    return X, k


def _c_evaluator(g, nu):
    """verify_law_table's c_evaluate from the test's compiled case library."""
    def evaluate(X, m):
        st, U = np.zeros(len(X), np.int32), np.full((len(X), nu), np.nan)
        for i, x in enumerate(X):
            u, law = g.c.out(nu), ctypes.c_int32(-7)
            st[i] = g.c(f"fsmpc_{g.name}_empc_evaluate", np.ascontiguousarray(x, g.c.dtype), u, law)
            if st[i] == OK:
                U[i] = u
        return st, U
    return evaluate


@pytest.mark.parametrize("name", ["appendix_b", "appendix_b_f32", "kth_diag"])
def test_empc(cases, name):
    """Law-table point location and law in C vs the Python reference walk of the same table
    (design/empc/laws.py table_evaluate: the same label in double); vs the regions (a linear scan)
    where the test knows them (synthetic partition): away from region boundaries (by more than the
    band) C returns the region's law and says outside exactly where no region contains x; for the
    committed appendix_b law partition (no regions stored) vs direct QP solves (design/empc/verify.py:
    0 holes, max_law_error_c <= 1e-8 in double); mu = the two axis laws."""
    g = cases[name]
    d, regs = _empc_data(g)
    table = empc_context(d, _prec(g))["table"]
    nx, nu = table["nx"], table["nu"]
    band = (1e-7 if _prec(g) == "double" else 1e-4) * table["scale"]
    margins = None if regs is None else Margins(regs, 1e-9 * table["scale"])
    rng = np.random.default_rng(5)
    X, k = _empc_points(g, table, regs, rng)
    t = Tally(g, "empc_evaluate")
    sym = f"fsmpc_{name}_empc_"
    fin = np.array([finite(x) for x in X])
    py_law, py_u = np.full(N_EMPC, -2), np.full((N_EMPC, nu), np.nan)
    py_law[fin], py_u[fin] = table_evaluate(table, X[fin])[:2]
    U = _input_set(d)
    merge = LAW_TOL * table["scale"]           # merged laws agree with each member's to this per coefficient
    first, at_first, low = np.full(N_EMPC, -1), np.full(N_EMPC, np.inf), np.full(N_EMPC, np.inf)
    if margins is not None:
        first[fin], at_first[fin], low[fin] = margins.batch(X[fin])
    for i, x in enumerate(X):
        xc = np.ascontiguousarray(x, g.c.dtype)
        u, law, law_loc = g.c.out(nu), ctypes.c_int32(-7), ctypes.c_int32(-7)
        st = g.c(sym + "evaluate", xc, u, law)
        st_loc = g.c(sym + "locate", xc, law_loc)
        t.status(st)
        if not fin[i]:
            if not (st == st_loc == NONFINITE and law.value == -7):
                t.fail(i, f"non-finite input: statuses {st}, {st_loc}, law {law.value}")
            expect_untouched(t, i, [u])
            continue
        if st_loc != OK or law_loc.value != law.value:
            t.fail(i, f"locate ({st_loc}, {law_loc.value}) and evaluate ({st}, {law.value}) disagree")
        if _prec(g) == "double" and law.value != py_law[i]:
            t.fail(i, f"C law {law.value}, Python reference walk {py_law[i]}")
        if st == OK and py_law[i] >= 0:            # C = the table's law (the same walk in Python)
            t.compare(i, u, py_u[i] if U is None else kfb_mod.truncate(py_u[i], U)[0])
        if margins is None:
            if st not in (OK, OUTSIDE_PARTITION):
                t.fail(i, f"status {st}")
            continue
        if st == OK and at_first[i] < -band:       # inside its region by more than the band
            pu = _law(g, int(first[i]), x)
            if not np.max(np.abs(u - pu)) <= merge * (1 + np.abs(x).sum()) + TOL[_prec(g)] * max(1, np.abs(pu).max()):
                t.fail(i, f"law {law.value} differs from region {first[i]}'s by {np.max(np.abs(u - pu)):.3g}")
        elif st == OUTSIDE_PARTITION:
            if law.value != -1 or low[i] < -band:
                t.fail(i, f"outside (law {law.value}), but x is inside a region by {-low[i]:.3g}")
            expect_untouched(t, i, [u])
        elif st == OK and first[i] < 0 and low[i] == np.inf and margins(x).min() > band:
            t.fail(i, "a law outside every region")
        elif st not in (OK, OUTSIDE_PARTITION):
            t.fail(i, f"status {st}")
    assert t.statuses.get(OK, 0) > N_EMPC // 2 and t.statuses.get(OUTSIDE_PARTITION, 0) > N_EMPC // 20
    t.done()
    if regs is None and _prec(g) == "double":   # independent: the direct QP (the partition's definition)
        rep = verify_law_table(MPQPProblem.from_json(d["problem"]), table, samples=1500, seed=6,
                               c_evaluate=_c_evaluator(g, nu))
        assert rep["ok"] and rep["holes"] == 0 and rep["max_law_error_c"] <= 1e-8, rep
    _check_mu(g, table, margins, X, k, band, merge, rng)


def _check_mu(g, table, margins, X, k, band, merge, rng):
    """mu on (e1..e4): separable = two axis evaluations, coupled = one."""
    nx, nu, U = table["nx"], table["nu"], _input_set(g.upstream["empc"])
    p, q = rng.integers(k, N_EMPC, size=N_EMPC // 4), rng.integers(k, N_EMPC, size=N_EMPC // 4)
    E = np.column_stack([X[p, 0], X[q, 0], X[p, 1], X[q, 1]]) if nx == 2 else X[p]
    axes = [E[:, [0, 2]], E[:, [1, 3]]] if nx == 2 else [E]
    tm = Tally(g, "empc_mu")
    for i, e in enumerate(E):
        mu = g.c.out(2)
        st = g.c(f"fsmpc_{g.name}_empc_mu", np.ascontiguousarray(e, g.c.dtype), mu)
        tm.status(st)
        if not finite(e):
            if st != NONFINITE:
                tm.fail(i, f"status {st} for a non-finite input")
            continue
        if st != OK:
            continue
        tab = np.concatenate([table_evaluate(table, A[i:i + 1])[1][0] for A in axes])
        tm.compare(i, mu, tab if U is None else np.concatenate(
            [kfb_mod.truncate(tab[j * nu:(j + 1) * nu], U)[0] for j in range(len(axes))]))
        if margins is None:
            continue
        ax = [margins.batch(A[i:i + 1]) for A in axes]
        if all(a[1][0] < -band for a in ax):
            own = np.concatenate([_law(g, int(a[0][0]), A[i]) for a, A in zip(ax, axes)])
            if not np.max(np.abs(mu - own)) <= merge * (1 + np.abs(e).sum()) + TOL[_prec(g)]:
                tm.fail(i, f"mu differs from the regions' laws by {np.max(np.abs(mu - own)):.3g}")
    assert tm.statuses.get(OK, 0) > N_EMPC // 40
    tm.done()


def _set_extent(ts):
    """Half-widths of the bounding box of a terminal set (design/terminal.py formats)."""
    if ts["kind"] == "ellipsoid":
        return np.sqrt(float(ts["beta"]) * np.diag(np.linalg.inv(np.array(ts["P"]))))
    from scipy.optimize import linprog
    A, b = np.array(ts["A"]), np.array(ts["b"])
    ext = [max(-linprog(s * np.eye(4)[j], A_ub=A, b_ub=b, bounds=[(None, None)] * 4).fun for s in (1, -1))
           for j in range(4)]
    return np.array([*ext, float(ts["e5_max"])])


@pytest.mark.parametrize("name", ["appendix_b", "appendix_b_f32", "kth_diag"])
def test_terminal_ingredients(cases, name):
    g = cases[name]
    rng = np.random.default_rng(6)
    for k in ("kappa1", "kappa2"):
        part = g.upstream[k]
        scale = 1.1 * _set_extent(part["terminal_set"])
        E = samples(rng, N, scale, _prec(g))
        compare_function(g, f"{k}_terminal_cost", [E], [1], pyguard(
            lambda e: (OK, [[terminal.terminal_cost(part["terminal_cost"], e)]])))

        def py_set(e):
            gmax = float(np.max(terminal.terminal_set_constraints(part["terminal_set"], e)))
            return (OK if gmax <= 0 else OUTSIDE_TERMINAL_SET), [[gmax]]
        t = Tally(g, f"{k}_in_terminal_set")
        for i, e in enumerate(E):
            mg, ins = g.c.out(1), ctypes.c_int32(-7)
            st = g.c(f"fsmpc_{name}_{k}_in_terminal_set", np.ascontiguousarray(e, g.c.dtype), ins, mg)
            if st == OK:            # membership is a result (inside = 1/0), not a status
                if ins.value not in (0, 1):
                    t.fail(i, f"inside = {ins.value}")
                st = OK if ins.value == 1 else OUTSIDE_TERMINAL_SET
            elif ins.value != -7:
                t.fail(i, f"inside written with status {st}")
            t.status(st)
            with np.errstate(all="ignore"):
                pst, pout = pyguard(py_set)(e)
            if pst == NONFINITE or st == NONFINITE:
                if st != pst and not lenient(g, [e]):
                    t.fail(i, f"status C {st}, Python {pst}")
                expect_untouched(t, i, [mg])
                continue
            t.compare(i, mg, pout[0])
            gm = pout[0][0]
            if st != pst and abs(gm) > 10 * TOL[_prec(g)] * max(1.0, abs(gm)):
                t.fail(i, f"membership C {st}, Python {pst}, margin {gm}")
        t.done()
        assert t.statuses.get(OK, 0) > 50 and t.statuses.get(OUTSIDE_TERMINAL_SET, 0) > 100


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
    suffix = "_f" if _prec(g) == "float" else "_d"           # the runtime's link names carry the precision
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
    assert f'#define {P}PRECISION "{_prec(g)}"' in h
    for sym in g.meta["symbols"]:
        assert re.search(r"/\*\*(?:(?!\*/).)*\*/\s*fsmpc_status " + sym + r"\(", h, re.S), f"{sym} undocumented"
    assert g.meta["precision"] == _prec(g) and g.meta["provenance"] == prov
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
        assert _final_error(res.stdout) < (1e-6 if _prec(h) == "double" else 1e-4), res.stdout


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
    with pytest.raises(DesignError, match="kappa2.json weights has no 'k_w'"):
        render("appendix_b", "double", dict(g.upstream, kappa2=dict(g.upstream["kappa2"], weights={}, k_w=0.1)))
    with pytest.raises(DesignError, match="expected the kappa1 stage"):
        render("appendix_b", "double", dict(g.upstream, kappa1=dict(g.upstream["kappa1"], stage="kappa2")))


def test_law_tree_matches_linear_scan(voronoi_4d):
    """The law tree (design/empc/) gives every state the law of the region containing it (the
    first, by a linear scan) and "outside" where none does; rebuilding gives the same tree (2-D,
    and a small 4-D partition: the shared 40-cell one is built once per session)."""
    for nx, cells, seed in ((2, 200, 7), (4, 40, 3)):
        regs, table = voronoi_4d if nx == 4 else (voronoi_regions(nx, cells, seed=seed)[0], None)
        table = law_table(regs) if table is None else table
        rng = np.random.default_rng(seed)
        box = np.array([5.0, 1.5] if nx == 2 else [5, 5, 1.5, 1.5])
        X = rng.uniform(-1.1 * box, 1.1 * box, (2000, nx))
        margins = Margins([(r.A, r.b) for r in regs], 1e-9)
        first, at_first, _ = margins.batch(X)
        law = table_evaluate(table, X)[0]
        clear = (at_first < -1e-7) | (first < 0)
        want = np.where(first >= 0, np.asarray(table["region_law"])[np.maximum(first, 0)], -1)
        assert np.array_equal(law[clear], want[clear])
        if nx == 2:
            assert again_equal(law_table(regs)["tree"], table["tree"])
    small = voronoi_regions(4, 12, seed=8)[0]
    assert again_equal(law_table(small)["tree"], law_table(small)["tree"])


def again_equal(a, b):
    return json.dumps(a, default=lambda v: np.asarray(v).tolist()) == json.dumps(b, default=lambda v: np.asarray(v).tolist())


def _handmade_partition(split, provenance):
    """u = clip(-x1, -1, 1) on the box |x1| <= 3, |x2| <= 2 in three regions (or u = -x1 in one
    region when not split), cost x1^2 + x2^2 + 1/4."""
    box = ([[0, 1.0], [0, -1.0]], [2.0, 2.0])

    def region(lo, hi, F, g):
        A = np.array([[1.0, 0.0], [-1.0, 0.0], *box[0]])
        return CriticalRegion(A, np.array([hi, -lo, *box[1]]), np.array([F]), np.array([g]), np.eye(2),
                              np.zeros(2), 0.25, ())
    regions = ([region(-3, -1, [0.0, 0.0], 1.0), region(-1, 1, [-1.0, 0.0], 0.0), region(1, 3, [0.0, 0.0], -1.0)]
               if split else [region(-3, 3, [-1.0, 0.0], 0.0)])
    problem = {"A": [[1, 0.1], [0, 1]], "B": [[0], [0.1]], "Q": [[1, 0], [0, 1]], "R": [[10]], "P": [[1, 0], [0, 1]],
               "horizon": 1, "state_constraints": {"A": [], "b": []}, "input_constraints": {"A": [], "b": []},
               "terminal_set": {"A": [], "b": []}}
    table = law_table(regions)
    return _json(partition_json("separable", {"kind": "own", "scale": None}, problem, table, provenance)), table


@pytest.mark.parametrize("split", [True, False])
def test_handmade_partition(cases, tmp_path, split):
    cc = require("cc")
    g = cases["astrobee_c2"]
    orbit = g.upstream["orbit"]
    part, built = _handmade_partition(split, orbit["provenance"])
    files, ctx = render("hand", "double", {"orbit": orbit, "empc": part})
    assert ctx["empc"]["n_laws"] == (3 if split else 1)
    for rel, text in files.items():
        (tmp_path / Path(rel).name).write_text(text)
    lib = tmp_path / "libhand.so"
    run([cc, *CFLAGS, "-fPIC", "-shared", "-o", lib, *case_sources(tmp_path, "hand"), "-lm"])
    c = CLib(lib, "double")
    rng = np.random.default_rng(9)
    X = rng.uniform([-4, -3], [4, 3], (2000, 2))
    for x in X:
        u, reg = c.out(1), ctypes.c_int32(-7)
        st = c("fsmpc_hand_empc_evaluate", np.ascontiguousarray(x), u, reg)
        if abs(x[0]) <= 3 and abs(x[1]) <= 2:
            assert st == OK and u[0] == (np.clip(-x[0], -1, 1) if split else -x[0])
            want = built["region_law"][int(np.searchsorted([-1, 1], x[0]))] if split else 0
            assert reg.value == want
        else:
            assert st == OUTSIDE_PARTITION and reg.value == -1 and u[0] == SENTINEL
    mu = c.out(2)
    assert c("fsmpc_hand_empc_mu", np.array([0.5, -2.0, 0.1, 0.0]), mu) == OK
    assert mu.tolist() == [-0.5, 1.0 if split else 2.0]
