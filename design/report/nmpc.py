"""REPORT.md section of issue 12: each ``--runtime c`` simulation beside its Python + IPOPT twin
(same case, controller, task, start, seconds and seed) and the thesis' Sec. 6.1 solve times."""

from design.report.markdown import fmt, table
from design.report.thesis_values import NAMES, THESIS_SEC_6_1

AGREE = 1e-3                                    # issue 12: final error within 1e-3 of the Python run


def _key(m):
    return (m.get("case"), m.get("controller"), m.get("task"), tuple(m.get("start", ())), m.get("seconds"),
            m.get("seed"))


def _thesis(m):
    return f"{THESIS_SEC_6_1['k1_solve' if m['controller'] == 'k1' else 'k2_solve']} s"


def section_c_runtime(sims, lines):
    """sims: [(case, run, metrics)]; appends a heading, a table and a note to ``lines``."""
    python = {_key(m): (run, m) for _, run, m in sims if m.get("runtime", "python") == "python"}
    rows = []
    for name, run, m in sims:
        if m.get("runtime") != "c" or m.get("infeasible_start"):
            continue
        twin = python.get(_key(m))
        st = m["solve_time"]
        if twin is None or twin[1].get("infeasible_start"):
            rows.append([f"`{name}` {NAMES[m['controller']]} `{run}`", "—", fmt(m["final_error"]), "—",
                         f"{m['constraint_violations']} / {m['fallback_steps']}", fmt(st["median"]), "—",
                         fmt(st["max"]), _thesis(m), "no Python run from this start"])
            continue
        p = twin[1]
        diff = abs(m["final_error"] - p["final_error"])
        ratio = p["solve_time"]["median"] / st["median"] if st["median"] > 0 else None
        verdict = ("agrees" if diff <= AGREE and m["constraint_violations"] == 0 else "**differs**")
        rows.append([f"`{name}` {NAMES[m['controller']]} `{run}` vs `{twin[0]}`", fmt(p["final_error"]),
                     fmt(m["final_error"]), fmt(diff), f"{m['constraint_violations']} / {m['fallback_steps']}",
                     fmt(st["median"]), fmt(ratio), fmt(st["max"]), _thesis(m),
                     f"{verdict} (|Δ| ≤ {AGREE:g}, 0 violations)"])
    lines += ["## Issue 12: the NMPC in the C runtime beside Python + IPOPT", ""]
    if not rows:
        lines += ["*No `--runtime c` simulation in the artifacts yet.*", ""]
        return
    lines += table(["C run vs Python run", "final ‖e1..e4‖ Python", "C", "|Δ|", "C violations / fallbacks",
                    "C median step (s)", "Python median / C median", "C worst step (s)", "thesis mean (Sec. 6.1)",
                    "comparison"], rows)
    lines += ["", "Same closed loop (plant, noise seed, allocator) with the NMPC solved by the compiled C "
              "interior-point runtime through ctypes (READINGS N1-N7). Step times are wall-clock on the machine "
              "that made the artifacts (machine-dependent, the ctypes call included); repeatable instruction "
              "counts per step are in `make bench-nmpc` (bench/bench_nmpc.py).", ""]
