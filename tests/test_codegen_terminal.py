"""Tests of the C code generator (issue 5, items 1-3), part 2: the eMPC law table's point location
and law (vs a linear scan of the regions and vs direct QP solves), mu, the kappa1/kappa2 terminal
ingredients, the law tree and a handmade partition. The cases and the comparison harness:
tests/codegen_harness.py; part 1: tests/test_codegen.py.
"""
from __future__ import annotations

import ctypes
import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from codegen_harness import (CFLAGS, CLib, N, N_EMPC, NONFINITE, OK, OUTSIDE_PARTITION,
                             OUTSIDE_TERMINAL_SET, SENTINEL, TOL, Tally, as_json, case_sources,
                             compare_function, expect_untouched, finite, lenient, prec, pyguard, require,
                             run, samples)
from design.orbit import kappa_fb as kfb_mod
from design.terminal import ingredients as terminal
from design.codegen.stage import render
from design.codegen.inputs import empc_context
from design.empc.laws import LAW_TOL, law_table, scaled_table, table_evaluate
from design.empc.pieces import region_vertices
from design.mpqp.partition import CriticalRegion, MPQPProblem
from design.empc.verify import table_samples, verify_law_table
from design.empc.artifact import partition_json
from design.codegen.synth import voronoi_regions

# one pytest-xdist worker builds the session's compiled cases (conftest `cases`, ~9 CPU s) for both modules
pytestmark = pytest.mark.xdist_group("codegen_cases")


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
    X = mid + samples(rng, N_EMPC, half, prec(g))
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
    if prec(g) == "float":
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
    table = empc_context(d, prec(g))["table"]
    nu = table["nu"]
    band = (1e-7 if prec(g) == "double" else 1e-4) * table["scale"]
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
        if prec(g) == "double" and law.value != py_law[i]:
            t.fail(i, f"C law {law.value}, Python reference walk {py_law[i]}")
        if st == OK and py_law[i] >= 0:            # C = the table's law (the same walk in Python)
            t.compare(i, u, py_u[i] if U is None else kfb_mod.truncate(py_u[i], U)[0])
        if margins is None:
            if st not in (OK, OUTSIDE_PARTITION):
                t.fail(i, f"status {st}")
            continue
        if st == OK and at_first[i] < -band:       # inside its region by more than the band
            pu = _law(g, int(first[i]), x)
            if not np.max(np.abs(u - pu)) <= merge * (1 + np.abs(x).sum()) + TOL[prec(g)] * max(1, np.abs(pu).max()):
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
    if regs is None and prec(g) == "double":   # independent: the direct QP (the partition's definition)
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
            if not np.max(np.abs(mu - own)) <= merge * (1 + np.abs(e).sum()) + TOL[prec(g)]:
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
        E = samples(rng, 2 * N, scale, prec(g))          # the sets fill little of their 5-D box: twice N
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
            if st != pst and abs(gm) > 10 * TOL[prec(g)] * max(1.0, abs(gm)):
                t.fail(i, f"membership C {st}, Python {pst}, margin {gm}")
        t.done()
        assert t.statuses.get(OK, 0) > 50 and t.statuses.get(OUTSIDE_TERMINAL_SET, 0) > 100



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
    return as_json(partition_json("separable", {"kind": "own", "scale": None}, problem, table, provenance)), table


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
