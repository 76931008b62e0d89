"""The NMPC (5.12) of kappa1/kappa2 in the fixed C runtime (templates/runtime/fsmpc_nmpc*.c),
called through ctypes (READINGS N1-N8).

  runtime_library(precision)    the runtime compiled with the strict flags into build/nmpc/
  CRuntime(table, precision)    one fsmpc_nmpc_data (design/codegen/nmpc_table.py) in memory, with
                                its memory and work array; calls fsmpc_nmpc_solve / _step / _plan
  CNMPC(data)                   the same interface as ``nmpc.NMPC`` (start, step, fallback_steps),
                                solving with the compiled C solver; an infeasible start is
                                diagnosed by the Python NMPC's phase-1 problem (READINGS S.7)
"""

import ctypes
import hashlib
import os
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from design.codegen.nmpc_table import ELLIPSOID, RUNTIME, nmpc_table, work_len
from design.errors import DesignError
from design.sim.nmpc import InfeasibleStart, NMPC, Solution

ROOT = Path(__file__).resolve().parents[2]
BUILD = ROOT / "build" / "nmpc"
STRICT = ["-std=c99", "-Wall", "-Wextra", "-Wconversion", "-Werror", "-pedantic"]
SOLVED, MAX_ITER, NUMERICAL, NOT_RUN = 0, 1, 2, 3
SOURCES = {0: None, 1: "shifted", 2: "kappa_fb"}
# ---------------------------------------------------------------------- ctypes
def _struct(real):
    R = real
    fields = [("version", ctypes.c_int), ("horizon", ctypes.c_int), ("u_rows", ctypes.c_int),
              ("terminal_kind", ctypes.c_int), ("terminal_rows", ctypes.c_int), ("max_iter", ctypes.c_int),
              ("max_iter_cold", ctypes.c_int),
              ("delta", R), ("mass", R), ("omega0", R), ("radius", R),
              ("M", R * 9), ("M_inv", R * 9), ("Q_e", R * 25), ("Q_u", R * 9), ("kfb", R * 3),
              ("U_A", ctypes.POINTER(R)), ("U_b", ctypes.POINTER(R)),
              ("W", R * 25), ("e5_abs", R), ("e5_poly", R * 3), ("P", R * 25), ("beta", R),
              ("T_A", ctypes.POINTER(R)), ("T_b", ctypes.POINTER(R)), ("e5_max", R),
              ("tol", R), ("mu_warm", R), ("value_path", ctypes.c_void_p), ("value_scale", R),
              ("max_region_solves", ctypes.c_int)]
    return type("fsmpc_nmpc_data", (ctypes.Structure,), {"_fields_": fields})


EMPC_FIELDS = (("nx", "i"), ("nu", "i"), ("separable", "i"), ("n_laws", "i"), ("law_F", "r*"),
               ("law_g", "r*"), ("n_labels", "i"), ("label_law", "i*"),
               ("u_rows", "i"), ("u_A", "r*"), ("u_b", "r*"), ("box_lo", "r*"), ("box_hi", "r*"),
               ("n_planes", "i"), ("planes", "r*"), ("n_nodes", "i"), ("max_depth", "i"), ("root", "i"),
               ("nodes", "i*"), ("scale", "r"))
PATH_FIELDS = (("table", "p"), ("T_max", "i"), ("A", "r*"), ("B", "r*"), ("Q", "r*"), ("R", "r*"), ("P", "r*"),
               ("xf_rows", "i"), ("xf_A", "r*"), ("xf_b", "r*"))


def _c_struct(name, fields, vals, precision, keep):
    """A ctypes struct ``name`` of ``fields`` ((name, kind): i int32, p pointer, r* / i* arrays) from
    ``vals``; the arrays are appended to ``keep`` (they must outlive the struct)."""
    R = ctypes.c_float if precision == "float" else ctypes.c_double
    npr = np.float32 if precision == "float" else np.float64
    typ = {"i": ctypes.c_int32, "p": ctypes.c_void_p, "r": R, "r*": ctypes.POINTER(R), "i*": ctypes.POINTER(ctypes.c_int32)}
    S = type(name, (ctypes.Structure,), {"_fields_": [(n, typ[k]) for n, k in fields]})
    args = {}
    for n, k in fields:
        if k.endswith("*"):
            a = np.ascontiguousarray(np.asarray(vals[n]).reshape(-1), dtype=npr if k == "r*" else np.int32)
            keep.append(a)
            args[n] = a.ctypes.data_as(typ[k]) if a.size else None
        else:
            args[n] = vals[n]
    return S(**args)


def table_struct(t, precision, keep, u_A=(), u_b=(), separable=True):
    """fsmpc_empc (templates/runtime/fsmpc_runtime.h) of a law table dict (design/empc/laws.py), with
    the codegen's arithmetic of the planes and nodes (design/codegen/inputs.py empc_context)."""
    tree = t["tree"]
    vals = {"nx": t["nx"], "nu": t["nu"], "separable": int(separable), "n_laws": len(t["law_g"]), "scale": float(t.get("scale_a", 1.0)),
            "law_F": t["law_F"], "law_g": t["law_g"], "n_labels": len(t["label_law"]), "label_law": t["label_law"],
            "u_rows": len(u_b), "u_A": u_A, "u_b": u_b, "box_lo": tree["box_lo"], "box_hi": tree["box_hi"],
            "n_planes": len(tree["planes_d"]),
            "planes": np.column_stack([tree["planes_d"], tree["planes_h"]]).reshape(-1, t["nx"] + 1),
            "n_nodes": len(tree["node_plane"]), "max_depth": int(tree["depth"]), "root": int(tree["root"]),
            "nodes": np.column_stack([tree["node_plane"], tree["node_left"], tree["node_right"]]).reshape(-1)}
    return _c_struct("fsmpc_empc", EMPC_FIELDS, vals, precision, keep)


def empc_struct(partition, precision, keep):
    """fsmpc_empc of an empc_partition.json, from the codegen's own law table (design/codegen/inputs.py
    empc_context: the same numbers and tree as the generated fsmpc_<case>.c)."""
    from design.codegen.inputs import empc_context
    e = empc_context(partition, precision)
    return table_struct(e["table"], precision, keep, e["u_A"], e["u_b"], e["axes"] == "separable")


def path_struct(cost, table, precision, keep):
    """fsmpc_empc_path of a design.empc.closed_loop.ClosedLoopCost whose law table is the ctypes
    struct ``table`` (kept alive by the caller)."""
    vals = {"table": ctypes.addressof(table), "T_max": cost.T_max, "A": cost.A, "B": cost.B, "Q": cost.Q,
            "R": cost.R, "P": cost.P, "xf_rows": len(cost.Xf_b), "xf_A": cost.Xf_A, "xf_b": cost.Xf_b}
    return _c_struct("fsmpc_empc_path", PATH_FIELDS, vals, precision, keep)


class Memory(ctypes.Structure):
    _fields_ = [("has_plan", ctypes.c_int), ("plan_age", ctypes.c_int)]


def _info(real):
    fields = [("solver", ctypes.c_int), ("source", ctypes.c_int), ("iterations", ctypes.c_int),
              ("cold", ctypes.c_int), ("regularised", ctypes.c_int), ("cost", real),
              ("kkt_stationarity", real), ("kkt_equality", real), ("kkt_inequality", real),
              ("kkt_complementarity", real), ("region_solves", ctypes.c_int), ("path_steps", ctypes.c_int * 2)]
    return type("fsmpc_nmpc_info", (ctypes.Structure,), {"_fields_": fields})


def runtime_sources():
    value = [RUNTIME / n for n in ("fsmpc_empc.c", "fsmpc_empc_path.c", "fsmpc_runtime.h", "fsmpc_rt_util.h")]
    return sorted(RUNTIME.glob("fsmpc_nmpc*.[ch]")) + value + [types_header()]


def types_header():
    """fsmpc_types.h: the fixed runtime's copy if there is one, else rendered from its template."""
    fixed = RUNTIME / "fsmpc_types.h"
    if fixed.exists():
        return fixed
    from design.codegen.stage import TYPES_VERSION, environment
    text = environment().get_template("fsmpc_types.h.j2").render(types_version=TYPES_VERSION)
    out = BUILD / "include" / "fsmpc_types.h"
    if not out.exists() or out.read_text() != text:
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_suffix(f".tmp{os.getpid()}")
        tmp.write_text(text)
        os.replace(tmp, out)
    return out


def runtime_library(precision="double", extra_flags=tuple(os.environ.get("FSMPC_NMPC_CFLAGS", "").split())):
    """Compile the runtime (strict flags, -O2) into build/nmpc/ once per source content."""
    srcs = runtime_sources()
    h = hashlib.sha256(("|".join([precision, *extra_flags])).encode())
    for p in srcs:
        h.update(p.read_bytes())
    lib = BUILD / f"libfsmpc_nmpc_{precision}_{h.hexdigest()[:16]}.so"
    if not lib.exists():
        BUILD.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=BUILD, suffix=".so")
        os.close(fd)
        cmd = ["cc", *STRICT, "-O2", "-fPIC", "-shared", f"-DFSMPC_REAL_IS_FLOAT={int(precision == 'float')}",
               f"-I{types_header().parent}", f"-I{RUNTIME}", *extra_flags, "-o", tmp,
               *[str(p) for p in srcs if p.suffix == ".c"], "-lm"]
        r = subprocess.run(cmd, capture_output=True, text=True)
        if r.returncode:
            os.unlink(tmp)
            raise DesignError(f"compiling the NMPC runtime failed:\n{r.stderr}")
        os.replace(tmp, lib)
    return lib


class CRuntime:
    """One NMPC's data, memory and work array in the compiled runtime."""

    def __init__(self, table, precision="double", closed_loop=None):
        self.precision = precision
        self.real = ctypes.c_float if precision == "float" else ctypes.c_double
        self.np_real = np.float32 if precision == "float" else np.float64
        self.lib = ctypes.CDLL(str(runtime_library(precision)))
        self.suffix = "_f" if precision == "float" else "_d"       # link names carry the precision
        self.Info = _info(self.real)
        self.table = table
        self.N = table["horizon"]
        self._keep = {k: np.ascontiguousarray(table[k], dtype=self.np_real) for k in ("U_A", "U_b", "T_A", "T_b")}
        S = _struct(self.real)
        ptr = lambda k: self._keep[k].ctypes.data_as(ctypes.POINTER(self.real)) if len(self._keep[k]) else None
        vals, self._arrays = {}, []
        if table["value"] and closed_loop is None:
            raise DesignError("the NMPC's terminal cost is the closed-loop eMPC cost: its law table is needed")
        self._empc = self._path = None
        if table["value"]:                  # the closed-loop cost on the law table (fsmpc_empc_path.c)
            self._empc = table_struct(closed_loop.cost.table, precision, self._arrays)
            self._path = path_struct(closed_loop.cost, self._empc, precision, self._arrays)
        for name, typ in S._fields_:
            if name == "value_path":
                vals[name] = None if self._path is None else ctypes.addressof(self._path)
            elif name in self._keep:
                vals[name] = ptr(name)
            elif isinstance(table[name], list):
                vals[name] = typ(*table[name])
            else:
                vals[name] = table[name]
        self.data = S(**vals)
        self.fn("fsmpc_nmpc_work_len").restype = ctypes.c_size_t
        self.n_work = int(self.fn("fsmpc_nmpc_work_len")(ctypes.byref(self.data)))
        if self.n_work == 0:
            raise DesignError("the C NMPC runtime rejects the data (fsmpc_nmpc_work_len = 0)")
        self.work = np.zeros(self.n_work, dtype=self.np_real)
        self.mem = Memory(0, 0)

    def fn(self, name):
        """The runtime function ``name`` (its precision-suffixed link name)."""
        return getattr(self.lib, name + self.suffix)

    def _vec(self, v):
        a = np.ascontiguousarray(v, dtype=self.np_real)
        return a, a.ctypes.data_as(ctypes.POINTER(self.real))

    def call(self, fn, e, accs, *extra):
        """fsmpc_nmpc_solve (extra = (cold,)) or fsmpc_nmpc_step; returns (status, F, info, seconds)."""
        e_a, e_p = self._vec(e)
        acc_a, acc_p = self._vec(np.asarray(accs, float).reshape(-1))
        F = np.zeros(3, dtype=self.np_real)
        info = self.Info()
        args = [ctypes.byref(self.data), e_p, acc_p, *[ctypes.c_int(x) for x in extra], ctypes.byref(self.mem),
                self.work.ctypes.data_as(ctypes.POINTER(self.real)), ctypes.c_size_t(self.n_work),
                F.ctypes.data_as(ctypes.POINTER(self.real)), ctypes.byref(info)]
        t0 = time.perf_counter()
        st = self.fn(fn)(*args)
        dt = time.perf_counter() - t0
        return st, F.astype(float), info, dt

    def plan_arrays(self):
        """The plan section of the work array (the layout of fsmpc_nmpc_layout_of): primal e (N+1 x 6),
        ub (N x 3), s, dynamics multipliers y (N x 6), stage multipliers and slacks (N x u_rows),
        terminal multipliers and slacks (terminal rows, then the two rows s >= +-e5 if present)."""
        t, N = self.table, self.N
        m = t["u_rows"]
        mt = (1 if t["terminal_kind"] == ELLIPSOID else t["terminal_rows"] + 2) + (2 if t["e5_abs"] else 0)
        out, o = {}, 0
        for name, shape in (("e", (N + 1, 6)), ("ub", (N, 3)), ("s", (1,)), ("y", (N, 6)), ("lam", (N, m)),
                            ("t", (N, m)), ("lam_T", (mt,)), ("t_T", (mt,))):
            n = int(np.prod(shape))
            out[name] = self.work[o:o + n].astype(float).reshape(shape)
            o += n
        return out

    def plan(self):
        E = np.zeros((self.N + 1) * 6, dtype=self.np_real)
        F = np.zeros(self.N * 3, dtype=self.np_real)
        st = self.fn("fsmpc_nmpc_plan")(ctypes.byref(self.data), ctypes.byref(self.mem),
                                      self.work.ctypes.data_as(ctypes.POINTER(self.real)),
                                      ctypes.c_size_t(self.n_work), E.ctypes.data_as(ctypes.POINTER(self.real)),
                                      F.ctypes.data_as(ctypes.POINTER(self.real)))
        if st:
            raise DesignError(f"fsmpc_nmpc_plan: status {st}")
        return E.reshape(self.N + 1, 6).astype(float), F.reshape(self.N, 3).astype(float)


class CNMPC:
    """``nmpc.NMPC``'s interface on the C runtime (the fallback chain runs in C)."""

    def __init__(self, data, precision="double"):
        self.d = data
        tv = data.terminal_value
        self.rt = CRuntime(nmpc_table(data, precision), precision, tv)
        self.region_resolves = 0  # extra solves for the closed-loop cost's piece (READINGS N9)
        self.fallback_steps = 0
        self.phase1_result = None
        self._py = None

    def python(self):
        if self._py is None:
            self._py = NMPC(self.d)
        return self._py

    def _solution(self, info, dt, accs):
        E, F = self.rt.plan()
        m = self.d.mass
        u_nom = np.array([np.array([[np.cos(a), np.sin(a), 0], [-np.sin(a), np.cos(a), 0], [0, 0, 1]])
                          @ (m * np.array([acc[0], acc[1], 0.0])) for a, acc in zip(E[:-1, 5], accs)])
        return Solution(F, F - u_nom, u_nom, E, float(info.cost), int(info.iterations), dt, "Solve_Succeeded")

    def start(self, e0, accs):
        self.rt.mem.has_plan = 0
        st, F, info, dt = self.rt.call("fsmpc_nmpc_solve", e0, accs, 1)
        if st:
            raise DesignError(f"fsmpc_nmpc_solve: status {st}")
        if info.solver != SOLVED:
            py = self.python()
            py.start(e0, accs)                 # raises InfeasibleStart with the phase-1 diagnosis
            self.phase1_result = py.phase1_result
            raise DesignError(f"the C NMPC failed at the start (solver status {info.solver} after "
                              f"{info.iterations} iterations) where IPOPT converged")
        return self._solution(info, dt, accs)

    def feasible_extent(self, e0, accs, iters=14):
        return self.python().feasible_extent(e0, accs, iters)

    def step(self, e0, accs):
        st, F, info, dt = self.rt.call("fsmpc_nmpc_step", e0, accs)
        self.region_resolves += int(info.region_solves)
        if st:
            raise DesignError(f"fsmpc_nmpc_step: status {st}")
        kind = SOURCES[info.source]
        if kind is not None:
            self.fallback_steps += 1
            return None, F, kind, int(info.iterations), dt
        return self._solution(info, dt, accs), F, None, int(info.iterations), dt


__all__ = ["CNMPC", "CRuntime", "InfeasibleStart", "nmpc_table", "runtime_library", "work_len"]
