"""C files of the online NMPC (5.12) of a case (issue 12, READINGS N1): data only, for the fixed
runtime templates/runtime/fsmpc_nmpc*.c.

    nmpc_files(case, upstream, precision) -> {relative path: text}

  c/fsmpc_<case>_nmpc.h   sizes, iteration bounds, work size, workspace type, step macro
  c/fsmpc_<case>_nmpc.c   one constant fsmpc_nmpc_data per controller (kappa1, kappa2)
  c/nmpc_example.c        closed loop of every controller on the error dynamics (4.21)
  c/Makefile.nmpc.inc     make fragment: $(FSMPC_<CASE>_NMPC_OBJS), <p>_nmpc_example / _run
  (the fixed runtime c/fsmpc_nmpc*.c, *.h: ``runtime_files``, copied into every case package by
  the codegen stage)

``upstream`` as in the codegen stage: "orbit" (virtual_fault.json) and, if designed, "kappa1"
and "kappa2" (their terminal_cost / terminal_set, design/terminal.py form).
"""

from pathlib import Path

import numpy as np

from design.codegen.nmpc_table import ELLIPSOID, RUNTIME, VERSION, nmpc_table, work_len
from design.codegen.runtime import RUNTIME_SOURCES
from design.errors import DesignError
from design.empc.closed_loop import closed_loop_terminal
from design.empc.artifact import empc_table_of
from design.orbit.artifact import orbit_from_json
from design.sim.nmpc import nmpc_data

CONTROLLERS = (("kappa1", "k1", "kappa1 (Sec. 5.2)"), ("kappa2", "k2", "kappa2 (Sec. 5.3)"))
EXAMPLE_STEPS = 200
EXAMPLE_SCALE = 0.9       # the example starts at 0.9 of the terminal set's extent along e1 = e2


def runtime_files():
    """{c/<name>: text} of the fixed runtime (verbatim)."""
    return {f"c/{p.name}": p.read_text() for p in sorted(RUNTIME.glob("fsmpc_nmpc*.[ch]"))}


def example_start(table, omega0):
    """A start inside the terminal set (so inside the feasible set): e1 = e2 = s, e3 = e4 = 0,
    e5 = 0, alpha = 0, s = 0.9 of the largest such s in the terminal set. Returned as the
    centre state's error e (the example integrates the error dynamics)."""
    d = np.array([1.0, 1.0, 0.0, 0.0, 0.0])
    if table["terminal_kind"] == ELLIPSOID:
        P = np.asarray(table["P"]).reshape(5, 5)
        s = np.sqrt(table["beta"] / float(d @ P @ d))
    else:
        A = np.asarray(table["T_A"]).reshape(-1, 4)
        b = np.asarray(table["T_b"])
        ad = A @ d[:4]
        s = float(np.min(b[ad > 0] / ad[ad > 0]))
    return [float(v) for v in (EXAMPLE_SCALE * s * d).tolist() + [0.0]]


def _terminal_value(terminal_cost, upstream):
    """The closed-loop eMPC cost of an "empc_closed_loop_cost" terminal cost (design/empc/closed_loop.py),
    else None."""
    if terminal_cost.get("kind") != "empc_closed_loop_cost":
        return None
    if "empc" not in upstream:
        raise DesignError("codegen: kappa2.json terminal_cost.kind is empc_closed_loop_cost but there is no "
                          "empc_partition.json (its law table)")
    return closed_loop_terminal(terminal_cost, empc_table_of(upstream["empc"]))


def controllers(case, upstream, precision):
    name = case.name
    orbit = orbit_from_json(upstream["orbit"])
    out = []
    for key, kind, title in CONTROLLERS:
        if key not in upstream:
            continue
        k = upstream[key]
        nd = nmpc_data(kind, case, orbit, k["terminal_cost"], k["terminal_set"],
                       terminal_value=_terminal_value(k["terminal_cost"], upstream))
        t = nmpc_table(nd, precision)
        n = work_len(t)
        out.append({"key": key, "title": title, "t": t, "p": f"fsmpc_{name}_{key}",
                    "P": f"FSMPC_{name.upper()}_{key.upper()}", "work_len": n,
                    "work_bytes": n * (4 if precision == "float" else 8),
                    "max_iter_step": (t["max_iter"] + 2 * t["max_iter_cold"]
                                      + (t["max_region_solves"] - 1) * t["max_iter"]),
                    "value": t["value"],
                    "terminal_kind": "ellipsoid" if t["terminal_kind"] == ELLIPSOID else "polytope x interval",
                    "start": example_start(t, nd.omega0)})
    return out


def nmpc_files(case, upstream, precision, env):
    """{relative path: text}; empty if the case has neither kappa1 nor kappa2."""
    ctrls = controllers(case, upstream, precision)
    if not ctrls:
        return {}, []
    name = case.name
    stems = sorted(p.stem for p in RUNTIME.glob("fsmpc_nmpc*.c"))
    ctx = {"case": name, "p": f"fsmpc_{name}", "P": f"FSMPC_{name.upper()}", "precision": precision,
           "runtime_stems": stems,
           "has_value": any(c["value"] for c in ctrls),
           "case_runtime_stems": [Path(f).stem for f in RUNTIME_SOURCES],
           "is_float": precision == "float", "version": VERSION, "controllers": ctrls,
           "provenance": upstream["orbit"]["provenance"], "steps": EXAMPLE_STEPS}
    files = {f"c/fsmpc_{name}_nmpc.h": env.get_template("fsmpc_case_nmpc.h.j2").render(ctx),
             f"c/fsmpc_{name}_nmpc.c": env.get_template("fsmpc_case_nmpc.c.j2").render(ctx),
             "c/nmpc_example.c": env.get_template("nmpc_example.c.j2").render(ctx),
             "c/Makefile.nmpc.inc": env.get_template("Makefile_nmpc.inc.j2").render(ctx)}
    symbols = [f"{c['p']}_nmpc" for c in ctrls]
    return files, symbols
