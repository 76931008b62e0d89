"""Stage "orbit" (issue 3): scenario, fault case, virtual fault, micro-orbit, kappa_fb
gains and the allocator data of one case, as ``virtual_fault.json``."""

import numpy as np

from design.orbit.allocator import pair_allocator
from design.orbit.artifact import orbit_from_json
from design.artifacts import provenance
from design.errors import DesignError, InputError, NotApplicable
from design.orbit.kappa_fb import lqr_gains
from design.scenarios.symmetry import canonical_scenario, congruence_classes, symmetry_group, warn_loose_symmetry
from design.orbit.virtual_fault import micro_orbit


def robot_json(robot):
    return {"name": robot.name, "file": robot.source, "mass": robot.mass, "inertia": robot.inertia,
            "thrusters": [{"name": t.name, "position": list(t.position), "direction": list(t.direction),
                           "f_max": t.f_max} for t in robot.thrusters],
            "D": robot.D}


def allocator_json(robot, faults):
    pa = pair_allocator(robot, faults)
    if pa is None:
        return {"kind": "qp", "explicit": None}
    return {"kind": "pairs", "explicit": {
        "pairs": [list(p) for p in pa.pairs], "V": pa.V, "V_pinv": pa.V_pinv, "null": pa.null,
        "lo": pa.lo, "hi": pa.hi, "F_fault": pa.F_fault, "stuck": pa.stuck}}


def orbit_inputs(orbit, stage):
    """M, omega0, radius, delta, A_U, b_U from virtual_fault.json (its one reader,
    design/orbit/artifact.py), as the downstream stages (kappa1, kappa2) need them; U must have
    an interior."""
    o = orbit_from_json(orbit)
    if not o.U_interior:
        raise DesignError(f"{stage}: U has no interior (equality rows): no terminal set")
    return dict(M=o.M, omega0=o.omega0, radius=o.radius, delta=o.delta, A_U=o.U_A, b_U=o.U_b)


def orbit_stage(case):
    robot, t = case.robot, case.tuning
    try:
        mo = micro_orbit(robot, case.faults, t.radius)
    except NotApplicable as exc:
        raise InputError(case.path, "faults", str(exc)) from None
    warn_loose_symmetry(robot)
    group = symmetry_group(robot)
    canon, k = canonical_scenario(robot, congruence_classes(robot, group), case.faults)
    gains = lqr_gains(t.kfb_Q, t.kfb_R)
    ang = mo.frame_angle
    vf = {"F_fault": mo.F_fault, "F_virt": mo.F_virt, "norm": float(np.hypot(*mo.F_virt[:2])),
          "ball_radius": mo.ball_radius, "omega0": mo.omega0, "radius": mo.radius, "frame_angle": ang}
    canonical = {"failed": {robot.thrusters[i].name: f for i, f in sorted(canon.items())},
                 "group_element": group[k].to_json()}
    kfb = {"k1": gains.k1, "k2": gains.k2, "k3": gains.k3, "K": gains.K, "Q": t.kfb_Q, "R": t.kfb_R,
           "gain_choice": "continuous-time LQR of (5.1) with weights Q, R; structure (5.3)"}
    return {
        "stage": "orbit",
        "case": case.name,
        "case_file": case.source,
        "robot": robot_json(robot),
        "failed": case.failed_names,
        "fault_case": mo.fault_case,
        "orientation_controllable": mo.orientation_controllable,
        "canonical_scenario": canonical,
        "sets": {"U_rem": mo.U_rem.to_json(), "U_res": mo.U_res.to_json(),
                 "U": mo.U.to_json(),
                 "frames": "U_rem, U_res: body frame; U = U_res - F_virt in the local frame"},
        "virtual_fault": {**vf, "frame_rotation": mo.frame_rotation, "F_comp": mo.F_comp,
                          "F_virt_local": mo.frame_rotation @ mo.F_virt},
        "M": mo.M,
        "delta": t.delta,
        "interpretation": t.interpretation,
        "kappa_fb": kfb,
        "allocator": allocator_json(robot, case.faults),
        "summary": {"case": case.name, "robot": robot.name, "failed": case.failed_names,
                    "fault_case": mo.fault_case, "orientation_controllable": mo.orientation_controllable,
                    "canonical_scenario": canonical, "virtual_fault": vf, "kappa_fb": kfb},
        "provenance": provenance(case.inputs_sha256),
    }


def orbit_files(case, upstream=None, progress=None):
    """Stage "orbit" in the form of the stage table: {"virtual_fault.json": orbit_stage(case)}."""
    return {"virtual_fault.json": orbit_stage(case)}
