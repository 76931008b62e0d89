"""Reading and checking the upstream JSON of the code generator (design/codegen/stage.py): the
template context of the orbit stage (virtual_fault.json), kappa1.json, kappa2.json and
empc_partition.json, every field checked for presence, shape and finiteness (DesignError naming
the file and the field); the eMPC law table comes from the one reader design/empc/artifact.py.
"""
from __future__ import annotations

import re

import numpy as np

from design.empc.artifact import EmpcPartition, read_empc_partition
from design.errors import DesignError, InputError
from design.terminal.artifact import terminal_from_json

# membership tolerances (absolute, on unit-norm rows, times the scale of the data) and the
# allocator's feasibility tolerance (relative, as design/orbit/allocator.py FEAS_TOL)
TOLERANCES = {"double": {"empc": 1e-9, "alloc": 1e-9}, "float": {"empc": 1e-5, "alloc": 1e-5}}
IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
MAX_THRUSTERS = 20        # FSMPC_MAX_THRUSTERS of templates/runtime/fsmpc_runtime.h
NULL_TOL = 1e-12          # design/orbit/allocator.py: null-space components below this are ignored


# --- reading and checking the JSON --------------------------------------------------------------
def _mat(d, key, shape, where):
    try:
        a = np.asarray(d[key], dtype=float)
    except KeyError:
        raise DesignError(f"codegen: {where} has no {key!r}") from None
    except (TypeError, ValueError):
        raise DesignError(f"codegen: {where}.{key} is not numeric") from None
    if shape is not None and (a.ndim != len(shape) or any(s is not None and s != n
                                                          for s, n in zip(shape, a.shape))):
        raise DesignError(f"codegen: {where}.{key} has shape {a.shape}, expected {shape}")
    if not np.all(np.isfinite(a)):
        raise DesignError(f"codegen: {where}.{key} contains non-finite numbers")
    return a


def _square(d, key, sizes, where):
    a = _mat(d, key, (None, None), where)
    if a.shape[0] != a.shape[1] or a.shape[0] not in sizes:
        raise DesignError(f"codegen: {where}.{key} has shape {a.shape}, expected square of size {sizes}")
    return a


def _num(d, key, where):
    return float(_mat(d, key, (), where))


def orbit_context(orbit):
    w = "virtual_fault.json"
    robot = orbit["robot"]
    n = len(robot["thrusters"])
    for t in robot["thrusters"]:
        if not IDENT.fullmatch(t["name"]):
            raise DesignError(f"codegen: {w} thruster name {t['name']!r} is not a C identifier")
    vf = orbit["virtual_fault"]
    U = orbit["sets"]["U"]
    if U.get("E"):
        raise DesignError(f"codegen: {w} sets.U has equality rows (no interior): kappa_fb undefined")
    UA = _mat(U, "A", (None, 3), f"{w} sets.U")
    Ub = _mat(U, "b", (len(UA),), f"{w} sets.U")
    if not np.all(Ub > 0):
        raise DesignError(f"codegen: {w} sets.U does not contain 0 in its interior (truncation, Def. 10)")
    M = _mat(orbit, "M", (3, 3), w)
    kfb = orbit["kappa_fb"]
    ctx = {
        "robot": {"name": robot["name"], "mass": _num(robot, "mass", f"{w} robot"),
                  "inertia": _num(robot, "inertia", f"{w} robot"), "n": n,
                  "thrusters": [{"name": t["name"], "position": t["position"], "direction": t["direction"],
                                 "f_max": t["f_max"]} for t in robot["thrusters"]],
                  "D": _mat(robot, "D", (3, n), f"{w} robot")},
        "failed": [{"name": k, "force": float(v)} for k, v in orbit["failed"].items()],
        "fault_case": orbit["fault_case"],
        "vf": {"F_fault": _mat(vf, "F_fault", (3,), w), "F_virt": _mat(vf, "F_virt", (3,), w),
               "F_virt_local": _mat(vf, "F_virt_local", (3,), w),
               "omega0": _num(vf, "omega0", w), "radius": _num(vf, "radius", w),
               "frame_angle": _num(vf, "frame_angle", w),
               "T": _mat(vf, "frame_rotation", (3, 3), w)},
        "M": M, "Minv": np.linalg.inv(M), "delta": _num(orbit, "delta", w),
        "kfb": {"k1": _num(kfb, "k1", w), "k2": _num(kfb, "k2", w), "k3": _num(kfb, "k3", w),
                "K": _mat(kfb, "K", (3, 5), f"{w} kappa_fb")},
        "U": {"A": UA, "b": Ub, "rows": len(UA)},
        "allocator": None,
        "allocator_kind": orbit["allocator"]["kind"],
        "qp": _qp_allocator(robot, orbit["failed"], _mat(vf, "F_fault", (3,), w), n, w),
    }
    if ctx["allocator_kind"] == "pairs":
        ex = orbit["allocator"]["explicit"]
        aw = f"{w} allocator.explicit"
        pairs = [[int(i), int(j)] for i, j in ex["pairs"]]
        if len(pairs) != 4 or sorted(i for p in pairs for i in p) != list(range(n)):
            raise DesignError(f"codegen: {aw}.pairs must be four pairs covering all {n} thrusters")
        null = _mat(ex, "null", (4,), aw)
        ctx["allocator"] = {"pairs": pairs, "V_pinv": _mat(ex, "V_pinv", (4, 3), aw), "null": null,
                            "null_active": [int(abs(v) > NULL_TOL) for v in null],
                            "lo": _mat(ex, "lo", (4,), aw), "hi": _mat(ex, "hi", (4,), aw),
                            "F_fault": _mat(ex, "F_fault", (3,), aw), "stuck": _mat(ex, "stuck", (n,), aw)}
    elif ctx["allocator_kind"] != "qp":
        raise DesignError(f"codegen: {w} allocator.kind {ctx['allocator_kind']!r} is unknown")
    return ctx


def _qp_allocator(robot, failed, F_fault, n, where):
    """Data of the allocation QP (A.1): upper bounds (f_max, 0 for a stuck thruster), stuck forces."""
    if not 3 <= n <= MAX_THRUSTERS:
        raise DesignError(f"codegen: {where}: {n} thrusters; the C runtime accepts 3 to {MAX_THRUSTERS}")
    names = [t["name"] for t in robot["thrusters"]]
    unknown = sorted(set(failed) - set(names))
    if unknown:
        raise DesignError(f"codegen: {where} failed names unknown thrusters {unknown}")
    ub = np.array([0.0 if t["name"] in failed else float(t["f_max"]) for t in robot["thrusters"]])
    stuck = np.array([float(failed.get(t["name"], 0.0)) for t in robot["thrusters"]])
    D = np.asarray(robot["D"], float)
    if np.linalg.matrix_rank(D[:, ub > 0]) < 3:
        raise DesignError(f"codegen: {where}: the working thrusters span fewer than 3 dimensions of "
                          "(Fx, Fy, T): the allocation QP (A.1) has no interior")
    return {"ub": ub, "stuck": stuck, "F_fault": F_fault}


def _terminal_cost(d, where):
    tc = d["terminal_cost"]
    poly = _mat(tc, "e5_poly", (3,), f"{where} terminal_cost")
    return {"W": _mat(tc, "W", (5, 5), f"{where} terminal_cost"), "a1": _num(tc, "e5_abs", where),
            "a2": float(poly[0]), "a3": float(poly[1]), "a4": float(poly[2])}


def _checked(d, stage):
    """The schema check of the one terminal-ingredients reader (design/terminal/artifact.py):
    (design acceleration, k_w)."""
    try:
        return terminal_from_json(d, stage, f"{stage}.json")
    except InputError as exc:
        raise DesignError(f"codegen: {exc}") from None


def _terminal_set(d, stage, kind):
    """(file name, terminal_set) of a checked kappa1/kappa2 stage JSON whose terminal set has ``kind``."""
    w = f"{stage}.json"
    _checked(d, stage)
    ts = d["terminal_set"]
    if ts.get("kind") != kind:
        raise DesignError(f"codegen: {w} terminal_set.kind must be {kind!r}, got {ts.get('kind')!r}")
    return w, ts


def kappa1_context(d):
    w, ts = _terminal_set(d, "kappa1", "ellipsoid")
    return {"cost": _terminal_cost(d, w), "P_set": _mat(ts, "P", (5, 5), f"{w} terminal_set"),
            "beta": _num(ts, "beta", f"{w} terminal_set"),
            "K": _mat(d, "K", (3, 5), w), "P": _mat(d, "P", (5, 5), w)}


def kappa2_context(d):
    w, ts = _terminal_set(d, "kappa2", "polytope_interval")
    A = _mat(ts, "A", (None, 4), f"{w} terminal_set")
    if len(A) == 0:
        raise DesignError(f"codegen: {w} terminal_set.A has no rows")
    return {"cost": _terminal_cost(d, w), "A": A, "b": _mat(ts, "b", (len(A),), f"{w} terminal_set"),
            "rows": len(A), "e5_max": _num(ts, "e5_max", f"{w} terminal_set"),
            **dict(zip(("empc_cost_scale", "path"), _closed_loop(d["terminal_cost"], w))),
            "P_bar": _square(_section(d, "P_bar", w), "matrix", (4, 5), f"{w} P_bar"),
            "k_w": _checked(d, "kappa2")[1],
            "u3_max": _num(_section(d, "cylinder", w), "u3_max", f"{w} cylinder"),
            "r_empc": _num(_section(d, "cylinder", w), "r_empc", f"{w} cylinder")}


def _closed_loop(tc, where):
    """(c, path data) of l_N = c (J(e1, e3) + J(e2, e4)) + (5.48) for the closed-loop eMPC cost
    (design/empc/closed_loop.py), (0, None) for a quadratic; the runtime evaluates J on the blocks
    (e1, e3), (e2, e4) of a separable table (fsmpc_empc_path.c)."""
    kind = tc.get("kind", "quadratic")
    if kind == "quadratic":
        return 0.0, None
    if kind != "empc_closed_loop_cost":
        raise DesignError(f"codegen: {where} terminal_cost.kind {kind!r} has no C implementation")
    if tc.get("empc_cost_blocks") != [[0, 2], [1, 3]]:
        raise DesignError(f"codegen: {where} terminal_cost.empc_cost_blocks {tc.get('empc_cost_blocks')!r}: "
                          "the runtime evaluates J on (e1, e3) + (e2, e4) of the separable table")
    w = f"{where} terminal_cost"
    scale, T = _num(tc, "empc_cost_scale", w), tc.get("T_max")
    if not scale > 0:
        raise DesignError(f"codegen: {w}.empc_cost_scale must be > 0, got {scale!r}")
    if not isinstance(T, int) or not 1 <= T <= PATH_LIMIT:
        raise DesignError(f"codegen: {w}.T_max must be an integer in 1..{PATH_LIMIT}, got {T!r}")
    cl = _section(tc, "closed_loop", w)
    path = {k: _mat(cl, k, shape, f"{w}.closed_loop") for k, shape in
            (("A", (2, 2)), ("B", (2, 1)), ("Q", (2, 2)), ("R", (1, 1)), ("P", (2, 2)), ("Xf_A", (None, 2)))}
    path["Xf_b"] = _mat(cl, "Xf_b", (len(path["Xf_A"]),), f"{w}.closed_loop")
    if not len(path["Xf_b"]):
        raise DesignError(f"codegen: {w}.closed_loop.Xf_A has no rows")
    path.update(T_max=T, xf_rows=len(path["Xf_b"]))
    return scale, path


PATH_LIMIT = 65536          # FSMPC_EMPC_PATH_LIMIT of templates/runtime/fsmpc_runtime.h


def _section(d, key, where):
    """d[key], which the stage's schema makes an object (DesignError naming the field otherwise)."""
    if not isinstance(d.get(key), dict):
        raise DesignError(f"codegen: {where} has no object {key!r} (not the kappa2 stage's schema)")
    return d[key]


def empc_context(d, precision):
    """Template context of the eMPC law table of empc_partition.json ``d`` (parsed JSON or an
    EmpcPartition, design/empc/artifact.py): rendered from the stored table, nothing recomputed."""
    part = d if isinstance(d, EmpcPartition) else read_empc_partition(d, "empc_partition.json")
    w = f"codegen: {part.where}"
    nx, nu = part.nx, part.nu
    uc = part.problem["input_constraints"]
    u_A = _mat(uc, "A", (None, nu), f"{part.where} problem.input_constraints") if uc.get("A") else np.zeros((0, nu))
    u_b = _mat(uc, "b", (len(u_A),), f"{part.where} problem.input_constraints") if len(u_A) else np.zeros(0)
    if len(u_b) and not np.all(u_b > 0):
        raise DesignError(f"{w} problem.input_constraints does not contain u = 0 in its interior")
    t = part.table
    tree = t["tree"]
    return {"axes": part.axes, "nx": nx, "nu": nu, "n_regions": part.n_regions, "horizon": part.horizon,
            "table": t, "tree": tree, "n_laws": len(t["law_g"]), "law_F": t["law_F"], "law_g": t["law_g"],
            "label_law": t["label_law"], "u_rows": len(u_b), "u_A": u_A, "u_b": u_b,
            "tol": TOLERANCES[precision]["empc"] * t["scale"], "eps": tree["eps"],
            "planes": np.column_stack([tree["planes_d"], tree["planes_h"]]).reshape(-1, nx + 1),
            "n_planes": len(tree["planes_d"]),
            "nodes": np.column_stack([tree["node_plane"], tree["node_left"], tree["node_right"]]).reshape(-1),
            "n_nodes": len(tree["node_plane"]), "box_lo": tree["box_lo"], "box_hi": tree["box_hi"],
            "scale_a": float(t.get("scale_a", 1.0)),
            # the key of a fault-library entry's shared table (design/library/tables.py resolve_shared)
            "shared": d["law_table"].get("shared") if isinstance(d, dict) else None}
