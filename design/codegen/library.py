"""C package of a fault library (issue 13): the fixed dispatch runtime
(templates/library/fsmpc_library.[ch]), the generated library data
(fsmpc_<robot>_library.[ch]: entries, group elements, dispatch rows) and a Makefile fragment
listing every entry's generated C (OUT/<robot>/library/entries/<case>/c/). Written into
OUT/<robot>/library/c/. The Python reference is design/library/dispatch.py (READINGS L2).
"""

from pathlib import Path

import numpy as np

from design import TOOL_VERSION
from design.artifacts import StagingDir, read_json, write_atomic
from design.codegen.inputs import empc_context
from design.empc.artifact import read_empc_partition
from design.codegen.stage import RUNTIME_HEADERS, RUNTIME_SOURCES, TEMPLATES, environment
from design.library.dispatch import Isometry
from design.library.tables import resolve_shared, shared_key
from design.errors import DesignError

RUNTIME = ("fsmpc_library.h", "fsmpc_library.c")
KIND_MACRO = {"micro_orbit": "FSMPC_LIB_MICRO_ORBIT", "nominal": "FSMPC_LIB_NOMINAL",
              "uncontrollable": "FSMPC_LIB_UNCONTROLLABLE"}


def _entry(lib_dir, e):
    """Template data of one entry: its scenario data object (NULL unless a designed micro_orbit
    entry) and the terminal controller's constants."""
    out = {"id": e["id"], "label": ", ".join(f"{k}={v!r}" for k, v in e["failed"].items()) or "no failure",
           "kind": e["kind"], "kind_macro": KIND_MACRO[e["kind"]], "members": e["members"], "case": None,
           "scenario": "NULL", "k_w": 0.0, "delta": 0.0}
    folder = Path(lib_dir).parent / e["files"] if e.get("files") else None
    if e["kind"] != "micro_orbit" or folder is None or not (folder / "c" / "codegen.json").exists():
        return out
    cg = read_json(folder / "c" / "codegen.json")
    vf = read_json(folder / "virtual_fault.json")
    k2 = read_json(folder / "kappa2.json")
    out.update(case=cg["case"], scenario=scenario_symbol(cg["case"]), k_w=float(k2["weights"]["k_w"]),
               delta=float(vf["delta"]), precision=cg["precision"], P=f"FSMPC_{cg['case'].upper()}")
    raw = read_json(folder / "empc_partition.json")
    key = shared_key(raw)
    if key is not None:                        # the library's shared normalized table (READINGS S13.3, S13.4)
        part = read_empc_partition(resolve_shared(raw, folder / "empc_partition.json"), folder / "empc_partition.json")
        out.update(empc=empc_context(part, cg["precision"]), scale=part.table["scale_a"], table_key=key)
    return out


def scenario_symbol(case):
    """An entry's scenario: its own generated fsmpc_<case>_scenario. Where its eMPC table is a
    normalized one, the library defines that scenario's fsmpc_<case>_empc on the one shared copy of
    the table with the entry's scale (shared_tables; the entry's C is compiled with
    FSMPC_<CASE>_EMPC_SHARED, READINGS S13.3)."""
    return f"&fsmpc_{case}_scenario"


def shared_tables(robot, entries):
    """[{t (array prefix), empc (context), key, entries}]: one C table per shared normalized law
    table (library/tables/empc_<key>.json), and each sharing entry's t, u, name."""
    groups = {}
    for e in entries:
        if e.get("table_key"):
            groups.setdefault(e["table_key"], []).append(e)
    out = []
    for k, (key, members) in enumerate(sorted(groups.items(), key=lambda g: g[1][0]["id"])):
        t = f"fsmpc_{robot}_empc{k}"
        for e in members:
            e.update(t=t, u=f"fsmpc_{robot}_e{e['id']}", name=f"fsmpc_{e['case']}_empc")
        out.append({"t": t, "empc": members[0]["empc"], "key": key, "entries": [e["id"] for e in members]})
    return out


def _element(g):
    iso = Isometry.from_json(g)
    return {"Q": np.asarray(g["Q"], float).ravel(), "psi": iso.psi, "det": iso.det, "perm": list(iso.perm),
            "description": g["description"]}


def _rows(library, robot_fmax):
    rows = []
    for r in library["dispatch"]:
        names = list(r["failed"])
        at_max = sum(1 << library["thrusters"].index(n) for n in names
                     if r["failed"][n] == robot_fmax[library["thrusters"].index(n)])
        rows.append({"mask": r["mask"], "at_max": at_max, "entry": r["class"], "element": r["element"]})
    return sorted(rows, key=lambda r: (r["mask"], r["at_max"]))


def library_c_files(library, lib_dir, robot):
    """{file name: text} of the package."""
    if robot.n > 32:
        raise DesignError(f"library C: {robot.n} thrusters, the dispatch mask holds at most 32")
    library = dict(library, thrusters=robot.names)
    entries = [_entry(lib_dir, e) for e in library["entries"]]
    precisions = {e["precision"] for e in entries if e["case"]}
    if len(precisions) > 1:
        raise DesignError(f"library C: entries generated for different precisions {sorted(precisions)}")
    precision = precisions.pop() if precisions else "double"
    ctx = {"robot": robot.name, "ROBOT": robot.name.upper(), "tool_version": TOOL_VERSION,
           "inputs_sha256": library["provenance"]["inputs_sha256"], "scenarios": library["scenarios"],
           "classes": library["classes"], "max_failures": library["max_failures"],
           "micro_orbit": library["kinds"]["micro_orbit"]["classes"], "n_thrusters": robot.n,
           "thrusters": [{"name": t.name, "index": i} for i, t in enumerate(robot.thrusters)],
           "f_max": robot.f_max, "entries": entries, "elements": [_element(g) for g in library["group"]],
           "rows": _rows(library, list(robot.f_max)), "precision": precision,
           "tables": shared_tables(robot.name, entries)}
    env = environment()
    files = {f"fsmpc_{robot.name}_library.h": env.get_template("library/fsmpc_robot_library.h.j2").render(ctx),
             f"fsmpc_{robot.name}_library.c": env.get_template("library/fsmpc_robot_library.c.j2").render(ctx)}
    for name in RUNTIME:
        files[name] = (TEMPLATES / "library" / name).read_text()
    for name in RUNTIME_HEADERS + RUNTIME_SOURCES:                # issue 10's fixed runtime, once
        files[name] = (TEMPLATES / "runtime" / name).read_text(encoding="ascii")
    cases = [e["case"] for e in entries if e["case"]]
    files["Makefile.inc"] = _makefile(robot.name, cases, precision, [e["P"] for e in entries if e.get("t")])
    return files


def _makefile(robot, cases, precision, shared):
    """Makefile fragment: sources and include paths of the package (relative paths only); the
    entries of a shared table are compiled without their own copy (-D<P>_EMPC_SHARED)."""
    R = f"FSMPC_{robot.upper()}_LIB"
    srcs = " \\\n    ".join([f"$({R}_DIR)/{f}" for f in RUNTIME_SOURCES]
                           + [f"$({R}_DIR)/fsmpc_library.c", f"$({R}_DIR)/fsmpc_{robot}_library.c"]
                           + [f"$({R}_DIR)/../entries/{c}/c/fsmpc_{c}.c" for c in cases])
    incs = " ".join([f"-I$({R}_DIR)"] + [f"-I$({R}_DIR)/../entries/{c}/c" for c in cases]
                    + [f"-D{P}_EMPC_SHARED" for P in shared])
    flag = "1" if precision == "float" else "0"
    return (f"# Fault library of {robot}: dispatch runtime, library data and every entry's controllers.\n"
            f"# Generated by the fsmpc toolchain {TOOL_VERSION}; do not edit. Relative paths only.\n"
            f"# Usage: include path/to/library/c/Makefile.inc, compile $({R}_SRCS) with $({R}_CPPFLAGS).\n"
            f"{R}_DIR := $(patsubst %/,%,$(dir $(lastword $(MAKEFILE_LIST))))\n"
            f"{R}_SRCS := {srcs}\n"
            f"{R}_CPPFLAGS := {incs} -DFSMPC_REAL_IS_FLOAT={flag}\n"
            f"{R}_LDLIBS := -lm\n")


def package_defines(c_dir):
    """The -D flags of a written package's Makefile.inc (its CPPFLAGS), for builds without make."""
    for line in (Path(c_dir) / "Makefile.inc").read_text().splitlines():
        if "_CPPFLAGS :=" in line:
            return [w for w in line.split(":=", 1)[1].split() if w.startswith("-D")]
    raise DesignError(f"{c_dir}/Makefile.inc has no CPPFLAGS line")


def write_library_c(library, lib_dir, robot):
    """Render the package into LIB_DIR/c/ atomically (a temporary directory, then rename)."""
    files = library_c_files(library, lib_dir, robot)
    with StagingDir(Path(lib_dir) / "c") as tmp:
        for old in Path(tmp).iterdir():
            old.unlink()
        for name, text in files.items():
            write_atomic(Path(tmp) / name, text)
    return sorted(files)
