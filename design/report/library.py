"""REPORT.md section "Fault library" (issue 13): per robot with a committed library.json, the
counts, the kinds and one row per entry (READINGS L1-L3)."""

from pathlib import Path

from design.artifacts import read_json
from design.report.markdown import fmt, table


def _size(folder, pattern="*"):
    """Bytes of the files under ``folder`` matching ``pattern`` (0 if it does not exist)."""
    folder = Path(folder)
    return sum(p.stat().st_size for p in folder.rglob(pattern) if p.is_file()) if folder.is_dir() else 0


def _mb(n):
    return f"{n / 1e6:.2f} MB"


def _tables(art_robot, lib):
    """One line per shared normalized eMPC table and one for the package and the library's files."""
    out = []
    for t in lib.get("tables", []):
        doc = read_json(art_robot / t["file"])
        out.append(f"- shared eMPC table `{t['key'][:12]}…` (`{t['file']}`): {doc['regions']} regions, "
                   f"{len(doc['law_table']['laws'])} laws, {len(doc['law_table']['nodes'])} tree nodes, "
                   f"entries {', '.join(str(i) for i in t['entries'])}; {_mb((art_robot / t['file']).stat().st_size)}")
    c = art_robot / lib["c_package"]["folder"]
    data_c = _size(c, "fsmpc_" + lib["robot"] + "_library.c")
    out.append(f"- C package `{lib['c_package']['folder']}/`: {_mb(_size(c))} of source (the library data, each shared "
               f"table once: {_mb(data_c)}); every file of the library: "
               f"{_mb(_size(art_robot / 'library') + (art_robot / 'library.json').stat().st_size)}")
    return out + [""]


def _row(art_robot, e):
    d = e.get("design") or {}
    vf, k1, k2 = d.get("virtual_fault", {}), d.get("kappa1", {}), d.get("kappa2", {})
    cert = ["certificate" in k1, (k2.get("certificate") or {}).get("passed") is True]
    failed = ", ".join(f"{k}={'F_max' if v else '0'}" for k, v in e["failed"].items()) or "none"
    if e["kind"] != "micro_orbit":
        why = "allocator with the stuck forces" if e["kind"] == "nominal" else e["reason"]
        return [e["id"], failed, e["kind"], e["fault_case"], e["members"], "", "", "", "", "", "", "", why]
    size = _size(art_robot / e["files"]) if e.get("files") else 0
    table = f"shared `{e['empc_table'][:12]}…`" if e.get("empc_table") else "own"
    return [e["id"], failed, e["kind"], e["fault_case"], e["members"], fmt(vf.get("omega0")),
            fmt(k1.get("beta")), fmt(k2.get("r_empc")), (k2.get("empc") or {}).get("regions", ""), table,
            "passed" if all(cert) else "**failed**", _mb(size), ""]


def library_section(art, lines):
    """Append the section for every artifacts/<robot>/library.json (nothing if there is none)."""
    libs = sorted(Path(art).glob("*/library.json"))
    if not libs:
        return
    lines += ["## Fault library (issue 13)", "",
              "`pipeline.py library` enumerates every scenario with at most K failed thrusters stuck at 0 or "
              "F_max, groups them into congruence classes and designs each micro_orbit class once; "
              "`fsmpc_<robot>_dispatch()` maps a detected fault onto its entry and the isometry (READINGS L1-L3). "
              "files: the entry's committed files (JSON, C; its eMPC table, when shared, is stored once in "
              "library/tables/, READINGS S13.4); the compiled size is measured by `make bench-library`.", ""]
    for path in libs:
        lib = read_json(path)
        k = lib["kinds"]
        lines += [f"**{lib['robot']}**, K = {lib['max_failures']}: {lib['scenarios']} scenarios in "
                  f"{lib['classes']} classes (symmetry group of order {lib['group_order']}); "
                  + ", ".join(f"{n} {v['classes']} classes / {v['scenarios']} scenarios" for n, v in k.items())
                  + f"; tuning `{lib['tuning']['file']}`.", ""]
        rows = [_row(path.parent, e) for e in lib["entries"]]
        lines += table(["id", "representative", "kind", "case", "members", "omega0", "beta", "r_eMPC",
                        "eMPC regions", "eMPC table", "certificates", "files", "reason"], rows) + [""]
        lines += _tables(path.parent, lib)
