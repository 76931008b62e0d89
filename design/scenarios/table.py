"""Stage "scenarios": all 2^n failed subsets of a robot, grouped into congruence
classes (Table 3.1), and the fault cases each unique failed set can be in when its
thrusters stick at 0 or f_max (Table 3.2, Lemma 1)."""

from math import comb

import numpy as np

from design.artifacts import provenance
from design.orbit.input_sets import CASE_NAMES, extreme_case_codes
from design.scenarios.symmetry import burnside_counts, congruence_classes, symmetry_group, warn_loose_symmetry

CASES = CASE_NAMES


def scenario_table(robot):
    warn_loose_symmetry(robot)
    group = symmetry_group(robot)
    cong = congruence_classes(robot, group)
    reps, counts = cong.classes()
    unique = []
    for uid, (mask, size) in enumerate(zip(reps.tolist(), counts.tolist())):
        failed = [i for i in range(robot.n) if mask >> i & 1]
        codes, _ = extreme_case_codes(robot, failed)
        unique.append({
            "id": uid,
            "failed": [robot.thrusters[i].name for i in failed],
            "orbit_size": size,
            "case_all_max": CASE_NAMES[codes[-1]],     # assignment bits all 1 = all at f_max
            "case_all_zero": CASE_NAMES[codes[0]],
            "cases_extremes": [CASE_NAMES[c] for c in np.unique(codes)],
        })
    by_size = np.array([len(u["failed"]) for u in unique])
    by_failures = [{"failures": k, "total": comb(robot.n, k), "unique": int((by_size == k).sum()),
                    "cases": {c: int(sum(c in u["cases_extremes"] for u in unique if len(u["failed"]) == k))
                              for c in CASES}}
                   for k in range(robot.n + 1)]
    assert [b["unique"] for b in by_failures] == burnside_counts(group, robot.n)
    return {
        "robot": robot.name,
        "robot_file": robot.source,
        "n_thrusters": robot.n,
        "thrusters": robot.names,
        "group_order": len(group),
        "group": [g.to_json() for g in group],
        "by_failures": by_failures,
        "unique": unique,
        "provenance": provenance(robot.sha256),
    }


def format_table(table):
    """Table 3.1 and Table 3.2 side by side."""
    lines = [f"robot {table['robot']}: {table['n_thrusters']} thrusters, symmetry group of order "
             f"{table['group_order']}",
             "",
             "            Table 3.1                | Table 3.2: unique failed sets that can be in case",
             " failures     total   unique         |   C1     C2     C3     C4   (stuck at 0 or f_max)",
             " " + "-" * 84]
    for b in table["by_failures"]:
        c = b["cases"]
        lines.append(f" {b['failures']:8d} {b['total']:9d} {b['unique']:8d}         | "
                     + "  ".join(f"{c[k]:5d}" for k in CASES))
    tot = sum(b["total"] for b in table["by_failures"])
    uni = sum(b["unique"] for b in table["by_failures"])
    lines += [" " + "-" * 84, f" {'all':>8} {tot:9d} {uni:8d}"]
    return "\n".join(lines)
