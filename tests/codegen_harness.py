"""The C code generator's test harness (issue 5, items 1-3): the generated cases, ctypes access,
random inputs and the C-vs-Python comparison; the tests are tests/test_codegen.py (orbit, kappa_fb,
allocator, packaging) and tests/test_codegen_terminal.py (eMPC point location and law, terminal
ingredients, law tree).

Cases generated here (conftest's session fixture ``cases``):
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
N = 1 000 random inputs per function and case (N_EMPC = 5 000 for the point location), including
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
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from design.artifacts import dumps  # noqa: E402
from design.case import load_case  # noqa: E402
from design.codegen.stage import RUNTIME_SOURCES, codegen_stage  # noqa: E402
from design.codegen.synth import kappa1_fixture, kappa2_fixture, voronoi_partition  # noqa: E402
from design.orbit.stage import orbit_stage  # noqa: E402

N = 1_000                 # random inputs per function and case (each kind of input >= 100 times)
N_EMPC = 5_000            # point location: the real partition has 13 429 regions
CFLAGS = ["-std=c99", "-Wall", "-Wextra", "-Wconversion", "-Werror", "-pedantic"]
TEST_API = "-DFSMPC_ENABLE_TEST_API"
RUNTIME_C = list(RUNTIME_SOURCES)          # the runtime's .c files, as the package lists them
OK, OUTSIDE_PARTITION, OUTSIDE_TERMINAL_SET, NONFINITE, INFEASIBLE, NULL_ARG = range(6)
CORRUPT = 6
TOL = {"double": 1e-12, "float": 2e-4}
SENTINEL = 1234.5
REPORT = {}                       # function -> max error, printed after the session (pytest -s)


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


def as_json(obj):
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


def print_report():
    """Prints the max C-vs-Python error per function (conftest, after the session; pytest -s shows it)."""
    if REPORT:
        width = max(len(k) for k in REPORT)
        print("\nC vs Python: max |C - Py| / max(1, |Py|) per function and case")
        for k in sorted(REPORT):
            v = REPORT[k]
            print(f"  {k:<{width}}  " + (f"{v['max_error']:.3e}  statuses {v['statuses']}" if isinstance(v, dict)
                                         else str(v)))


def build_cases(tmp, c_build, voronoi_4d):
    """The four generated and compiled cases of the module docstring, by name (conftest's session
    fixture ``cases``; c_build and voronoi_4d are conftest's fixtures)."""
    cc = require("cc")
    specs = {}
    base = load_case(ROOT / "design/cases/appendix_b.yaml")
    orbit = as_json(orbit_stage(base))
    up = _appendix_b_upstream(base, orbit)
    specs["appendix_b"] = (base, up)
    f32 = dataclasses.replace(base, name="appendix_b_f32",
                              tuning=dataclasses.replace(base.tuning, precision="float"))
    specs["appendix_b_f32"] = (f32, up)
    kd = _temp_case(tmp, "kth_diag", "kth_freeflyer.yaml", {"F12": 1.75, "F32": 1.75})
    o = as_json(orbit_stage(kd))
    specs["kth_diag"] = (kd, {"orbit": o, "kappa1": kappa1_fixture(o["provenance"], seed=11),
                              "kappa2": kappa2_fixture(o["provenance"], seed=12, sides=6),
                              "empc": voronoi_partition(4, 40, seed=3, provenance=o["provenance"],
                                                        table=voronoi_4d[1])})
    regions = {"kth_diag": voronoi_4d[0]}   # what the synthetic table was built from (conftest)
    ab = _temp_case(tmp, "astrobee_c2", "astrobee_planar.yaml", {"P_SIDE_F": 0.6, "P_SIDE_A": 0.6})
    specs["astrobee_c2"] = (ab, {"orbit": as_json(orbit_stage(ab))})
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
    """n x d inputs: 60 % in the domain, 10 % far outside, 10 % huge (overflow), 20 % NaN/inf."""
    scale = np.asarray(scale, float)
    d = len(scale)
    X = rng.uniform(-1, 1, (n, d)) * scale
    kind = rng.choice(4, n, p=[0.6, 0.1, 0.1, 0.2])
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
    return prec(g) == "float" and vals.size > 0 and np.abs(vals).max() > 1e18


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


ALL = ["appendix_b", "appendix_b_f32", "kth_diag", "astrobee_c2"]


def prec(g):
    """The case's precision, "double" or "float"."""
    return g.case.tuning.precision


ALPHA_MAX = {"double": 2.0 ** 40, "float": 2.0 ** 20}      # FSMPC_ALPHA_MAX of fsmpc_types.h


def wrap_alpha(v, precision):
    """v with v[5] = alpha wrapped to [-pi, pi] (the C runtime: (-pi, pi]); NaN (-> status
    FSMPC_NONFINITE_INPUT) beyond the accepted range |alpha| <= FSMPC_ALPHA_MAX."""
    v = np.array(v, float)
    a = v[5]
    v[5] = math.remainder(a, 2 * math.pi) if np.isfinite(a) and abs(a) <= ALPHA_MAX[precision] else np.nan
    return v


