"""REPORT.md section "Fault library" (issue 13): per robot with a committed library.json, the
counts, the kinds and one row per entry (READINGS L1-L3)."""

from pathlib import Path

from design.artifacts import read_json
from design.report.markdown import fmt, table


def _size(folder):
    """Bytes of an entry's generated C sources (.c and .h)."""
    c = Path(folder) / "c"
    return sum(p.stat().st_size for p in c.glob("fsmpc_*.[ch]")) if c.is_dir() else 0


def _row(art_robot, e):
    d = e.get("design") or {}
    vf, k1, k2 = d.get("virtual_fault", {}), d.get("kappa1", {}), d.get("kappa2", {})
    cert = ["certificate" in k1, (k2.get("certificate") or {}).get("passed") is True]
    failed = ", ".join(f"{k}={'F_max' if v else '0'}" for k, v in e["failed"].items()) or "none"
    if e["kind"] != "micro_orbit":
        why = "allocator with the stuck forces" if e["kind"] == "nominal" else e["reason"]
        return [e["id"], failed, e["kind"], e["fault_case"], e["members"], "", "", "", "", "", "", why]
    size = _size(art_robot / e["files"]) if e.get("files") else 0
    return [e["id"], failed, e["kind"], e["fault_case"], e["members"], fmt(vf.get("omega0")),
            fmt(k1.get("beta")), fmt(k2.get("r_empc")), (k2.get("empc") or {}).get("regions", ""),
            "passed" if all(cert) else "**failed**", f"{size / 1e6:.2f} MB", ""]


def library_section(art, lines):
    """Append the section for every artifacts/<robot>/library.json (nothing if there is none)."""
    libs = sorted(Path(art).glob("*/library.json"))
    if not libs:
        return
    lines += ["## Fault library (issue 13)", "",
              "`pipeline.py library` enumerates every scenario with at most K failed thrusters stuck at 0 or "
              "F_max, groups them into congruence classes and designs each micro_orbit class once; "
              "`fsmpc_<robot>_dispatch()` maps a detected fault onto its entry and the isometry (READINGS L1-L3). "
              "C size: the entry's generated C source (the compiled size is measured in bench/).", ""]
    for path in libs:
        lib = read_json(path)
        k = lib["kinds"]
        lines += [f"**{lib['robot']}**, K = {lib['max_failures']}: {lib['scenarios']} scenarios in "
                  f"{lib['classes']} classes (symmetry group of order {lib['group_order']}); "
                  + ", ".join(f"{n} {v['classes']} classes / {v['scenarios']} scenarios" for n, v in k.items())
                  + f"; tuning `{lib['tuning']['file']}`.", ""]
        rows = [_row(path.parent, e) for e in lib["entries"]]
        lines += table(["id", "representative", "kind", "case", "members", "omega0", "beta", "r_eMPC",
                        "eMPC regions", "certificates", "C source", "reason"], rows) + [""]
