"""Issue 10, item 4: the allocation QP (A.1) for any layout, in C (templates/runtime/
fsmpc_alloc_qp.c, a dual active-set method) and in Python (design/orbit/allocator.py, Clarabel plus an
exact polish), both against an independent reference QP (cvxpy, a different formulation path),
on random demands -- realisable ones (many with thrusters at their bounds, so that the free
thrusters span fewer than 3 dimensions) and random ones, many infeasible -- for

  appendix_b   KTH freeflyer, F31 = F41 = f_max (four opposing pairs)
  astrobee_c2  planar Astrobee, P_SIDE_F = P_SIDE_A = f_max (no four opposing pairs)
  hexagon_c2   tests/data/hexagon_tangential.yaml, H0 = H2 = f_max: alternating tangential
               thrusters, no two on one line of action (the layout on which the Python polish
               used to fail: `simulate --controller kfb` crashed on its first step)

in double and float builds; a build capped at n + 3 active-set steps must solve every demand.
"""
from __future__ import annotations

import ctypes
import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import cvxpy as cp
import numpy as np
import pytest
from scipy.optimize import linprog

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from design.orbit.allocator import allocate_qp  # noqa: E402
from design.artifacts import dumps  # noqa: E402
from design.case import load_case  # noqa: E402
from design.codegen.stage import RUNTIME_EXAMPLE, RUNTIME_HEADERS, RUNTIME_SOURCES, render  # noqa: E402
from design.orbit.stage import orbit_stage  # noqa: E402

CFLAGS = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Wconversion", "-Werror", "-pedantic"]   # shared library
OK, INFEASIBLE, ITERATION_LIMIT = 0, 4, 7
CASES = {"appendix_b": ROOT / "design/cases/appendix_b.yaml",
         "astrobee_c2": None,
         "hexagon_c2": ROOT / "tests/data/hexagon_c2.yaml"}
N_REALISABLE, N_RANDOM = 150, 150
RUNTIME_FILES = {*RUNTIME_SOURCES, *RUNTIME_HEADERS, RUNTIME_EXAMPLE}


def _astrobee_case(tmp):
    text = (ROOT / "design/cases/appendix_b.yaml").read_text()
    text = text.replace("name: appendix_b", "name: astrobee_c2")
    text = text.replace("../robots/kth_freeflyer.yaml", str(ROOT / "design/robots/astrobee_planar.yaml"))
    text = re.sub(r"faults:\n(  .*\n)+", "faults:\n  P_SIDE_F: 0.6\n  P_SIDE_A: 0.6\n", text)
    path = tmp / "astrobee_c2.yaml"
    path.write_text(text)
    return path


class Layout:
    def __init__(self, name, path, tmp, cc, c_build):
        self.case = load_case(path)
        orbit = json.loads(dumps(orbit_stage(self.case)))
        self.D = np.array(orbit["robot"]["D"])
        self.n = self.D.shape[1]
        failed = orbit["failed"]
        self.ub = np.array([0.0 if t["name"] in failed else t["f_max"] for t in orbit["robot"]["thrusters"]])
        self.stuck = np.array([failed.get(t["name"], 0.0) for t in orbit["robot"]["thrusters"]])
        self.F_fault = self.D @ self.stuck
        self.faults = {self.case.robot.index(k): v for k, v in failed.items()}
        self.libs = {}
        # the fixed runtime in one folder for every layout (its objects compiled once per flags,
        # conftest c_build); the case's own files beside it in the layout's folder
        rt = tmp / "runtime"
        rt.mkdir(exist_ok=True)
        # the step cap is read by fsmpc_alloc_qp.c alone: only it is compiled again for "capped"
        cap = {"fsmpc_alloc_qp.c": [f"-DFSMPC_QP_MAX_STEPS={self.n + 3}"]}
        for prec, extra in (("double", {}), ("float", {}), ("capped", cap)):
            files, _ = render(name, "float" if prec == "float" else "double", {"orbit": orbit})
            d = tmp / f"{name}_{prec}"
            d.mkdir()
            for rel, text in files.items():
                path = (rt if Path(rel).name in RUNTIME_FILES else d) / Path(rel).name
                if path.parent == rt and path.exists():
                    assert path.read_text() == text, f"runtime file {rel} differs between packages"
                path.write_text(text)
            lib = c_build(cc, [*CFLAGS, f"-DFSMPC_REAL_IS_FLOAT={int(prec == 'float')}", "-I", rt],
                          [d / f"fsmpc_{name}.c", *[rt / f for f in RUNTIME_SOURCES]], d / "lib.so", source_flags=extra)
            fn = getattr(ctypes.CDLL(str(lib)), f"fsmpc_{name}_allocate_qp")
            fn.restype = ctypes.c_int
            self.libs[prec] = (fn, np.float32 if prec == "float" else np.float64)
        f = cp.Variable(self.n)
        self.rhs = cp.Parameter(3)
        self.f = f
        self.qp = cp.Problem(cp.Minimize(0.5 * cp.sum_squares(f)), [self.D @ f == self.rhs, f >= 0, f <= self.ub])

    def c(self, prec, F):
        fn, dt = self.libs[prec]
        x = np.ascontiguousarray(F, dt)
        out = np.full(self.n, 1234.5, dt)
        st = fn(x.ctypes.data_as(ctypes.c_void_p), out.ctypes.data_as(ctypes.c_void_p))
        return st, out.astype(float)

    def reference(self, F):
        """cvxpy (Clarabel through cvxpy's canonicalisation): forces or None if infeasible."""
        self.rhs.value = np.asarray(F, float) - self.F_fault
        self.qp.solve(solver=cp.CLARABEL, tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12)
        if self.qp.status in ("infeasible", "infeasible_inaccurate"):
            return None
        assert self.qp.status == "optimal", self.qp.status
        return self.f.value + self.stuck

    def boundary_distance(self, F):
        """min over f in the bounds of max |D f - (F - F_fault)|: 0 inside, > 0 outside."""
        rhs = np.asarray(F, float) - self.F_fault
        n = self.n
        A = np.block([[self.D, -np.ones((3, 1))], [-self.D, -np.ones((3, 1))]])
        lp = linprog(np.r_[np.zeros(n), 1.0], A_ub=A, b_ub=np.r_[rhs, -rhs],
                     bounds=[(0, u) for u in self.ub] + [(0, None)], method="highs")
        return float(lp.fun)

    def demands(self, rng):
        """Realisable demands (f in the bounds, a third of the thrusters at 0 or ub) and random ones."""
        k = rng.choice(3, size=(N_REALISABLE, self.n), p=[0.35, 0.35, 0.3])
        f = np.where(k == 0, 0.0, np.where(k == 1, self.ub, rng.uniform(0, 1, (N_REALISABLE, self.n)) * self.ub))
        real = f @ self.D.T + self.F_fault
        ext = np.abs(self.D) @ self.ub
        rand = rng.uniform(-1.2, 1.2, (N_RANDOM, 3)) * ext + self.F_fault
        return np.vstack([real, rand]), N_REALISABLE


@pytest.fixture(scope="module")
def layouts(tmp_path_factory, c_build):
    cc = shutil.which("cc")
    if cc is None:
        pytest.fail("'cc' is not on PATH: the allocator tests compile the generated C")
    tmp = tmp_path_factory.mktemp("alloc_qp")
    out = {}
    for name, path in CASES.items():
        out[name] = Layout(name, path if path is not None else _astrobee_case(tmp), tmp, cc, c_build)
    return out


@pytest.mark.parametrize("name", list(CASES))
def test_allocation_qp_against_reference(layouts, name):
    L = layouts[name]
    rng = np.random.default_rng(sum(map(ord, name)))
    demands, n_real = L.demands(rng)
    tol = {"double": 1e-6, "float": 2e-4}
    counts = {"ok": 0, "infeasible": 0, "boundary": 0}
    for i, F in enumerate(demands):
        ref = L.reference(F)
        py = allocate_qp(L.case.robot, L.faults, F)            # must not raise (the polish fix)
        scale = max(1.0, float(np.abs(F).max()))
        for prec in ("double", "float", "capped"):
            st, out = L.c(prec, F)
            assert st != ITERATION_LIMIT, f"{name} {prec} demand {i}: step cap reached"
            if (st == OK) != (ref is not None) or py.feasible != (ref is not None):
                # only within the solvers' tolerances of the boundary of the realisable set
                dist = L.boundary_distance(F)
                assert dist <= (2e-4 if prec == "float" else 1e-7) * scale, \
                    f"{name} {prec} demand {i} {F.tolist()}: C status {st}, Python {py.feasible}, " \
                    f"reference {ref is not None}, distance to the realisable set {dist:.3g}"
                counts["boundary"] += 1
                continue
            if ref is None:
                assert st == INFEASIBLE and np.all(out == np.float32(1234.5)), f"{name} {prec}: {st}"
                assert i >= n_real, f"{name}: realisable demand {i} called infeasible"
                continue
            assert st == OK
            f32 = (lambda v: np.asarray(v, np.float32).astype(float)) if prec == "float" else np.asarray
            assert np.all(out - f32(L.stuck) >= 0) and np.all(out - f32(L.stuck) <= f32(L.ub)), f"{name} {prec}: bounds"
            assert np.abs(out - ref).max() <= tol["float" if prec == "float" else "double"] * scale, \
                f"{name} {prec} demand {i}: C {out.tolist()} reference {ref.tolist()}"
            assert np.abs(L.D @ out - F).max() <= tol["float" if prec == "float" else "double"] * scale
            if prec == "double":
                assert np.abs(out - py.forces).max() <= 1e-9 * scale, f"{name}: C and Python differ"
        counts["ok" if ref is not None else "infeasible"] += 1
    # both outcomes are exercised, and degenerate (few free thrusters) optima among them
    assert counts["ok"] >= n_real * 0.9 and counts["infeasible"] >= 30, counts


@pytest.mark.integration        # the command line's kfb simulation (end to end; the QP itself above) (pytest.ini)
def test_hexagon_kfb_simulation_runs(tmp_path):
    """The reproducer of the polish failure: `simulate --controller kfb` on the hexagon (its
    orbit stage in this process, the simulation as the command line)."""
    from conftest import run_main
    env = {"OPENBLAS_NUM_THREADS": "1", "PATH": "/usr/bin:/bin"}
    art = tmp_path / "art"
    case = ROOT / "tests/data/hexagon_c2.yaml"
    res = run_main("run", case, "--out", art, "--stage", "orbit")
    assert res.returncode == 0, res.stderr
    args = ["simulate", case, "--controller", "kfb", "--task", "point", "--seconds", "3", "--quiet",
            "--artifacts", art, "--out", tmp_path / "sim"]
    res = subprocess.run([sys.executable, ROOT / "pipeline.py", *map(str, args)], capture_output=True,
                         text=True, env=env)
    assert res.returncode == 0, res.stderr
