"""Design case file: a robot, a fault scenario and the tuning of Appendix B.

Keys kept stable for other tools: ``name``, ``robot`` (path relative to the case
file, or absolute), ``faults`` (thruster name -> stuck force, N), ``tuning``.
Tuning names (all weights: a list of diagonal entries or a full matrix):

  radius            micro-orbit radius r (m), eq. (4.6)
  delta             controller sampling time (s)
  interpretation    adopted | thesis_literal (READINGS M1: M.U vs the printed M^-1.U)
  kappa_fb:         Q (5), R (3)              LQR weights giving the gains of (5.3)
  kappa1:           horizon, Q_e (5), Q_u (3), Q_lin (5), R_lin (3)
  kappa2:           horizon, Q_e (5), Q_u (3), k_w,
                    empc: {horizon, Q (4), R (2), state_box (4), polygon_sides}
  simulation:       delta_env, noise_position, noise_orientation
  precision         double | float: the C scalar type of the generated code
"""

import hashlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from design.scenarios.robot import load_robot
from design.validate import Reader, load_yaml

DEFAULT_TUNING = {
    "delta": 0.1,
    "interpretation": "adopted",
}


@dataclass(frozen=True)
class Tuning:
    radius: float
    delta: float
    interpretation: str
    kfb_Q: np.ndarray
    kfb_R: np.ndarray
    k1_horizon: int
    k1_Q_e: np.ndarray
    k1_Q_u: np.ndarray
    k1_Q_lin: np.ndarray
    k1_R_lin: np.ndarray
    k2_horizon: int
    k2_Q_e: np.ndarray
    k2_Q_u: np.ndarray
    k_w: float
    empc_horizon: int
    empc_Q: np.ndarray
    empc_R: np.ndarray
    empc_state_box: np.ndarray
    polygon_sides: int
    delta_env: float
    noise_position: float
    noise_orientation: float
    precision: str


@dataclass(frozen=True)
class Case:
    name: str
    robot: object
    faults: dict              # thruster index -> stuck force (N)
    tuning: Tuning
    source: str               # case file name
    inputs_sha256: str        # sha256 over case file bytes and robot file bytes
    robot_path: Path = field(compare=False)
    path: Path = field(compare=False)

    @property
    def failed_names(self):
        return {self.robot.thrusters[i].name: f for i, f in sorted(self.faults.items())}


def inputs_hash(*raw):
    h = hashlib.sha256()
    for blob in raw:
        h.update(len(blob).to_bytes(8, "little"))
        h.update(blob)
    return h.hexdigest()


def _tuning(r):
    r.check_keys(("radius", "kappa_fb", "kappa1", "kappa2"), ("delta", "interpretation", "simulation", "precision"))
    fb, k1, k2 = r.sub("kappa_fb"), r.sub("kappa1"), r.sub("kappa2")
    fb.check_keys(("Q", "R"))
    k1.check_keys(("horizon", "Q_e", "Q_u", "Q_lin", "R_lin"))
    k2.check_keys(("horizon", "Q_e", "Q_u", "k_w", "empc"))
    em = k2.sub("empc")
    em.check_keys(("horizon", "Q", "R", "state_box"), ("polygon_sides",))
    sim = r.sub("simulation")
    sim.check_keys((), ("delta_env", "noise_position", "noise_orientation"))
    delta = r.number("delta", DEFAULT_TUNING["delta"], positive=True)
    delta_env = sim.number("delta_env", 0.01, positive=True)
    if abs(delta / delta_env - round(delta / delta_env)) > 1e-9:
        sim.fail("delta_env", f"must divide tuning.delta = {delta!r}")
    k_w = k2.number("k_w", positive=True)
    if not k_w < 1.0:
        k2.fail("k_w", f"must lie in (0, 1) (Sec. 5.3.2), got {k_w!r}")
    return Tuning(
        radius=r.number("radius", positive=True),
        delta=delta,
        interpretation=r.choice("interpretation", ("adopted", "thesis_literal"), DEFAULT_TUNING["interpretation"]),
        kfb_Q=fb.weight("Q", 5), kfb_R=fb.weight("R", 3),
        k1_horizon=k1.integer("horizon", lo=1, hi=500),
        k1_Q_e=k1.weight("Q_e", 5), k1_Q_u=k1.weight("Q_u", 3),
        k1_Q_lin=k1.weight("Q_lin", 5), k1_R_lin=k1.weight("R_lin", 3),
        k2_horizon=k2.integer("horizon", lo=1, hi=500),
        k2_Q_e=k2.weight("Q_e", 5), k2_Q_u=k2.weight("Q_u", 3), k_w=k_w,
        empc_horizon=em.integer("horizon", lo=1, hi=1000),
        empc_Q=em.weight("Q", 4), empc_R=em.weight("R", 2),
        empc_state_box=em.vector("state_box", 4, positive=True),
        polygon_sides=em.integer("polygon_sides", 4, lo=3, hi=64),
        delta_env=delta_env,
        noise_position=sim.number("noise_position", 0.0, nonneg=True),
        noise_orientation=sim.number("noise_orientation", 0.0, nonneg=True),
        precision=r.choice("precision", ("double", "float"), "double"),
    )


def load_case(path):
    path = Path(path)
    data, raw = load_yaml(path)
    r = Reader(path, data)
    r.check_keys(("name", "robot", "faults", "tuning"), ("description",))
    name = r.string("name")
    if not name.replace("_", "").isalnum() or not name[0].isalpha() or not name.isascii():
        r.fail("name", f"must be an identifier (letters, digits, _; used in C symbols), got {name!r}")
    robot_path = Path(r.string("robot"))
    if not robot_path.is_absolute():
        robot_path = path.parent / robot_path
    if not robot_path.exists():
        r.fail("robot", f"robot file {robot_path} does not exist")
    robot = load_robot(robot_path)
    faults_in = data["faults"]
    if faults_in is None:
        faults_in = {}
    if not isinstance(faults_in, dict):
        r.fail("faults", "must be a mapping thruster name -> stuck force (N)")
    faults = {}
    fr = r.sub("faults")
    for tname in faults_in:
        if tname not in robot.names:
            fr.fail(str(tname), f"unknown thruster (robot {robot.name} has {', '.join(robot.names)})")
        i = robot.index(tname)
        faults[i] = fr.number(tname, lo=0.0, hi=robot.thrusters[i].f_max)
    tuning = _tuning(r.sub("tuning"))
    raw_robot = robot_path.read_bytes()
    return Case(name, robot, dict(sorted(faults.items())), tuning, path.name,
                inputs_hash(raw, raw_robot), robot_path, path)
