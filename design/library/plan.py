"""Fault library (issue 13): every fault scenario of a robot with at most K failed
thrusters, each stuck at 0 or at its f_max, grouped into congruence classes under the
layout's symmetry group (Def. 7, Prop. 1; READINGS G2), one kind per class
(READINGS L1) and the dispatch table mapping each scenario onto its class'
representative (READINGS L2).

This module is the plan: pure functions of the robot (and the micro-orbit radius, to
decide whether micro-orbiting applies). The designs themselves are ordinary cases
(design/library/jobs.py writes one case file per micro_orbit class and runs
``pipeline.py run`` on it).
"""

from dataclasses import dataclass
from itertools import combinations, product


from design.errors import NotApplicable
from design.orbit.input_sets import fault_case
from design.scenarios.symmetry import canonical_scenario, congruence_classes, map_scenario, symmetry_group
from design.orbit.virtual_fault import micro_orbit

KINDS = ("micro_orbit", "nominal", "uncontrollable")


@dataclass(frozen=True)
class Member:
    faults: tuple          # ((thruster index, stuck force), ...) sorted by index
    element: int           # index into the group: maps this scenario onto the representative


@dataclass(frozen=True)
class FaultClass:
    representative: tuple  # ((index, force), ...): the canonical scenario (READINGS G2)
    members: tuple         # Member, the representative first
    kind: str
    fault_case: str
    orientation_controllable: bool
    reason: str


@dataclass(frozen=True)
class LibraryPlan:
    robot: object
    max_failures: int
    group: tuple
    classes: tuple

    @property
    def scenarios(self):
        return sum(len(c.members) for c in self.classes)


def enumerate_scenarios(robot, max_failures):
    """Every failed set of at most ``max_failures`` thrusters, each stuck at 0 or f_max
    (Def. 5 at the extremes), as sorted ((index, force), ...) tuples; no failure first."""
    out = []
    for k in range(min(max_failures, robot.n) + 1):
        for failed in combinations(range(robot.n), k):
            for forces in product(*[(0.0, robot.thrusters[i].f_max) for i in failed]):
                out.append(tuple(zip(failed, forces)))
    return out


def mapping_element(robot, group, faults, representative):
    """The group element taking ``faults`` onto ``representative`` (READINGS L2): a
    rotation (det Q = +1) whenever one exists, else the first reflection."""
    target = dict(representative)
    hits = [k for k in range(len(group)) if map_scenario(robot, group, k, dict(faults)) == target]
    if not hits:
        raise ValueError(f"scenario {faults} is not congruent to {representative}")
    return min(hits, key=lambda k: (group[k].det < 0, k))


def class_kind(robot, faults, radius):
    """(kind, fault case, orientation controllable, reason) of a scenario (READINGS L1)."""
    faults = dict(faults)
    case, orient = fault_case(robot, faults)
    if case == "C1":
        return "nominal", case, orient, ("0 is in the interior of U_res: the allocator with the stuck "
                                         "forces compensates the fault for any nominal controller")
    if case == "C4":
        return "uncontrollable", case, orient, "no (f_x, f_y, 0) in the interior of U_res (case C4)"
    try:
        micro_orbit(robot, faults, radius)
    except NotApplicable as exc:
        return "uncontrollable", case, orient, str(exc)
    return "micro_orbit", case, orient, (f"case {case}, orientation controllable: micro-orbit with "
                                         "kappa_fb, kappa1 and kappa2")


def plan_library(robot, max_failures, radius):
    """Enumerate, group and classify: the LibraryPlan of a robot."""
    group = tuple(symmetry_group(robot))
    cong = congruence_classes(robot, group)
    by_rep = {}
    for faults in enumerate_scenarios(robot, max_failures):
        canon, _ = canonical_scenario(robot, cong, dict(faults))
        rep = tuple(sorted(canon.items()))
        by_rep.setdefault(rep, []).append(faults)
    classes = []
    for rep, members in by_rep.items():
        ordered = sorted(members, key=lambda f: (f != rep,))          # representative first, stable
        kind, case, orient, reason = class_kind(robot, rep, radius)
        classes.append(FaultClass(rep, tuple(Member(f, mapping_element(robot, group, f, rep)) for f in ordered),
                                  kind, case, orient, reason))
    return LibraryPlan(robot, int(max_failures), group, tuple(classes))


def entry_name(robot, faults):
    """Stable, identifier-safe name of a class from its representative: thruster names
    with ``0`` or ``max`` (stuck at 0 or f_max); ``none`` for no failure."""
    parts = []
    for i, f in faults:
        tag = "max" if f == robot.thrusters[i].f_max else "0" if f == 0.0 else repr(f).replace(".", "p")
        parts.append(f"{robot.thrusters[i].name}_{tag}")
    name = "_".join(parts) or "none"      # single underscores: "__" is reserved in C++ identifiers
    return "".join(c if c.isascii() and (c.isalnum() or c == "_") else "_" for c in name)


def named(robot, faults):
    return {robot.thrusters[i].name: f for i, f in faults}


def dispatch_rows(plan):
    """One row per scenario: its failed thrusters, the class index and the group element."""
    rows = []
    for ci, c in enumerate(plan.classes):
        for m in c.members:
            rows.append({"failed": named(plan.robot, m.faults), "mask": sum(1 << i for i, _ in m.faults),
                         "class": ci, "element": m.element})
    return sorted(rows, key=lambda r: (r["mask"], [r["failed"][k] for k in sorted(r["failed"])]))


def kind_counts(plan):
    return {k: {"classes": sum(c.kind == k for c in plan.classes),
                "scenarios": sum(len(c.members) for c in plan.classes if c.kind == k)} for k in KINDS}


def plan_json(plan):
    """The plan as JSON (everything library.json holds but the designs)."""
    robot = plan.robot
    entries = []
    for ci, c in enumerate(plan.classes):
        entries.append({"id": ci, "name": entry_name(robot, c.representative),
                        "failed": named(robot, c.representative), "kind": c.kind, "fault_case": c.fault_case,
                        "orientation_controllable": c.orientation_controllable, "reason": c.reason,
                        "members": len(c.members),
                        "member_scenarios": [{"failed": named(robot, m.faults), "element": m.element}
                                             for m in c.members]})
    return {"robot": robot.name, "robot_file": robot.source, "max_failures": plan.max_failures,
            "group_order": len(plan.group), "group": [g.to_json() for g in plan.group],
            "scenarios": plan.scenarios, "classes": len(plan.classes), "kinds": kind_counts(plan),
            "entries": entries, "dispatch": dispatch_rows(plan)}
