"""The one reader of the orbit stage's ``virtual_fault.json``: a frozen, typed view for the stages
and tools downstream (kappa1, kappa2, the horizon study, the simulation), with its schema and
provenance checked. Nothing downstream looks keys up in the JSON itself."""
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from design.artifacts import check_provenance, read_json
from design.errors import InputError

FILE = "virtual_fault.json"


@dataclass(frozen=True)
class Orbit:
    M: np.ndarray                  # (3, 3) input transformation (eq. 4.15)
    U_A: np.ndarray                # U = {F : U_A F <= U_b}, body frame, N and N m (eq. 4.3)
    U_b: np.ndarray
    U_interior: bool               # U has an interior (no equality rows)
    U_rem_A: np.ndarray            # U_rem (eq. 3.10)
    U_rem_b: np.ndarray
    omega0: float                  # micro-orbit rate (rad/s)
    radius: float                  # micro-orbit radius r (m)
    frame_angle: float             # angle of the local frame (rad)
    frame_rotation: np.ndarray     # (3, 3) local frame -> body frame
    F_fault: np.ndarray            # stuck thrusters' resultant (body frame)
    F_virt: np.ndarray             # virtual fault (body frame)
    F_virt_local: np.ndarray       # virtual fault in the local frame
    delta: float                   # controller sampling time (s)
    mass: float                    # kg
    gains: tuple                   # kappa_fb's (k1, k2, k3) of (5.3)
    interpretation: str            # "adopted" (M.U) or "thesis_literal" (READINGS M1)
    failed: dict                   # the stuck thrusters: name -> stuck force (N)
    provenance: dict


def _array(where, data, *keys, shape=None):
    d = data
    for k in keys:
        if not isinstance(d, dict) or k not in d:
            raise InputError(where, ".".join(keys), "missing (not an orbit stage artifact, or an older schema)")
        d = d[k]
    try:
        a = np.asarray(d, float)
    except (TypeError, ValueError):
        raise InputError(where, ".".join(keys), "not numeric") from None
    if shape is not None and a.shape != shape or not np.all(np.isfinite(a)):
        raise InputError(where, ".".join(keys), f"expected finite numbers of shape {shape}, got {a.shape}")
    return a


def orbit_from_json(data, where=FILE):
    """Orbit from the parsed virtual_fault.json (InputError naming the field if it does not fit)."""
    if not isinstance(data, dict) or data.get("stage") != "orbit":
        raise InputError(where, "stage", "expected the orbit stage's virtual_fault.json")
    U = data.get("sets", {}).get("U", {})
    n = len(U.get("b", []))
    vf = ("virtual_fault",)
    return Orbit(
        M=_array(where, data, "M", shape=(3, 3)),
        U_A=_array(where, data, "sets", "U", "A", shape=(n, 3)), U_b=_array(where, data, "sets", "U", "b", shape=(n,)),
        U_interior=not U.get("E") and int(U.get("dim", 3)) == 3,
        U_rem_A=_array(where, data, "sets", "U_rem", "A"), U_rem_b=_array(where, data, "sets", "U_rem", "b"),
        omega0=float(_array(where, data, *vf, "omega0", shape=())), radius=float(_array(where, data, *vf, "radius", shape=())),
        frame_angle=float(_array(where, data, *vf, "frame_angle", shape=())),
        frame_rotation=_array(where, data, *vf, "frame_rotation", shape=(3, 3)),
        F_fault=_array(where, data, *vf, "F_fault", shape=(3,)), F_virt=_array(where, data, *vf, "F_virt", shape=(3,)),
        F_virt_local=_array(where, data, *vf, "F_virt_local", shape=(3,)),
        delta=float(_array(where, data, "delta", shape=())), mass=float(_array(where, data, "robot", "mass", shape=())),
        gains=tuple(float(_array(where, data, "kappa_fb", k, shape=())) for k in ("k1", "k2", "k3")),
        interpretation=str(data.get("interpretation", "adopted")),
        failed=_failed(where, data),
        provenance=dict(data.get("provenance", {})))


def _failed(where, data):
    failed = data.get("failed")
    if not isinstance(failed, dict) or not all(isinstance(k, str) for k in failed):
        raise InputError(where, "failed", "missing: the stuck thrusters (name -> force)")
    return {k: float(_array(where, data, "failed", k, shape=())) for k in failed}


def read_orbit(folder, case):
    """The case's orbit artifact from ``folder`` (provenance and schema checked against ``case``)."""
    path = Path(folder) / FILE
    if not path.exists():
        raise InputError(case.path, "-", f"needs {Path(folder).name}/{FILE}: run `pipeline.py run {case.source}` first")
    data = read_json(path)
    check_provenance(data, case, path)
    return orbit_from_json(data, path)
