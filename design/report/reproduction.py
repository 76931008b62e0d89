"""``pipeline.py report``: the reproduction report ``artifacts/REPORT.md``.

Every number the thesis states in Ch. 3-6 and Appendix B beside ours, read from the
committed artifacts (never recomputed here):

  artifacts/<robot>/scenarios.json      Table 3.1, Table 3.2
  artifacts/<case>/summary.json         F_virt, omega0, kappa_fb, kappa1, kappa2 (and the
                                        case's ``virtual_fault.json`` for the interpretation)
  artifacts/<case>/sim/*/metrics.json   solve times, convergence (Fig. 6.2-6.4)
  design/cases/<case>.yaml              the tuning beside Appendix B

Thesis values are constants of this module, quoted with their section and always
labelled "thesis"; they are never presented as our results. Cases are grouped by
their reading (``interpretation``: adopted = M.U, thesis_literal = M^-1.U, READINGS
M1); a column appears for every reading for which an artifact exists. The text is
deterministic for given artifacts (solve times are the committed, machine-dependent
measurements). Figures are linked relative to the report.
"""

import argparse
import sys
from pathlib import Path

from design.artifacts import read_json, write_atomic
from design.orbit.artifact import orbit_from_json
from design.report.markdown import certificate_text, diag, fmt, lookup, table
from design.report.thesis_values import (APPENDIX_B_WHY, NAMES, THESIS_APPENDIX_B, THESIS_RUNS, THESIS_SEC_6_1,
                                         THESIS_TABLE_3_1, THESIS_TABLE_3_1_TOTAL, THESIS_TABLE_3_2)

ROOT = Path(__file__).resolve().parents[2]
DEFAULT_ARTIFACTS = ROOT / "artifacts"
CASES_DIR = ROOT / "design" / "cases"

def _cases(art):
    """{case name: {"summary", "interpretation", "sims", "folder"}} for every case folder."""
    out = {}
    for folder in sorted(p for p in Path(art).iterdir() if p.is_dir() and not p.name.startswith(".")):
        if not (folder / "summary.json").exists():
            continue
        vf = folder / "virtual_fault.json"
        interpretation = orbit_from_json(read_json(vf), vf).interpretation if vf.exists() else "adopted"
        sims = {}
        for m in sorted((folder / "sim").glob("*/metrics.json")) if (folder / "sim").is_dir() else []:
            sims[m.parent.name] = read_json(m)
        out[folder.name] = {"summary": read_json(folder / "summary.json"),
                            "interpretation": interpretation, "sims": sims,
                            "folder": folder}
    return out


def _by_reading(cases, key="appendix_b"):
    """The Appendix B case under each reading: adopted = the case named ``key``,
    thesis_literal = a case with that interpretation and the same faults and robot."""
    out = {}
    base = cases.get(key)
    if base is not None:
        out[base["interpretation"]] = (key, base)
    for name, c in cases.items():
        if name == key or c["interpretation"] in out:
            continue
        if base is not None and (c["summary"].get("failed") != base["summary"].get("failed")
                                 or c["summary"].get("robot") != base["summary"].get("robot")):
            continue
        out[c["interpretation"]] = (name, c)
    return out


# --------------------------------------------------------------------- sections
def _sec_ch3(art, lines):
    lines += ["## Chapter 3: fault scenarios (Table 3.1, Table 3.2)", ""]
    path = Path(art) / "kth_freeflyer" / "scenarios.json"
    if not path.exists():
        lines += ["*artifacts/kth_freeflyer/scenarios.json is missing: run `make artifacts`.*", ""]
        return
    s = read_json(path)
    byf = {b["failures"]: b for b in s["by_failures"]}
    rows = []
    for k in range(s["n_thrusters"] + 1):
        b = byf[k]
        th = THESIS_TABLE_3_1.get(k)
        ok = th is None or (th[0] == b["total"] and th[1] == b["unique"])
        rows.append([k, fmt(th[0]) if th else "(not listed)", b["total"], fmt(th[1]) if th else "(not listed)",
                     b["unique"], "agrees" if th and ok else ("0 and 8 failures are in the thesis' total of 256 / 43"
                                                             if th is None else "**differs**")])
    tot = sum(b["total"] for b in s["by_failures"])
    uni = sum(b["unique"] for b in s["by_failures"])
    rows.append(["all", THESIS_TABLE_3_1_TOTAL[0], tot, THESIS_TABLE_3_1_TOTAL[1], uni,
                 "agrees" if (tot, uni) == THESIS_TABLE_3_1_TOTAL else "**differs**"])
    lines += [f"Table 3.1, KTH freeflyer (`kth_freeflyer/scenarios.json`; symmetry group of order "
              f"{s['group_order']}: rotations and reflections, READINGS G2).", ""]
    lines += table(["failures", "thesis: scenarios", "ours", "thesis: unique", "ours", "comparison"], rows)
    lines += ["", "Table 3.2: which fault cases can occur. Thesis: as printed (✓ = can occur). Ours: the number of "
              "unique failed sets that are in the case for *some* assignment of stuck forces at 0 or F_max "
              "(the extremes; READINGS G3).", ""]
    rows = []
    for label, ks in (("1", [1]), ("2", [2]), ("3", [3]), ("4", [4]), ("5+", [5, 6, 7, 8])):
        th = THESIS_TABLE_3_2[label]
        ours = []
        for c in ("C1", "C2", "C3", "C4"):
            ours.append(" / ".join(str(byf[k]["cases"][c]) for k in ks))
        rows.append([label, *[f"{t} · **{o}**" for t, o in zip(th, ours)]])
    lines += table(["failures", "C1 thesis · ours", "C2 thesis · ours", "C3 thesis · ours", "C4 thesis · ours"], rows)
    notes = ["", "For \"5+\" our counts are per number of failures 5 / 6 / 7 / 8. The cases are taken literally "
             "and in order (READINGS G3); our counts cover stuck forces at 0 or F_max only."]
    if byf.get(5) and byf[5]["cases"]["C1"] == 0:
        notes.append("With 5 failures C1 does not occur at the extremes (it needs intermediate stuck forces).")
    hi = [k for k in range(6, s["n_thrusters"] + 1) if k in byf]
    if hi and all(byf[k]["cases"]["C1"] == 0 and byf[k]["cases"]["C3"] == 0 for k in hi):
        notes.append(f"With {hi[0]}–{hi[-1]} failures U_res has no interior, so only C2 (0 ∈ U_res) or C4 occur: "
                     "the thesis' ✓ for C1 and C3 in its \"5+\" row does not hold for them "
                     "(thesis-readings.md, Geometry and scenarios).")
    lines += ["", " ".join(notes[1:]), ""]
    ab = Path(art) / "astrobee_planar" / "scenarios.json"
    if ab.exists():
        a = read_json(ab)
        lines += [f"Beyond the thesis: the planar Astrobee abstraction ({a['n_thrusters']} thrusters, group order "
                  f"{a['group_order']}) has {sum(b['unique'] for b in a['by_failures'])} unique scenarios out of "
                  f"{sum(b['total'] for b in a['by_failures'])} (`astrobee_planar/scenarios.json`).", ""]


def _sec_ch4(cases, lines):
    lines += ["## Chapter 4: virtual fault and micro-orbit (Appendix B scenario F31 = F41 = F_max)", ""]
    reads = _by_reading(cases)
    if not reads:
        lines += ["*No Appendix B case artifact (artifacts/appendix_b/summary.json).*", ""]
        return
    cols = sorted(reads)
    head = ["quantity", "thesis"] + [f"ours ({r}: `{reads[r][0]}`)" for r in cols] + ["comparison"]
    get = lambda r, *p: lookup(reads[r][1]["summary"], *p)  # noqa: E731
    rows = [
        ["fault case", "C2 (Sec. 6.2 scenario; Fig. 3.5c is the congruent F11 = F21 = F_max: C2)"]
        + [get(r, "fault_case") for r in cols], 
        ["F_fault (N, body)", "(0, 2 F_max, 0) = (0, 3.5, 0) by (3.7)"] + [fmt(get(r, "virtual_fault", "F_fault")) for r in cols],
        ["F_virt (N, body)", "not stated (largest ball, eq. 4.4)"] + [fmt(get(r, "virtual_fault", "F_virt")) for r in cols],
        ["‖F_virt‖ (N)", "not stated"] + [fmt(get(r, "virtual_fault", "norm")) for r in cols],
        ["ball radius of (4.4) (mixed units)", "not stated"] + [fmt(get(r, "virtual_fault", "ball_radius")) for r in cols],
        ["r (m)", "0.5 (Appendix B)"] + [fmt(get(r, "virtual_fault", "radius")) for r in cols],
        ["ω0 (rad/s)", "not stated (\"follows from the virtual fault\"; the κ1 starts use ω = 0.5)"]
        + [fmt(get(r, "virtual_fault", "omega0"), 6) for r in cols],
        ["frame angle (rad)", "F_virt on local +y (Sec. 4.4)"] + [fmt(get(r, "virtual_fault", "frame_angle")) for r in cols],
        ["κ_fb gains k1, k2, k3 (5.3)", "not stated (weights diag(1…1), diag(10 10 10))"]
        + [fmt([get(r, "kappa_fb", "k1"), get(r, "kappa_fb", "k2"), get(r, "kappa_fb", "k3")]) for r in cols],
    ]
    why = ["agrees", "agrees", "thesis prints no number; ours is the centre of the largest ball in U_res with zero "
           "torque, unique by the least-compensation rule (READINGS V1, V2)", "thesis prints no number",
           "thesis prints no number", "agrees",
           "ω0 = sqrt(‖F_virt‖ / (m r)), eq. (4.6); consistent with the thesis' ω = 0.5 starts",
           "ours rotates the body frame so F_virt lies on +y (READINGS V3)",
           "continuous-time LQR of (5.1) with the Appendix B weights (READINGS F1); the thesis prints no gains"]
    rows = [r + [w] for r, w in zip(rows, why)]
    lines += table(head, rows) + [""]


def _sec_ch5(cases, lines):
    lines += ["## Chapter 5 and Sec. 6.1: terminal sets", ""]
    reads = _by_reading(cases)
    if not reads:
        return
    cols = sorted(reads)
    head = ["quantity", "thesis (Sec. 6.1)"] + [f"ours ({r}: `{reads[r][0]}`)" for r in cols] + ["why they differ"]
    get = lambda r, *p: lookup(reads[r][1]["summary"], *p)  # noqa: E731
    rows = [
        ["κ1: max |e5| on X_term (ellipsoid, e5_max = sqrt(β (P⁻¹)₅₅))", f"±{THESIS_SEC_6_1['k1_e5']} rad"]
        + [fmt(get(r, "kappa1", "e5_max")) for r in cols]
        + ["the thesis' number is not reproduced by any consistent reading found (thesis-readings.md, κ1); "
           "ours: discrete LQR K, P with the Appendix B linear-controller weights, c1 = ball radius in M·U, "
           "S-procedure β, sampled certificate (design/kappa1.py)"],
        ["κ1: max |e1| on X_term (sqrt(β (P⁻¹)₁₁))", "\"only marginally bigger than {0}\""]
        + [fmt(get(r, "kappa1", "e1_max")) for r in cols] + ["qualitative in the thesis"],
        ["κ1: β", "not stated"] + [fmt(get(r, "kappa1", "beta")) for r in cols] + [""],
        ["κ2: reach along e1 (e1_reach: largest e1 with (e1, 0, 0, 0) ∈ X_t,1)",
         f"\"stretches over {THESIS_SEC_6_1['k2_e1']:g} m in both directions\""]
        + [fmt(get(r, "kappa2", "empc", "e1_reach")) for r in cols]
        + ["the 5 m is the eMPC state box (Sec. 6.1). Input sets in ǔ-space are M·U (adopted, physical units); "
           "the thesis prints M⁻¹·U (Sec. 5.3.3, Remark 33), which mixes units and gives a far larger set "
           "(READINGS M1; thesis-readings.md: the literal reading is what reproduces the 5 m"
           + ("; compare the thesis_literal column)" if "thesis_literal" in cols else
              "; no thesis_literal artifact exists yet)")],
        ["κ2: e5 interval (e5_max)", f"±{THESIS_SEC_6_1['k2_e5']} rad"] + [fmt(get(r, "kappa2", "e5_max")) for r in cols]
        + ["e5_max = δ u3,max / k_ω (per-step gain, thesis-readings.md κ2); u3,max from the cylinder (5.55) in "
           "M·U (adopted) or M⁻¹·U (literal)"],
        ["κ2: eMPC horizon N̂, regions", "N̂ = 50, regions not stated"]
        + [fmt([get(r, "kappa2", "empc", "horizon"), get(r, "kappa2", "empc", "regions")]) for r in cols] + [""],
        ["κ2: eMPC table (normalized: the shared a = 1 table scaled by a; own: solved for this case), "
         "state-box ratio", "—"]
        + [fmt([get(r, "kappa2", "empc", "table"), get(r, "kappa2", "empc", "box_ratio")]) for r in cols]
        + ["beyond the thesis: ratio = max over the box-free feasible set of |x_i| a / box_i; < 1 proves the "
           "state box inactive, so the normalized table is exact (READINGS E1)"],
        ["κ1 certificate (sampled, worst input / invariance / decrease margins)", "none (not checked)"]
        + [certificate_text(get(r, "kappa1", "certificate")) for r in cols]
        + ["beyond the thesis: sampled check of the terminal controller on X_term (READINGS K1.8)"],
        ["κ2 certificate (sampled, worst input / invariance / decrease margins)", "none (not checked)"]
        + [certificate_text(get(r, "kappa2", "certificate")) for r in cols]
        + ["beyond the thesis (READINGS K2.8); under thesis_literal the terminal controller's F leaves U, so its "
           "certificate fails by construction (READINGS K2.9): that column reproduces numbers, not guarantees"],
    ]
    lines += table(head, rows) + [""]
    _five_metres(cases, reads, lines)
    other = sorted(n for n, c in cases.items() if n not in {v[0] for v in reads.values()} and lookup(c["summary"], "kappa2"))
    for n in other:
        s = cases[n]["summary"]
        lines += [f"Case `{n}` ({cases[n]['interpretation']}): κ2 eMPC horizon N̂ = "
                  f"{fmt(lookup(s, 'kappa2', 'empc', 'horizon'))}, e1_reach = {fmt(lookup(s, 'kappa2', 'empc', 'e1_reach'))} m, "
                  f"e5_max = {fmt(lookup(s, 'kappa2', 'e5_max'))} rad, regions = "
                  f"{fmt(lookup(s, 'kappa2', 'empc', 'regions'))}.", ""]
    for name, c in sorted(cases.items()):
        pngs = sorted(p for p in c["folder"].glob("*.png"))
        for p in pngs:
            lines += [f"![{name}: {p.stem}]({name}/{p.name})", ""]


def _five_metres(cases, reads, lines, key="appendix_b_5m"):
    """Sec. 6.1's "5 m" κ2 set: the adopted reading with the horizon found for it (issue 11) beside
    the thesis and the thesis_literal reading."""
    if key not in cases:
        return
    cols = [(key, cases[key])] + ([reads["thesis_literal"]] if "thesis_literal" in reads else [])
    get = lambda c, *p: lookup(c["summary"], "kappa2", *p)  # noqa: E731
    rows = [["e1_reach (m)", f"\"over {THESIS_SEC_6_1['k2_e1']:g} m\""] + [fmt(get(c, "empc", "e1_reach")) for _, c in cols],
            ["eMPC horizon N̂, regions", "N̂ = 50"] + [fmt([get(c, "empc", "horizon"), get(c, "empc", "regions")])
                                                     for _, c in cols],
            ["e5_max (rad)", f"±{THESIS_SEC_6_1['k2_e5']}"] + [fmt(get(c, "e5_max")) for _, c in cols],
            ["terminal cost, decrease (5.58) certified", "quadratic, assumed"]
            + [f"{get(c, 'terminal_cost_kind') or 'quadratic'}, {fmt(get(c, 'decrease_certified'))}" for _, c in cols],
            ["κ2 certificate (sampled)", "none"] + [certificate_text(get(c, "certificate")) for _, c in cols]]
    lines += [f"Sec. 6.1's \"κ2 terminal set stretches over 5 m\" under the adopted M·U reading: `{key}` uses the "
              "smallest N̂ with e1_reach ≥ 4.9 m, found by bisection on the exact sets X_t,1(N̂) "
              "(`pipeline.py horizon design/cases/appendix_b_5m.yaml --reach 4.9`, READINGS K2.12); "
              "thesis_literal gets its 5 m from M⁻¹·U at N̂ = 50 (READINGS K2.9).", ""]
    lines += table(["quantity", "thesis (Sec. 6.1)"] + [f"ours (`{n}`, {c['interpretation']})" for n, c in cols],
                    rows) + [""]


def _sims(cases):
    out = []
    for name, c in sorted(cases.items()):
        for run, m in sorted(c["sims"].items()):
            out.append((name, run, m))
    return out


def _sec_solve(cases, lines):
    lines += ["## Sec. 6.1: solve times of the NMPC (point stabilisation)", ""]
    rows = []
    for name, run, m in _sims(cases):
        if m.get("controller") not in ("k1", "k2") or m.get("infeasible_start") or m.get("task") != "point":
            continue
        st = m["solve_time"]
        th = THESIS_SEC_6_1["k1_solve" if m["controller"] == "k1" else "k2_solve"]
        rt = "C runtime" if m.get("runtime") == "c" else "Python + IPOPT"
        rows.append([f"`{name}` {NAMES[m['controller']]} ({rt}, `{run}`)", f"{th} s (mean)", fmt(st.get("mean")),
                     fmt(st["median"]), fmt(st["p95"]), fmt(st["max"]),
                     fmt([m["iterations"]["median"], m["iterations"]["max"]])])
    over = [r[0] for r in rows if float(r[5]) > 0.1]
    if rows:
        lines += table(["run", "thesis", "ours: mean (s)", "median", "p95", "max", "iterations median, max"], rows)
    else:
        lines += ["*No NMPC point-stabilisation run in the artifacts yet.*"]
    lines += ["", "Machine-dependent: the thesis measured on an AMD Ryzen 7 5700U laptop (casadi); ours are wall-clock "
              "times of IPOPT (MUMPS) through casadi on the machine that made the committed artifacts, warm-started "
              "from the shifted previous solution (design/nmpc.py; the first step is a cold start). Means and "
              "medians are below the sampling time δ = 0.1 s"
              + (f"; the slowest single step exceeds it in {', '.join(over)}" if over else ", and so is every step")
              + ". The simulation applies each input at its sampling instant (computation delay is not modelled). "
              "*C runtime* rows solve the same NMPC with the compiled C interior-point solver "
              "(templates/runtime/fsmpc_nmpc*.c, through ctypes; READINGS N1-N7); see the section below.",
              ""]
    from design.report.nmpc import section_c_runtime      # issue 12
    section_c_runtime(_sims(cases), lines)


def _sec_ch6(cases, lines):
    lines += ["## Chapter 6: closed-loop simulations (Fig. 6.2–6.4)", "",
              "Thesis: qualitative (figures). Ours: `metrics.json` of each run (seeded Appendix B noise; "
              "time_to_converge = first time after which ‖(e1..e4)‖ < 0.1 for good).", ""]
    rows = []
    for name, run, m in _sims(cases):
        th = next((t for t in THESIS_RUNS if t[0] == m.get("controller") and t[1] == m.get("task")), None)
        thesis = th[3] + f", start {fmt(th[2])}" if th else "—"
        same = th is not None and tuple(float(v) for v in th[2]) == tuple(float(v) for v in m["start"])
        reading = cases[name]["interpretation"]
        if m.get("infeasible_start"):
            ext = lookup(m, "feasible_extent_along_start", "s_max")
            res = (f"**infeasible start** (exit 3): phase-1 σ = {fmt(lookup(m, 'phase1', 'sigma'))}; feasible up to "
                   f"s = {fmt(ext)} of the way from the reference")
            if m["controller"] == "k1" and tuple(m["start"][:2]) == (5.0, 5.0):
                cmp = "agrees: the thesis reports κ1 infeasible from (5, 5, …)"
            elif same:
                cmp = (f"**differs**: the thesis runs from this start; under the {reading} reading the feasible set "
                       f"of (5.12) with N = {m.get('horizon')} does not contain it")
            else:
                cmp = "not a thesis run"
            rows.append([f"`{name}`", NAMES.get(m["controller"], m["controller"]), m["task"], fmt(m["start"]),
                         thesis, res, "—", "—", "—", cmp, "—"])
            continue
        ttc = m["time_to_converge"]
        if same:
            cmp = "agrees: converges" if ttc is not None else "**differs**: does not converge"
        else:
            cmp = ("start inside our feasible set instead of the thesis' (see the infeasible-start row)"
                   if ttc is not None else "**does not converge**")
        if m.get("terminal_guarantee_covers_reference") is False:
            cmp += "; terminal ingredients designed for point stabilisation only (READINGS S.10)"
        key = {"k1": "kappa1", "k2": "kappa2"}.get(m["controller"])
        cert = lookup(cases[name]["summary"], key, "certificate", "passed") if key else None
        if reading == "thesis_literal":
            cmp += "; thesis_literal terminal set: uncertified (READINGS K2.9)"
        elif cert is False:
            cmp += f"; the {NAMES[m['controller']]} certificate of this case fails (see its summary.json)"
        ctrl = NAMES.get(m["controller"], m["controller"]) + (" (C)" if m.get("runtime") == "c" else "")
        rows.append([f"`{name}`", ctrl, m["task"], fmt(m["start"]), thesis,
                     "never" if ttc is None else f"{ttc:g} s of {m['seconds']:g} s",
                     fmt(m["final_error"]), fmt(m["final_distance_to_reference"]),
                     f"{m['constraint_violations']} / {m['fallback_steps']}", cmp,
                     f"[path]({name}/sim/{run}/path.png), [states]({name}/sim/{run}/states.png)"])
    if rows:
        lines += table(["case", "ctrl", "task", "start c", "thesis", "ours: converged", "final ‖e1..e4‖",
                         "final distance to χ (→ r)", "violations / fallbacks", "comparison", "figures"], rows)
    else:
        lines += ["*No simulation in the artifacts yet (`pipeline.py simulate …`).*"]
    lines += [""]
    circ = [m for _, _, m in _sims(cases) if m.get("task") == "circle" and not m.get("infeasible_start")]
    if circ:
        ref = circ[0]["reference"]
        lines += [f"Circle: radius {ref['radius']:g} m through the origin, period {ref['period']:g} s "
                  f"(ω_c = {ref['rate']:.4f} rad/s, acceleration {ref['acceleration']:.4f} m/s², "
                  f"{100 * circ[0]['reference_feasibility']['used_fraction']:.0f} % of the zero-torque input disk of U). "
                  "The thesis states no rate; its published code uses 2π/30 rad/s (READINGS S.1). The terminal "
                  "ingredients of κ1 and κ2 are designed for point stabilisation (trajectory acceleration 0): for the "
                  "circle their guarantee does not cover the reference "
                  "(`terminal_guarantee_covers_reference` in metrics.json); the thesis does not say which "
                  "acceleration its terminal sets assume for Fig. 6.4.", ""]
    for name, run, m in _sims(cases):
        if m.get("infeasible_start"):
            continue
        lines += [f"### `{name}` {NAMES.get(m['controller'], m['controller'])} {m['task']} from c = {fmt(m['start'])}", "",
                  f"![path]({name}/sim/{run}/path.png)", "", f"![states]({name}/sim/{run}/states.png)", ""]


def _sec_appendix_b(cases, lines):
    from design.case import load_case
    lines += ["## Appendix B: parameters", ""]
    path = CASES_DIR / "appendix_b.yaml"
    if not path.exists():
        return
    case = load_case(path)
    t, robot = case.tuning, case.robot
    lever = sorted({round(abs(float(p)), 12) for th in robot.thrusters for p in th.position if abs(float(p)) > 0})
    vals = {"robot.mass": f"{robot.mass:g} kg", "robot.inertia": f"{robot.inertia:g} kg m²",
            "robot.lever": " / ".join(f"{v:g}" for v in lever) + " m",
            "robot.f_max": " / ".join(sorted({f"{f:g}" for f in robot.f_max})) + " N",
            "t.delta_env": f"{t.delta_env:g} s", "t.delta": f"{t.delta:g} s",
            "t.noise_position": f"δ_env·U[−{t.noise_position:g}, {t.noise_position:g}] m",
            "t.noise_orientation": f"δ_env·U[−{t.noise_orientation:g}, {t.noise_orientation:g}] rad",
            "case.faults": ", ".join(f"{k} = {v:g} N" for k, v in case.failed_names.items()),
            "t.radius": f"{t.radius:g} m", "t.kfb_Q": diag(t.kfb_Q.tolist()), "t.kfb_R": diag(t.kfb_R.tolist()),
            "t.k1_horizon": str(t.k1_horizon), "t.k1_Q_e": diag(t.k1_Q_e.tolist()), "t.k1_Q_u": diag(t.k1_Q_u.tolist()),
            "t.k1_Q_lin": diag(t.k1_Q_lin.tolist()), "t.k1_R_lin": diag(t.k1_R_lin.tolist()),
            "t.k2_horizon": str(t.k2_horizon), "t.k2_Q_e": diag(t.k2_Q_e.tolist()), "t.k2_Q_u": diag(t.k2_Q_u.tolist()),
            "t.k_w": f"{t.k_w:g}", "t.empc_Q": diag(t.empc_Q.tolist()), "t.empc_R": diag(t.empc_R.tolist()),
            "t.empc_horizon": str(t.empc_horizon),
            "t.empc_state_box": "±" + fmt([float(v) for v in t.empc_state_box])}
    rows = []
    for name, thesis, key in THESIS_APPENDIX_B:
        ours = vals[key]
        rows.append([name, thesis, ours, APPENDIX_B_WHY.get(name, "")])
    lines += [f"`design/cases/appendix_b.yaml` (interpretation: {t.interpretation}).", ""]
    lines += table(["parameter", "thesis", "ours", "note"], rows) + [""]


def build_report(art):
    art = Path(art)
    cases = _cases(art)
    lines = ["# Reproduction report: the KTH micro-orbiting thesis vs this toolchain", "",
             "Generated by `python pipeline.py report` from the committed artifacts; do not edit. Columns "
             "labelled *thesis* quote the thesis (`../shared/seed`), with its section; everything else is ours. "
             "Readings (ids like M1, G3, S.1) are in `design/READINGS.md`.", ""]
    _sec_ch3(art, lines)
    from design.report.library import library_section
    library_section(art, lines)
    _sec_ch4(cases, lines)
    _sec_ch5(cases, lines)
    _sec_solve(cases, lines)
    _sec_ch6(cases, lines)
    _sec_appendix_b(cases, lines)
    return "\n".join(lines).rstrip("\n") + "\n"


def cmd_report(args):
    art = Path(args.artifacts)
    if not art.is_dir():
        from design.errors import InputError
        raise InputError(art, "--artifacts", "not a directory")
    out = Path(args.out) if args.out else art / "REPORT.md"
    write_atomic(out, build_report(art))
    print(f"report: wrote {out}", file=sys.stderr)
    return 0


def register(subparsers):
    """Add the ``report`` subcommand (call with the object from add_subparsers())."""
    p = subparsers.add_parser(
        "report", help="write artifacts/REPORT.md: every thesis number beside ours",
        description="Write the reproduction report: Table 3.1, Table 3.2, F_virt, omega0, the terminal-set "
        "extents of Sec. 6.1, the solve times and the convergence of Fig. 6.2-6.4, each beside the thesis' "
        "value, with the reason where they differ, for every reading (adopted, thesis_literal) for which an "
        "artifact exists. Reads only committed artifacts (scenarios.json, summary.json, sim/*/metrics.json) "
        "and design/cases/appendix_b.yaml; figures are linked relative to the report.",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--artifacts", default=str(DEFAULT_ARTIFACTS), help="artifact directory (default artifacts/)")
    p.add_argument("--out", help="output file (default ARTIFACTS/REPORT.md)")
    p.set_defaults(func=cmd_report)
    return p
