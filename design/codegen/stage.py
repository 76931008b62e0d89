"""Stage "codegen" (issue 5): C99 code rendered from the JSON artifacts of the design stages.

    codegen_stage(case, upstream) -> {relative path: text or JSON object}

``upstream`` holds the parsed JSON of the upstream stages: "orbit" (virtual_fault.json, required)
and, optionally, "kappa1" (kappa1.json), "kappa2" (kappa2.json) and "empc" (empc_partition.json).
A key that is absent means the corresponding functions are not emitted and a macro
``FSMPC_<CASE>_HAS_<PART> 0`` says so; a key that is present must be complete and consistent.
From ``case`` only the name and ``tuning.precision`` are used; everything else comes from the JSON
(the templates never see a live Python object of the design stages).

Outputs (relative to the case's artifact folder):
  c/fsmpc_types.h      shared: fsmpc_real (precision switch FSMPC_REAL_IS_FLOAT), fsmpc_status;
                       identical bytes for every case
  c/fsmpc_<case>.h     constants (units in comments), sizes, provenance macros, documented API
  c/fsmpc_<case>.c     static const tables and the pure, re-entrant online functions
  c/example_main.c     closed loop of kappa_fb on the plant model (3.2), prints the final error
  c/Makefile.inc       make fragment, relative paths only
  c/codegen.json       {precision, files, symbols, point_location, tolerances, provenance}

Formatting is done only by the Jinja filters defined here (``c_real`` etc.); numbers are written
with Python's shortest round-trip repr (plus the ``f`` suffix in float builds), so the text is
deterministic and every double round-trips exactly.
"""
from __future__ import annotations

import hashlib
import json
import math
import re
from pathlib import Path

import jinja2
import numpy as np

from design.codegen.bst import build_tree
from design.errors import DesignError

TEMPLATES = Path(__file__).resolve().parents[2] / "templates"
TYPES_VERSION = 1
# membership tolerances (absolute, on unit-norm rows, times the scale of the data) and the
# allocator's feasibility tolerance (relative, as design/allocator.py FEAS_TOL)
TOLERANCES = {"double": {"empc": 1e-9, "alloc": 1e-9}, "float": {"empc": 1e-5, "alloc": 1e-5}}
IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
NULL_TOL = 1e-12          # design/allocator.py: null-space components below this are ignored


_TREES = {}               # memo of the search trees built in this process (e.g. float and double of one case)


def clear_cache():
    _TREES.clear()


# --- filters (all number formatting lives here) ------------------------------------------------
def _real_text(v, precision):
    v = float(v)
    if not math.isfinite(v):
        raise DesignError(f"codegen: non-finite constant {v!r} cannot be written to C")
    if v == 0.0:
        v = 0.0                                       # no "-0.0"
    text = repr(v)
    if "e" not in text and "." not in text:          # repr always has one of them; be explicit
        text += ".0"
    return text + ("f" if precision == "float" else "")


@jinja2.pass_context
def c_real(ctx, v):
    """One scalar literal of type fsmpc_real: '0.5' (double) or '0.5f' (float)."""
    return _real_text(v, ctx["precision"])


@jinja2.pass_context
def c_reals(ctx, values, per_line=6, indent=4):
    """Initialiser of a 1-D array: '{a, b, c}' (wrapped every ``per_line`` values)."""
    items = [_real_text(v, ctx["precision"]) for v in np.asarray(values, float).ravel()]
    return _braced(items, per_line, indent)


@jinja2.pass_context
def c_matrix(ctx, rows, indent=4):
    """Initialiser of a 2-D array, one row per line: '{\\n    {a, b},\\n    {c, d}\\n}'."""
    rows = np.atleast_2d(np.asarray(rows, float))
    pad = " " * indent
    inner = ",\n".join(pad + "{" + ", ".join(_real_text(v, ctx["precision"]) for v in r) + "}"
                       for r in rows)
    return "{\n" + inner + "\n" + " " * max(indent - 4, 0) + "}"


def c_ints(values, per_line=16, indent=4):
    """Initialiser of a 1-D integer array."""
    return _braced([str(int(v)) for v in np.asarray(values).ravel()], per_line, indent)


def c_int(v):
    return str(int(v))


def c_string(s):
    """C string literal (ASCII, escaped)."""
    s = str(s)
    if not s.isascii():
        raise DesignError(f"codegen: non-ASCII text {s!r} in a C string")
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def c_comment(s):
    """Text safe inside a /* */ comment."""
    return str(s).replace("*/", "* /").replace("/*", "/ *")


def _braced(items, per_line, indent):
    if len(items) <= per_line:
        return "{" + ", ".join(items) + "}"
    pad = " " * indent
    lines = [pad + ", ".join(items[k:k + per_line]) for k in range(0, len(items), per_line)]
    return "{\n" + ",\n".join(lines) + "\n" + " " * max(indent - 4, 0) + "}"


def environment():
    """The one Jinja environment of the code generator."""
    env = jinja2.Environment(loader=jinja2.FileSystemLoader(str(TEMPLATES)),
                             undefined=jinja2.StrictUndefined, trim_blocks=True, lstrip_blocks=True,
                             keep_trailing_newline=True, autoescape=False)
    env.filters.update(c_real=c_real, c_reals=c_reals, c_matrix=c_matrix, c_ints=c_ints,
                       c_int=c_int, c_string=c_string, c_comment=c_comment)
    return env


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


def _orbit(orbit):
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


def _terminal_cost(d, where):
    tc = d["terminal_cost"]
    poly = _mat(tc, "e5_poly", (3,), f"{where} terminal_cost")
    return {"W": _mat(tc, "W", (5, 5), f"{where} terminal_cost"), "a1": _num(tc, "e5_abs", where),
            "a2": float(poly[0]), "a3": float(poly[1]), "a4": float(poly[2])}


def _kappa1(d):
    w = "kappa1.json"
    ts = d["terminal_set"]
    if ts.get("kind") != "ellipsoid":
        raise DesignError(f"codegen: {w} terminal_set.kind must be 'ellipsoid', got {ts.get('kind')!r}")
    return {"cost": _terminal_cost(d, w), "P_set": _mat(ts, "P", (5, 5), f"{w} terminal_set"),
            "beta": _num(ts, "beta", f"{w} terminal_set"),
            "K": _mat(d, "K", (3, 5), w), "P": _mat(d, "P", (5, 5), w)}


def _kappa2(d):
    w = "kappa2.json"
    ts = d["terminal_set"]
    if ts.get("kind") != "polytope_interval":
        raise DesignError(f"codegen: {w} terminal_set.kind must be 'polytope_interval', got {ts.get('kind')!r}")
    A = _mat(ts, "A", (None, 4), f"{w} terminal_set")
    if len(A) == 0:
        raise DesignError(f"codegen: {w} terminal_set.A has no rows")
    return {"cost": _terminal_cost(d, w), "A": A, "b": _mat(ts, "b", (len(A),), f"{w} terminal_set"),
            "rows": len(A), "e5_max": _num(ts, "e5_max", f"{w} terminal_set"),
            "P_bar": (_square(d["P_bar"], "matrix", (4, 5), f"{w} P_bar") if isinstance(d.get("P_bar"), dict)
                      else _square(d, "P_bar", (4, 5), w)),
            "k_w": _num(_where(d, "k_w", ("weights",)), "k_w", w),
            "u3_max": _num(_where(d, "u3_max", ("cylinder", "X_t2")), "u3_max", w),
            "r_empc": _num(_where(d, "r_empc", ("cylinder",)), "r_empc", w)}


def _where(d, key, sections):
    """The dict holding ``key``: d itself or the first of d[section] that has it (kappa2.json keeps
    k_w under "weights" and u3_max, r_empc under "cylinder")."""
    if key in d and not isinstance(d[key], dict):
        return d
    for sec in sections:
        if isinstance(d.get(sec), dict) and key in d[sec]:
            return d[sec]
    raise DesignError(f"codegen: kappa2.json has no {key!r} (looked at the top level and in {sections})")


def _empc(d, precision):
    w = "empc_partition.json"
    axes = d.get("axes")
    if axes not in ("separable", "coupled"):
        raise DesignError(f"codegen: {w} axes must be 'separable' or 'coupled', got {axes!r}")
    nx, nu = (2, 1) if axes == "separable" else (4, 2)
    prob = d["problem"]
    _mat(prob, "A", (nx, nx), f"{w} problem")
    _mat(prob, "B", (nx, nu), f"{w} problem")
    regions = d["regions"]
    if not regions:
        raise DesignError(f"codegen: {w} has no regions")
    rows_A, rows_b, starts, F, g, H, f, c = [], [], [0], [], [], [], [], []
    for k, r in enumerate(regions):
        rw = f"{w} regions[{k}]"
        A = _mat(r, "A", (None, nx), rw)
        rows_A.append(A)
        rows_b.append(_mat(r, "b", (len(A),), rw))
        starts.append(starts[-1] + len(A))
        F.append(_mat(r, "F", (nu, nx), rw))
        g.append(_mat(r, "g", (nu,), rw))
        H.append(_mat(r, "H", (nx, nx), rw))
        f.append(_mat(r, "f", (nx,), rw))
        c.append(_num(r, "c", rw))
    scale = max(1.0, max(float(np.abs(b).max()) for b in rows_b))
    tol = TOLERANCES[precision]["empc"] * scale
    key = hashlib.sha256(json.dumps([[r["A"], r["b"]] for r in regions]).encode()).hexdigest()
    if key not in _TREES:                     # the tree depends only on the regions' rows
        if len(_TREES) >= 8:
            _TREES.clear()
        _TREES[key] = build_tree(list(zip(rows_A, rows_b)), tol)
    tree = _TREES[key]
    leaf_start = np.cumsum([0] + [len(leaf) for leaf in tree["leaves"]])
    return {"axes": axes, "nx": nx, "nu": nu, "n_regions": len(regions), "horizon": int(prob["horizon"]),
            "A": np.vstack(rows_A), "b": np.concatenate(rows_b), "row_start": starts,
            "n_rows": starts[-1], "F_flat": np.array(F).reshape(len(regions), -1), "g": np.array(g),
            "H_flat": np.array(H).reshape(len(regions), -1),
            "f": np.array(f), "c": np.array(c), "tol": tol, "tree": tree,
            "node_h": np.array([nd["h"] for nd in tree["nodes"]]).reshape(-1, nx),
            "node_d": [nd["d"] for nd in tree["nodes"]],
            "node_left": [nd["left"] for nd in tree["nodes"]],
            "node_right": [nd["right"] for nd in tree["nodes"]],
            "leaf_start": leaf_start, "leaf_regions": [r for leaf in tree["leaves"] for r in leaf]}


def _symbols(p, ctx):
    names = ["centre_state", "error_state", "truncate", "kappa_fb", "local_to_body", "thrust_resultant"]
    if ctx["allocator"] is not None:
        names.append("allocate")
    names.append("evaluate_kfb")
    if ctx["empc"] is not None:
        names += ["empc_locate", "empc_locate_linear", "empc_evaluate", "empc_mu"]
    if ctx["kappa1"] is not None:
        names += ["kappa1_terminal_cost", "kappa1_in_terminal_set"]
    if ctx["kappa2"] is not None:
        names += ["kappa2_terminal_cost", "kappa2_in_terminal_set"]
    return [f"{p}_{n}" for n in names]


def build_context(name, precision, upstream):
    """Template context from the case name, the precision and the upstream JSON dicts."""
    if precision not in TOLERANCES:
        raise DesignError(f"codegen: precision must be 'double' or 'float', got {precision!r}")
    if "orbit" not in upstream:
        raise DesignError("codegen: the orbit stage (virtual_fault.json) is required")
    provs = {k: v.get("provenance") for k, v in upstream.items()}
    hashes = {k: (p or {}).get("inputs_sha256") for k, p in provs.items()}
    if len(set(hashes.values())) != 1 or None in hashes.values():
        raise DesignError("codegen: the upstream artifacts were made from different inputs "
                          f"(inputs_sha256 {hashes}); rerun the stale stages")
    ctx = _orbit(upstream["orbit"])
    ctx.update(case=name, CASE=name.upper(), p=f"fsmpc_{name}", P=f"FSMPC_{name.upper()}",
               precision=precision, is_float=precision == "float", types_version=TYPES_VERSION,
               provenance=provs["orbit"], tol=TOLERANCES[precision],
               kappa1=_kappa1(upstream["kappa1"]) if "kappa1" in upstream else None,
               kappa2=_kappa2(upstream["kappa2"]) if "kappa2" in upstream else None,
               empc=_empc(upstream["empc"], precision) if "empc" in upstream else None)
    ctx["alloc_tol"] = TOLERANCES[precision]["alloc"]
    ctx["symbols"] = _symbols(ctx["p"], ctx)
    return ctx


def render(name, precision, upstream):
    """{relative path: text} of the C files (without codegen.json) and the context."""
    ctx = build_context(name, precision, upstream)
    env = environment()
    out = {
        "c/fsmpc_types.h": env.get_template("fsmpc_types.h.j2").render(types_version=TYPES_VERSION),
        f"c/fsmpc_{name}.h": env.get_template("fsmpc_case.h.j2").render(ctx),
        f"c/fsmpc_{name}.c": env.get_template("fsmpc_case.c.j2").render(ctx),
        "c/example_main.c": env.get_template("example_main.c.j2").render(ctx),
        "c/Makefile.inc": env.get_template("Makefile.inc.j2").render(ctx),
    }
    return out, ctx


def codegen_stage(case, upstream):
    """The stage function: {relative path: text | JSON object}."""
    name = case.name
    precision = case.tuning.precision
    files, ctx = render(name, precision, upstream)
    meta = {
        "stage": "codegen",
        "case": name,
        "precision": precision,
        "files": sorted(files),
        "sha256": {k: hashlib.sha256(v.encode()).hexdigest() for k, v in sorted(files.items())},
        "symbols": ctx["symbols"],
        "parts": {"allocator": ctx["allocator"] is not None, "empc": ctx["empc"] is not None,
                  "kappa1": ctx["kappa1"] is not None, "kappa2": ctx["kappa2"] is not None},
        "tolerances": {"empc_membership": ctx["empc"]["tol"] if ctx["empc"] else None,
                       "allocator_feasibility": ctx["alloc_tol"]},
        "point_location": None if ctx["empc"] is None else {
            "method": "binary search tree over region hyperplanes (Tondel, Johansen & Bemporad 2003)",
            "regions": ctx["empc"]["n_regions"], "nodes": len(ctx["empc"]["tree"]["nodes"]),
            "leaves": len(ctx["empc"]["tree"]["leaves"]), "max_depth": ctx["empc"]["tree"]["depth"],
            "max_leaf_regions": max(len(x) for x in ctx["empc"]["tree"]["leaves"]),
            "candidate_planes": ctx["empc"]["tree"]["planes"]},
        "provenance": ctx["provenance"],
    }
    meta["summary"] = {"codegen": {"precision": precision, "symbols": len(ctx["symbols"]),
                                   "parts": meta["parts"], "point_location": meta["point_location"]}}
    files["c/codegen.json"] = meta
    return files
