"""Robot description: mass, inertia and a planar thruster layout (eq. 3.3-3.4).

A thruster is a position p (m, body frame about the centre of mass), a unit
direction u and a maximum force f_max (N); it adds the column (u_x, u_y, p x u)
to the allocation matrix D (READINGS G1).
"""

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from design.errors import InputError
from design.validate import Reader, load_yaml

UNIT_TOL = 1e-9


@dataclass(frozen=True)
class Thruster:
    name: str
    position: tuple
    direction: tuple
    f_max: float


@dataclass(frozen=True)
class Robot:
    name: str
    mass: float
    inertia: float
    thrusters: tuple
    source: str          # file name (no directory: artifacts carry no absolute paths)
    sha256: str          # of the file bytes

    @property
    def n(self):
        return len(self.thrusters)

    @property
    def names(self):
        return [t.name for t in self.thrusters]

    @property
    def D(self):
        """Allocation matrix, eq. (3.3): F = D F_ij, one column (u_x, u_y, p x u) per thruster."""
        return allocation_matrix(self.thrusters)

    @property
    def f_max(self):
        return np.array([t.f_max for t in self.thrusters])

    def index(self, name):
        return self.names.index(name)


def allocation_matrix(thrusters):
    cols = []
    for t in thrusters:
        (px, py), (ux, uy) = t.position, t.direction
        cols.append((ux, uy, px * uy - py * ux))
    return np.array(cols, dtype=float).T.reshape(3, len(thrusters))


def load_robot(path):
    path = Path(path)
    data, raw = load_yaml(path)
    r = Reader(path, data)
    r.check_keys(("name", "mass", "inertia", "thrusters"), ("normalise_directions", "description"))
    name = r.string("name")
    mass = r.number("mass", positive=True)
    inertia = r.number("inertia", positive=True)
    normalise = r.flag("normalise_directions", False)
    items = data["thrusters"]
    if not isinstance(items, list) or not items:
        r.fail("thrusters", "must be a non-empty list")
    thrusters, seen = [], set()
    for i, item in enumerate(items):
        t = Reader(path, item, f"thrusters[{i}]")
        t.check_keys(("name", "position", "direction", "f_max"))
        tname = t.string("name")
        if tname in seen:
            t.fail("name", f"duplicate thruster name {tname!r}")
        seen.add(tname)
        pos = t.vector("position", 2)
        direction = t.vector("direction", 2)
        norm = float(np.hypot(*direction))
        if norm == 0.0:
            t.fail("direction", "is the zero vector")
        if abs(norm - 1.0) > UNIT_TOL:
            if not normalise:
                t.fail("direction", f"is not a unit vector (norm {norm!r}); set normalise_directions: true to normalise")
            direction = direction / norm
        f_max = t.number("f_max", positive=True)
        thrusters.append(Thruster(tname, tuple(map(float, pos)), tuple(map(float, direction)), f_max))
    robot = Robot(name, mass, inertia, tuple(thrusters), path.name, hashlib.sha256(raw).hexdigest())
    if np.linalg.matrix_rank(robot.D * robot.f_max, tol=1e-9) < 3:
        raise InputError(path, "thrusters", "allocation matrix D is rank-deficient: the robot is not fully actuated")
    return robot
