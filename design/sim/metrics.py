"""metrics.json of a closed-loop run: convergence, distance to the reference, constraint
violations, solver statistics and the impulse of the working thrusters."""
import numpy as np

from design.sim.plant import U_TOL

CONVERGED = 0.1                      # ||(e1..e4)|| threshold of time_to_converge


def _stats(values, pcts=True):
    v = np.asarray([x for x in values if x is not None], float)
    if not len(v):
        return None
    out = {"median": float(np.median(v)), "max": float(np.max(v))}
    if pcts:
        out["p95"] = float(np.percentile(v, 95))
        out["mean"] = float(np.mean(v))
    return out


def _convergence(tt, en):
    """(time, sample index) after which ||(e1..e4)|| < CONVERGED at every later sample, or (None, None)."""
    above = np.flatnonzero(en >= CONVERGED)
    if not len(above):
        return 0.0, 0
    if above[-1] == len(en) - 1:
        return None, None
    kc = int(above[-1]) + 1
    return float(tt[kc]), kc


DEFINITIONS = {
    "time_to_converge": f"first sample time after which ||(e1..e4)|| < {CONVERGED} at every "
                        f"later controller sample (null if it never stays)",
    "distance_to_reference": "|robot position (x1, y1) - chi(t)| (approaches r on the orbit)",
    "constraint_violations": f"controller steps whose demand left U by more than {U_TOL} N or "
                             "could not be allocated within the thruster bounds",
    "solve_time": "wall-clock seconds per controller evaluation (statistics, and per_step in order); "
                  "machine-dependent",
    "runtime": "python: casadi + IPOPT (design/sim/nmpc.py); c: the compiled C runtime "
               "(templates/runtime/fsmpc_nmpc*.c via ctypes; solve_time includes the ctypes call)",
    "impulse_working_thrusters": "sum over working thrusters of F_ij * delta (N s)",
}


def closed_loop_metrics(meta, rows, plant, ctrl, log, is_law):
    """``meta`` extended by the run's metrics (``log``: per-step iterations, solve_time, impulse)."""
    tt = np.array([r["t"] for r in rows])
    en = np.array([np.linalg.norm(r["e"][:4]) for r in rows])
    dist = np.array([np.hypot(r["x"][0] - r["chi"][0], r["x"][1] - r["chi"][1]) for r in rows])
    ttc, kc = _convergence(tt, en)
    half = len(en) // 2
    its = log["iterations"]
    metrics = dict(meta)
    metrics.update({
        "infeasible_start": False,
        "time_to_converge": ttc,
        "final_error": float(en[-1]),
        "final_error_state": [float(v) for v in rows[-1]["e"][:5]],
        "max_distance_to_reference": float(dist.max()),
        "final_distance_to_reference": float(dist[-1]),
        "distance_to_reference_after_convergence": None if kc is None else
        {"min": float(dist[kc:].min()), "max": float(dist[kc:].max())},
        "max_error_second_half": float(en[half:].max()),
        "max_abs_e5_after_convergence": None if kc is None else
        float(max(abs(r["e"][4]) for r in rows[kc:])),
        "constraint_violations": int(plant.violations),
        "max_input_excess": float(plant.max_excess),
        "input_tolerance": U_TOL,
        "fallback_steps": int(ctrl.fallback_steps),
        **({"terminal_region_resolves": int(ctrl.nmpc.region_resolves)}
           if getattr(getattr(ctrl, "nmpc", None), "d", None) is not None
           and ctrl.nmpc.d.terminal_value is not None else {}),
        "controller_steps": len(rows) - 1,
        "iterations": None if is_law else {"median": float(np.median(its)), "max": int(np.max(its))},
        "solve_time": dict(_stats(log["solve_time"]), machine_dependent=True, unit="s",
                           per_step=[float(v) for v in log["solve_time"]]),
        "impulse_working_thrusters": log["impulse"],
        "definitions": DEFINITIONS,
    })
    return metrics
