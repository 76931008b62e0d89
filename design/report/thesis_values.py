"""Thesis values quoted by the reproduction report, each with its section; the report always labels
them "thesis" and never presents them as our results (every number of ours comes from the artifacts)."""

THESIS_TABLE_3_1 = {1: (8, 1), 2: (28, 6), 3: (56, 7), 4: (70, 13), 5: (56, 7), 6: (28, 6), 7: (8, 1)}
THESIS_TABLE_3_1_TOTAL = (256, 43)          # "from 0 to 8 faults is 256 while there are only 43"
THESIS_TABLE_3_2 = {                         # C1, C2, C3, C4
    "1": ("always", "-", "-", "-"),
    "2": ("yes", "faults at 0 or max", "-", "-"),
    "3": ("yes", "yes", "yes", "-"),
    "4": ("yes", "yes", "yes", "faults at 0 or max"),
    "5+": ("yes", "yes", "yes", "yes"),
}
THESIS_APPENDIX_B = [   # (parameter, thesis value, how to read ours)
    ("m", "14.5 kg", "robot.mass"),
    ("J", "0.370 kg m²", "robot.inertia"),
    ("d", "0.14 m", "robot.lever"),
    ("F_max", "1.75 N", "robot.f_max"),
    ("δ_env", "0.01 s", "t.delta_env"),
    ("δ", "0.1 s", "t.delta"),
    ("noise on position", "δ_env·U[−0.25 m, 0.25 m]", "t.noise_position"),
    ("noise on orientation", "δ_env·U[−0.25 rad, 0.25 rad]", "t.noise_orientation"),
    ("failed actuators", "F31 = F41 = F_max", "case.faults"),
    ("r", "0.5 m", "t.radius"),
    ("κ_fb state cost", "diag(1 1 1 1 1)", "t.kfb_Q"),
    ("κ_fb input cost", "diag(10 10 10)", "t.kfb_R"),
    ("κ1 horizon", "20", "t.k1_horizon"),
    ("κ1 Q_e", "diag(5 5 0.2 0.2 100)", "t.k1_Q_e"),
    ("κ1 Q_u", "diag(1 1 1)", "t.k1_Q_u"),
    ("κ1 linear-controller state cost", "diag(1 1 1 1 1)", "t.k1_Q_lin"),
    ("κ1 linear-controller input cost", "diag(10 10 10)", "t.k1_R_lin"),
    ("κ2 horizon", "20", "t.k2_horizon"),
    ("κ2 Q_e", "diag(1 1 1 1 1)", "t.k2_Q_e"),
    ("κ2 Q_u", "diag(0.1 0.1 0.1)", "t.k2_Q_u"),
    ("k_w", "0.1", "t.k_w"),
    ("eMPC state cost Q̂_e", "diag(1 1 1 1 1)", "t.empc_Q"),
    ("eMPC input cost Q̂_u", "diag(10 10 10)", "t.empc_R"),
    ("eMPC horizon N̂ (Sec. 6.1)", "50", "t.empc_horizon"),
    ("eMPC state box (Sec. 6.1)", "±(5.0, 5.0, 1.5, 1.5)", "t.empc_state_box"),
]
APPENDIX_B_WHY = {
    "eMPC state cost Q̂_e": "the eMPC state ê = (e1..e4) has 4 entries and its input 2 (Sec. 5.3.2): "
                           "the printed 5×5 / 3×3 weights cannot apply literally; we use their "
                           "4×4 / 2×2 leading blocks",
    "eMPC input cost Q̂_u": "see Q̂_e",
    "noise on position": "per RK4 step of δ_env, added to x1, y1 (thesis Ch. 6 footnote 2)",
    "noise on orientation": "per RK4 step of δ_env, added to α",
}
THESIS_SEC_6_1 = {
    "k1_e5": 0.006,         # "only ± 0.006 rad" (ellipsoid)
    "k2_e5": 0.129,         # "e5 within ± 0.129 rad"
    "k2_e1": 5.0,           # "stretches over 5 m in both directions along the e1-axis"
    "k1_solve": 0.0471,     # s, average, point stabilisation, AMD Ryzen 7 5700U
    "k2_solve": 0.0304,
}
THESIS_RUNS = [  # (controller, task, thesis start, what the thesis shows)
    ("kfb", "point", (5, 5, 0.1, 0, 0, 0), "Fig. 6.2a/6.3: stabilises; not the direct path"),
    ("k1", "point", (0.5, 0.2, 0.1, -0.1, 0.5, 0), "Fig. 6.2b/6.3: stabilises; infeasible from (5, 5, …)"),
    ("k2", "point", (5, 5, 0.1, 0, 0, 0), "Fig. 6.2c/6.3: stabilises, almost a straight line"),
    ("k1", "circle", (0.2, 0.5, -0.1, 0.1, 0.5, 0), "Fig. 6.4a/c: centre converges to the circle"),
    ("k2", "circle", (5, 5, 0.2, 0.3, 0.5, 0), "Fig. 6.4b/d: centre converges to the circle"),
]
NAMES = {"kfb": "κ_fb", "k1": "κ1", "k2": "κ2"}
