"""Plots of one simulation (matplotlib, Agg backend, no timestamps in the PNGs).

``plot_path``   Fig. 6.2 / 6.4 style: the reference (dark grey), the path of the
                robot (black, dashed) and of the orbit centre (grey, dashed), the robot
                drawn as a square with its thrusters (failed ones red) at a few instants
                and a dashed line from the robot to its orbit centre (black dot). Left:
                whole run; right: the last quarter, zoomed.
``plot_states`` Fig. 6.3 style: e1..e5 and alpha over time, and the inputs F_x, F_y, T
                in the body frame as the thesis splits them: the working thrusters'
                resultant F_rem = F_body - F_fault in blue (must lie in U_rem), the
                nominal part R^-1 u_tilde (5.11) in black, the controller's part u_bar in
                red and the compensation -F_comp = F_virt - F_fault (eq. 4.2) in grey,
                with U_rem's range of each component dashed.
"""

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Polygon  # noqa: E402
from scipy.optimize import linprog  # noqa: E402

SAVE = {"metadata": {"Software": None}, "dpi": 110}
TITLES = {"kfb": "κ_fb", "k1": "κ1", "k2": "κ2"}


def _rot(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s], [s, c]])


def draw_robot(ax, x, robot, faults, centre, zorder=5):
    """The robot at state x as a square with its thrusters, and the line to its orbit centre."""
    pos = np.array([t.position for t in robot.thrusters], float)
    half = 1.15 * float(np.max(np.abs(pos))) if len(pos) else 0.15
    R = _rot(x[2])
    p = np.array(x[:2])
    sq = np.array([[-half, -half], [half, -half], [half, half], [-half, half]]) @ R.T + p
    ax.add_patch(Polygon(sq, closed=True, facecolor="#9ecae1", edgecolor="#08519c", lw=0.8, zorder=zorder))
    L = 0.45 * half
    for i, t in enumerate(robot.thrusters):
        q = p + R @ np.asarray(t.position, float)
        u = R @ np.asarray(t.direction, float)
        n = np.array([-u[1], u[0]])
        tip, b1, b2 = q, q - L * u + 0.35 * L * n, q - L * u - 0.35 * L * n   # nozzle: exhaust along -u
        ax.add_patch(Polygon([tip, b1, b2], closed=True, zorder=zorder + 1, lw=0.3,
                             facecolor="#d62728" if i in faults else "#08306b", edgecolor="none"))
    ax.plot([p[0], centre[0]], [p[1], centre[1]], ls="--", color="k", lw=0.7, zorder=zorder + 2)
    ax.plot(centre[0], centre[1], "o", color="k", ms=2.5, zorder=zorder + 3)


def _reference_curve(ref, t_end):
    ts = np.linspace(0.0, t_end, 600)
    return np.array([ref(t)[0] for t in ts])


def plot_path(path, rows, robot, faults, frame_angle, radius, ref, meta):
    X = np.array([r["x"] for r in rows])
    C = np.array([r["c"] for r in rows])
    tt = np.array([r["t"] for r in rows])
    fig, axes = plt.subplots(1, 2, figsize=(11, 5.2))
    k0 = int(0.75 * (len(rows) - 1))
    for ax, sl, title in ((axes[0], slice(0, None), "whole run"),
                          (axes[1], slice(k0, None), f"t ≥ {tt[k0]:.0f} s")):
        chi = _reference_curve(ref, tt[-1]) if ref.name != "point" else np.zeros((1, 2))
        if ref.name == "point":
            ax.plot(0, 0, "x", color="#404040", ms=8, mew=1.5, label="setpoint", zorder=3)
        else:
            ax.plot(chi[:, 0], chi[:, 1], "-", color="#404040", lw=1.6, label="reference χ", zorder=2)
        ax.plot(C[sl, 0], C[sl, 1], "--", color="#9a9a9a", lw=1.0, label="orbit centre", zorder=3)
        ax.plot(X[sl, 0], X[sl, 1], "--", color="k", lw=0.8, label="robot", zorder=4)
        idx = np.arange(len(rows))[sl]
        if title == "whole run":       # robots at equal steps of the orbit centre's path length
            arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(C[:, :2], axis=0).T))])
            marks = np.searchsorted(arc, np.linspace(0.0, arc[-1], 6), side="left") if arc[-1] > 0 else [0]
            marks = np.unique(np.clip(np.append(marks, len(rows) - 1), 0, len(rows) - 1))
        else:
            marks = np.unique(np.linspace(idx[0], idx[-1], 3).round().astype(int))
        for k in marks:
            draw_robot(ax, X[k], robot, faults, C[k, :2])
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_title(title, fontsize=10)
        ax.grid(True, lw=0.3, alpha=0.5)
    axes[0].legend(loc="best", fontsize=8)
    st = ", ".join(f"{v:g}" for v in meta["start"])
    fig.suptitle(f"{meta['case']}: {TITLES.get(meta['controller'], meta['controller'])}, task {meta['task']}, "
                 f"start c = ({st}), seed {meta['seed']}", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, **SAVE)
    plt.close(fig)


def _ranges(A, b):
    """Per-component range of {A F <= b}."""
    out = []
    for i in range(3):
        c = np.zeros(3)
        c[i] = 1.0
        lo = linprog(c, A_ub=A, b_ub=b, bounds=[(None, None)] * 3, method="highs")
        hi = linprog(-c, A_ub=A, b_ub=b, bounds=[(None, None)] * 3, method="highs")
        out.append((lo.fun if lo.status == 0 else np.nan, -hi.fun if hi.status == 0 else np.nan))
    return out


def plot_states(path, rows, orbit, meta):
    tt = np.array([r["t"] for r in rows])
    E = np.array([r["e"] for r in rows])
    ctl = [r for r in rows if "F" in r]
    tc = np.array([r["t"] for r in ctl])
    T, F_fault, F_virt = orbit.frame_rotation, orbit.F_fault, orbit.F_virt
    F_rem = np.array([r["F_body"] - F_fault for r in ctl])
    nom = np.array([T.T @ r["u_nom"] for r in ctl])
    bar = np.array([T.T @ r["u_bar"] for r in ctl])
    comp = np.tile(F_virt - F_fault, (len(ctl), 1))
    rng = _ranges(orbit.U_rem_A, orbit.U_rem_b)
    fig, axes = plt.subplots(3, 3, figsize=(12, 8), sharex=True)
    labels = [("e1 (m)", 0), ("e2 (m)", 1), ("e5 (rad/s)", 4), ("e3 (m/s)", 2), ("e4 (m/s)", 3), ("α (rad)", 5)]
    for ax, (lab, i) in zip(axes[:2].ravel(), labels):
        ax.plot(tt, E[:, i], color="#1f77b4", lw=1.0)
        ax.axhline(0.0, color="k", lw=0.4)
        ax.set_ylabel(lab)
        ax.grid(True, lw=0.3, alpha=0.5)
    for j, (ax, lab) in enumerate(zip(axes[2], ("F_x (N)", "F_y (N)", "T (N m)"))):
        ax.step(tc, comp[:, j], where="post", color="#9a9a9a", lw=1.0, label="−F_comp")
        ax.step(tc, nom[:, j], where="post", color="k", lw=0.9, label="nominal R⁻¹ũ")
        ax.step(tc, bar[:, j], where="post", color="#d62728", lw=0.9, label="controller ū")
        ax.step(tc, F_rem[:, j], where="post", color="#1f77b4", lw=1.1, label="sum (thrusters)")
        for v in rng[j]:
            ax.axhline(v, color="#1f77b4", ls=":", lw=0.8)
        ax.set_ylabel(lab)
        ax.set_xlabel("t (s)")
        ax.grid(True, lw=0.3, alpha=0.5)
    axes[2, 0].legend(fontsize=7, loc="best")
    fig.suptitle(f"{meta['case']}: {TITLES.get(meta['controller'], meta['controller'])}, task {meta['task']}: "
                 f"errors e (4.21) and inputs (body frame; dotted: range of U_rem)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, **SAVE)
    plt.close(fig)
