"""References chi(t) of the orbit centre (Sec. 6.2-6.3; READINGS S.1, S.3): the point, the 2 m
circle, a CSV trajectory (cubic spline, rest to rest), and rho_U, the largest zero-torque force disk
in U that bounds a dynamically feasible reference's m |chi''| (Sec. 2.3.2, (a2))."""
import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from design.errors import InputError

CIRCLE_RADIUS = 2.0
CIRCLE_PERIOD = 30.0                 # s (READINGS S.1)


class PointReference:
    name = "point"

    def __call__(self, t):
        z = np.zeros(2)
        return z, z.copy(), z.copy()

    def max_acceleration(self):
        return 0.0

    def describe(self):
        return {"kind": "point", "chi": [0.0, 0.0]}


@dataclass
class CircleReference:
    radius: float = CIRCLE_RADIUS
    period: float = CIRCLE_PERIOD
    name = "circle"

    @property
    def rate(self):
        return 2.0 * math.pi / self.period

    def __call__(self, t):
        w, R = self.rate, self.radius
        c, s = math.cos(w * t), math.sin(w * t)
        return (np.array([R * c - R, R * s]), np.array([-R * w * s, R * w * c]),
                np.array([-R * w * w * c, -R * w * w * s]))

    def max_acceleration(self):
        return self.radius * self.rate ** 2

    def describe(self):
        return {"kind": "circle", "radius": self.radius, "period": self.period, "rate": self.rate,
                "centre": [-self.radius, 0.0], "acceleration": self.max_acceleration(),
                "formula": "chi(t) = (r cos(w t) - r, r sin(w t))"}


class SplineReference:
    """chi from a CSV (time, x, y): cubic spline, zero end velocities (READINGS S.3)."""

    def __init__(self, path):
        self.path = Path(path)
        self.name = self.path.stem
        try:
            text = self.path.read_text(encoding="utf-8")
        except OSError as exc:
            raise InputError(self.path, "-", f"cannot read trajectory file ({exc.strerror})") from None
        rows = [r for r in csv.reader(io.StringIO(text)) if r and any(c.strip() for c in r)]
        if not rows:
            raise InputError(self.path, "-", "empty trajectory file (expected a header time,x,y and rows)")
        header = [c.strip().lower() for c in rows[0]]
        if header[:3] != ["time", "x", "y"]:
            raise InputError(self.path, "line 1", f"header must be time,x,y, got {','.join(rows[0])}")
        data = []
        for n, r in enumerate(rows[1:], 2):
            if len(r) < 3:
                raise InputError(self.path, f"line {n}", "expected three values time,x,y")
            try:
                vals = [float(v) for v in r[:3]]
            except ValueError:
                raise InputError(self.path, f"line {n}", f"not a number in {','.join(r)}") from None
            if not all(math.isfinite(v) for v in vals):
                raise InputError(self.path, f"line {n}", "values must be finite")
            data.append(vals)
        if len(data) < 2:
            raise InputError(self.path, "-", "need at least two points")
        data = np.array(data)
        if np.any(np.diff(data[:, 0]) <= 0):
            n = int(np.argmax(np.diff(data[:, 0]) <= 0)) + 3
            raise InputError(self.path, f"line {n}", "times must be strictly increasing")
        self.t0, self.t1 = float(data[0, 0]), float(data[-1, 0])
        self.points = data
        from scipy.interpolate import CubicSpline   # here, not at import: every CLI call imports this module
        self.spline = CubicSpline(data[:, 0] - self.t0, data[:, 1:], bc_type="clamped", axis=0)
        self.d1, self.d2 = self.spline.derivative(1), self.spline.derivative(2)

    @property
    def duration(self):
        return self.t1 - self.t0

    def __call__(self, t):
        if t >= self.duration:
            return self.spline(self.duration), np.zeros(2), np.zeros(2)
        t = max(t, 0.0)
        return self.spline(t), self.d1(t), self.d2(t)

    def max_acceleration(self):
        # chi'' is piecewise linear: its norm is largest at a knot
        knots = self.spline.x
        return float(np.max(np.linalg.norm(self.d2(knots), axis=1)))

    def describe(self):
        return {"kind": "file", "file": self.path.name, "points": int(len(self.points)),
                "duration": self.duration, "spline": "cubic, clamped (zero end velocities)",
                "acceleration": self.max_acceleration()}


def make_reference(task, circle_period=CIRCLE_PERIOD):
    if task == "point":
        return PointReference()
    if task == "circle":
        if not circle_period > 0:
            raise InputError("--circle-period", "-", "must be positive")
        return CircleReference(period=circle_period)
    return SplineReference(task)


def disk_radius_U(A, b):
    """rho_U: largest disk {(F_x, F_y, 0) : |F| <= rho} inside U = {A F <= b}."""
    A, b = np.asarray(A, float), np.asarray(b, float)
    n = np.linalg.norm(A[:, :2], axis=1)
    keep = n > 1e-12
    if np.any(b[~keep] < 0):
        return 0.0
    return float(np.min(b[keep] / n[keep]))
