"""Stage "codegen" (issue 5): C99 code rendered from the JSON artifacts of the design stages.

    codegen_stage(case, upstream) -> {relative path: text or JSON object}

``upstream`` holds the parsed JSON of the upstream stages: "orbit" (virtual_fault.json, required)
and, optionally, "kappa1" (kappa1.json), "kappa2" (kappa2.json) and "empc" (empc_partition.json).
A key that is absent means the corresponding functions are not emitted and a macro
``FSMPC_<CASE>_HAS_<PART> 0`` says so; a key that is present must be complete and consistent.
From ``case`` only the name and ``tuning.precision`` are used; everything else comes from the JSON
(the templates never see a live Python object of the design stages).

Outputs (relative to the case's artifact folder):
  c/fsmpc_types.h, c/fsmpc_runtime.h, c/fsmpc_rt_util.h, c/fsmpc_kfb.c, c/fsmpc_alloc.c,
  c/fsmpc_alloc_qp.c, c/fsmpc_empc.c, c/fsmpc_empc_path.c, c/fsmpc_terminal.c, c/example_main.c
                       the fixed, hand-written runtime (templates/runtime/), copied verbatim:
                       identical bytes for every case; it holds every algorithm
  c/fsmpc_<case>.h     constants (units in comments), sizes, provenance macros, documented API
  c/fsmpc_<case>.c     data only: static const tables, the const scenario description
                       fsmpc_<case>_scenario, thin wrappers forwarding to the runtime (no loops)
  c/example_case.h     binds the fixed example program (runtime example_main.c: closed loop of
                       kappa_fb on the plant model (3.2), terminal ingredients, eMPC) to the case
  c/Makefile.inc       make fragment, relative paths only
  c/codegen.json       {precision, files, symbols, point_location, tolerances, provenance}

Formatting is done only by the Jinja filters defined here (``c_real`` etc.); numbers are written
with Python's shortest round-trip repr (plus the ``f`` suffix in float builds), so the text is
deterministic and every double round-trips exactly.
"""
from __future__ import annotations

import functools
import hashlib
import math
from pathlib import Path

import jinja2
import numpy as np

from design.codegen.inputs import TOLERANCES, empc_context, kappa1_context, kappa2_context, orbit_context
from design.errors import DesignError

from design.codegen.runtime import (RUNTIME, RUNTIME_EXAMPLE, RUNTIME_HEADERS, RUNTIME_SOURCES,  # noqa: F401
                                    RUNTIME_VERSION, TEMPLATES, TYPES_VERSION)
TEST_API_MACRO = "FSMPC_ENABLE_TEST_API"   # test-only functions (the linear-scan locator)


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


@jinja2.pass_context
def c_rows(ctx, rows, indent=4):
    """Initialiser of a flat (row-major) array from a 2-D one, one row per line."""
    rows = np.atleast_2d(np.asarray(rows, float))
    pad = " " * indent
    inner = ",\n".join(pad + ", ".join(_real_text(v, ctx["precision"]) for v in r) for r in rows)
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


@functools.lru_cache(maxsize=1)
def environment():
    """The one Jinja environment of the code generator, one per process: its templates are compiled
    once (~50 ms each), and reloaded when a file changes (Jinja's auto_reload)."""
    env = jinja2.Environment(loader=jinja2.FileSystemLoader(str(TEMPLATES)),
                             undefined=jinja2.StrictUndefined, trim_blocks=True, lstrip_blocks=True,
                             keep_trailing_newline=True, autoescape=False)
    env.filters.update(c_real=c_real, c_reals=c_reals, c_matrix=c_matrix, c_rows=c_rows, c_ints=c_ints,
                       c_int=c_int, c_string=c_string, c_comment=c_comment)
    return env


def _symbols(p, ctx):
    """Functions of the case API (the test-only ones are listed by _test_symbols)."""
    names = ["centre_state", "error_state", "truncate", "kappa_fb", "local_to_body", "thrust_resultant"]
    names += ["allocate", "allocate_qp", "evaluate_kfb"]
    if ctx["empc"] is not None:
        names += ["empc_locate", "empc_evaluate", "empc_mu"]
    if ctx["kappa1"] is not None:
        names += ["kappa1_terminal_cost", "kappa1_in_terminal_set"]
    if ctx["kappa2"] is not None:
        names += ["kappa2_terminal_cost", "kappa2_in_terminal_set"]
    return [f"{p}_{n}" for n in names]


def _test_symbols(p, ctx):
    """Functions compiled only with -DFSMPC_ENABLE_TEST_API."""
    return []


def runtime_files():
    """{relative path: text} of the fixed runtime, copied verbatim into every case package."""
    out = {}
    for name in RUNTIME_HEADERS + RUNTIME_SOURCES + (RUNTIME_EXAMPLE,):
        path = RUNTIME / name
        try:
            out[f"c/{name}"] = path.read_text(encoding="ascii")
        except (OSError, UnicodeDecodeError) as exc:
            raise DesignError(f"codegen: cannot read the runtime file {path.name}: {exc}") from None
    return out


def build_context(name, precision, upstream):
    """Template context from the case name, the precision and the upstream JSON dicts."""
    if precision not in TOLERANCES:
        raise DesignError(f"codegen: precision must be 'double' or 'float', got {precision!r}")
    if "orbit" not in upstream:
        raise DesignError("codegen: the orbit stage (virtual_fault.json) is required")
    if name == "rt" or name.startswith("rt_"):
        raise DesignError(f"codegen: case name {name!r}: the prefix fsmpc_rt_ belongs to the C runtime")
    provs = {k: v.get("provenance") for k, v in upstream.items()}
    hashes = {k: (p or {}).get("inputs_sha256") for k, p in provs.items()}
    if len(set(hashes.values())) != 1 or None in hashes.values():
        raise DesignError("codegen: the upstream artifacts were made from different inputs "
                          f"(inputs_sha256 {hashes}); rerun the stale stages")
    ctx = orbit_context(upstream["orbit"])
    ctx.update(case=name, CASE=name.upper(), p=f"fsmpc_{name}", P=f"FSMPC_{name.upper()}",
               precision=precision, is_float=precision == "float", types_version=TYPES_VERSION,
               runtime_version=RUNTIME_VERSION, runtime_headers=RUNTIME_HEADERS,
               runtime_stems=[Path(f).stem for f in RUNTIME_SOURCES],
               provenance=provs["orbit"], tol=TOLERANCES[precision],
               kappa1=kappa1_context(upstream["kappa1"]) if "kappa1" in upstream else None,
               kappa2=kappa2_context(upstream["kappa2"]) if "kappa2" in upstream else None,
               empc=None)
    if "empc" in upstream:
        ctx["empc"] = empc_context(upstream["empc"], precision)
    if ctx["kappa2"] is not None and ctx["kappa2"]["path"] is not None and ctx["empc"] is None:
        raise DesignError("codegen: kappa2's closed-loop terminal cost needs the eMPC law table "
                          "(empc_partition.json)")
    ctx["alloc_tol"] = TOLERANCES[precision]["alloc"]
    ctx["symbols"] = _symbols(ctx["p"], ctx)
    ctx["test_symbols"] = _test_symbols(ctx["p"], ctx)
    return ctx


def render(name, precision, upstream):
    """{relative path: text} of the C files (without codegen.json) and the context."""
    ctx = build_context(name, precision, upstream)
    env = environment()
    out = runtime_files()
    out.update({
        f"c/fsmpc_{name}.h": env.get_template("fsmpc_case.h.j2").render(ctx),
        f"c/fsmpc_{name}.c": env.get_template("fsmpc_case.c.j2").render(ctx),
        "c/example_case.h": env.get_template("example_case.h.j2").render(ctx),
        "c/Makefile.inc": env.get_template("Makefile.inc.j2").render(ctx),
    })
    return out, ctx


def codegen_stage(case, upstream, progress=None):
    """The stage function: {relative path: text | JSON object}."""
    name = case.name
    precision = case.tuning.precision
    files, ctx = render(name, precision, upstream)
    from design.codegen.nmpc import nmpc_files, runtime_files as nmpc_runtime   # issue 12: online NMPC (5.12)
    nmpc, nmpc_symbols = nmpc_files(case, upstream, precision, environment())
    files.update(nmpc)
    files.update(nmpc_runtime())                  # the NMPC runtime is part of every case package
    meta = {
        "stage": "codegen",
        "case": name,
        "precision": precision,
        "files": sorted(files),
        "sha256": {k: hashlib.sha256(v.encode()).hexdigest() for k, v in sorted(files.items())},
        "symbols": ctx["symbols"],
        "test_symbols": {"macro": TEST_API_MACRO, "symbols": ctx["test_symbols"]},
        "runtime": {"version": RUNTIME_VERSION,
                    "files": [f"c/{f}" for f in RUNTIME_HEADERS + RUNTIME_SOURCES + (RUNTIME_EXAMPLE,)]
                    + sorted(nmpc_runtime())},
        "parts": {"allocator": True, "explicit_allocator": ctx["allocator"] is not None, "empc": ctx["empc"] is not None,
                  "kappa1": ctx["kappa1"] is not None, "kappa2": ctx["kappa2"] is not None},
        "nmpc": {"data": nmpc_symbols, "runtime": "fsmpc_nmpc.h (READINGS N1-N8)"},
        "tolerances": {"empc_membership": ctx["empc"]["tol"] if ctx["empc"] else None,
                       "allocator_feasibility": ctx["alloc_tol"]},
        "point_location": None if ctx["empc"] is None else {
            "method": "law tree over facet planes, labels = merged laws (design/empc/, issue 14)",
            "regions": ctx["empc"]["n_regions"], "laws": ctx["empc"]["n_laws"],
            "labels": len(ctx["empc"]["label_law"]),
            "closed_loop_T_max": (ctx["kappa2"] or {}).get("path", {}) and ctx["kappa2"]["path"]["T_max"],
            "nodes": ctx["empc"]["n_nodes"], "planes": ctx["empc"]["n_planes"],
            "max_depth": ctx["empc"]["tree"]["depth"], "eps": ctx["empc"]["eps"],
            "candidate_planes": ctx["empc"]["tree"]["candidate_planes"]},
        "provenance": ctx["provenance"],
    }
    meta["summary"] = {"codegen": {"precision": precision, "symbols": len(ctx["symbols"]),
                                   "parts": meta["parts"], "point_location": meta["point_location"]}}
    files["c/codegen.json"] = meta
    return files
