"""Symmetry group of a thruster layout and congruence of fault scenarios
(Def. 7, Prop. 1, Table 3.1; READINGS G2).

A group element is a planar isometry Q about the centre of mass (rotation or
reflection) such that L = blkdiag(Q, det Q) maps the multiset of D's columns onto
itself, preserving each column's f_max. It is stored with the thruster permutation
it induces: ``perm[i] = j`` means thruster i is mapped onto thruster j. The group
is computed from the geometry: any element maps thruster 0's direction onto some
thruster's direction, so the 2n rotations/reflections doing that are the only
candidates. Identical thrusters (equal column and f_max) are interchangeable, so
their transpositions (with Q = I) are added and the group is closed.
"""

import warnings
from dataclasses import dataclass
from itertools import combinations

import numpy as np

MATCH_TOL = 1e-9
LOOSE_TOL = 1e-3       # what rounding positions to millimetres (or directions to 3 digits) breaks
MAX_ENUM_THRUSTERS = 20


@dataclass(frozen=True)
class GroupElement:
    Q: tuple          # 2x2 orthogonal matrix, row-major
    perm: tuple       # thruster i -> thruster perm[i]

    @property
    def det(self):
        return round(self.Q[0][0] * self.Q[1][1] - self.Q[0][1] * self.Q[1][0])

    @property
    def angle(self):
        """Rotation angle (rotations) or twice the mirror-line angle (reflections), in degrees."""
        return float(np.degrees(np.arctan2(self.Q[1][0], self.Q[0][0])) % 360.0)

    def describe(self):
        kind = "rotation" if self.det > 0 else "reflection"
        what = f"{self.angle:.6g} deg" if self.det > 0 else f"mirror line at {self.angle / 2:.6g} deg"
        return f"{kind} {what}"

    def to_json(self):
        return {"Q": [list(r) for r in self.Q], "det": self.det, "perm": list(self.perm),
                "description": self.describe()}


def _columns(robot, match_tol=MATCH_TOL):
    cols = np.vstack([robot.D, robot.f_max[None, :]]).T  # rows (u_x, u_y, tau, f_max)
    scale = max(1.0, float(np.abs(cols).max()))
    return cols, match_tol * scale


def _match(cols, image, tol):
    """Permutation taking each column to an equal column of ``image`` (None if none)."""
    perm, used = [], np.zeros(len(cols), bool)
    for row in image:
        hits = np.flatnonzero(~used & (np.abs(cols - row).max(axis=1) <= tol))
        if hits.size == 0:
            return None
        used[hits[0]] = True
        perm.append(int(hits[0]))
    return tuple(perm)


def _candidates(cols):
    u0 = np.arctan2(cols[0, 1], cols[0, 0])
    for j in range(len(cols)):
        uj = np.arctan2(cols[j, 1], cols[j, 0])
        t = uj - u0
        yield np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])
        phi = u0 + uj   # reflection across the line at angle (u0 + uj)/2
        yield np.array([[np.cos(phi), np.sin(phi)], [np.sin(phi), -np.cos(phi)]])


def _snap(Q):
    """Clean round-off (exact 0, +-1, +-1/2 ... stay exact) so that JSON is stable."""
    Q = np.where(np.abs(Q) < 1e-15, 0.0, Q)
    return tuple(tuple(float(v) for v in row) for row in Q)


def symmetry_group(robot, match_tol=MATCH_TOL):
    """All (Q, perm) mapping the layout onto itself (to ``match_tol``, relative); identity first,
    then a stable order."""
    cols, tol = _columns(robot, match_tol)
    elements = {}
    for Q in _candidates(cols):
        L = np.eye(4)
        L[:2, :2] = Q
        L[2, 2] = np.linalg.det(Q)
        perm = _match(cols, cols @ L.T, tol)
        if perm is not None and perm not in elements:
            elements[perm] = GroupElement(_snap(Q), perm)
    generators = list(elements.values())
    for i, j in combinations(range(len(cols)), 2):
        if np.abs(cols[i] - cols[j]).max() <= tol:          # identical thrusters
            swap = list(range(len(cols)))
            swap[i], swap[j] = j, i
            generators.append(GroupElement(_snap(np.eye(2)), tuple(swap)))
    group = _closure(generators)
    return sorted(group, key=lambda g: (g.perm != tuple(range(len(cols))), -g.det, round(g.angle, 9), g.perm))


def _compose(a, b):
    """a after b."""
    Q = np.array(a.Q) @ np.array(b.Q)
    return GroupElement(_snap(Q), tuple(a.perm[b.perm[i]] for i in range(len(b.perm))))


def _closure(generators):
    found = {g.perm: g for g in generators}
    frontier = list(found.values())
    while frontier:
        new = []
        for a in frontier:
            for b in generators:
                c = _compose(a, b)
                if c.perm not in found:
                    found[c.perm] = c
                    new.append(c)
        frontier = new
    return list(found.values())


def image_masks(perm, masks):
    """Bitmask images (bit i = thruster i) of all ``masks`` under a permutation."""
    out = np.zeros_like(masks)
    for i, j in enumerate(perm):
        out |= ((masks >> i) & 1) << j
    return out


@dataclass(frozen=True)
class Congruence:
    """Congruence classes of failed-thruster subsets (bitmask, bit i = thruster i).
    ``canonical[m]`` is the representative of subset m (the smallest bitmask of its
    orbit) and ``element[m]`` the index of a group element taking m onto it."""
    group: tuple
    canonical: np.ndarray
    element: np.ndarray

    def classes(self):
        reps, counts = np.unique(self.canonical, return_counts=True)
        return reps, counts


def congruence_classes(robot, group=None):
    if robot.n > MAX_ENUM_THRUSTERS:
        raise ValueError(f"{robot.n} thrusters: exhaustive enumeration is limited to {MAX_ENUM_THRUSTERS}")
    group = tuple(group or symmetry_group(robot))
    masks = np.arange(1 << robot.n, dtype=np.int64)
    images = np.stack([image_masks(g.perm, masks) for g in group])
    element = images.argmin(axis=0)
    canonical = images[element, masks]
    return Congruence(group, canonical, element)


def cycle_lengths(perm):
    seen, out = set(), []
    for start in range(len(perm)):
        if start in seen:
            continue
        length, i = 0, start
        while i not in seen:
            seen.add(i)
            i = perm[i]
            length += 1
        out.append(length)
    return out


def burnside_counts(group, n):
    """Orbits of k-subsets for k = 0..n by Burnside's lemma with the cycle index:
    |fixed k-subsets of g| = [x^k] prod over cycles of (1 + x^len)."""
    total = np.zeros(n + 1, dtype=object)
    for g in group:
        poly = np.zeros(n + 1, dtype=object)
        poly[0] = 1
        for length in cycle_lengths(g.perm):
            shifted = np.zeros(n + 1, dtype=object)
            shifted[length:] = poly[: n + 1 - length]
            poly = poly + shifted
        total = total + poly
    counts = [int(c) // len(group) for c in total]
    assert all(int(c) % len(group) == 0 for c in total)
    return counts


def map_scenario(robot, group, element, forces):
    """Image of a scenario {thruster index: stuck force} under a group element."""
    g = group[element]
    return {g.perm[i]: f for i, f in forces.items()}


def canonical_scenario(robot, congruence, forces):
    """Canonical representative of a scenario (failed set and stuck forces, Def. 5):
    the canonical failed set, and among the group elements taking the failed set
    onto it, the one giving the lexicographically smallest force vector.
    Returns (forces on the canonical set, group element index)."""
    mask = sum(1 << i for i in forces)
    target = int(congruence.canonical[mask])
    best = None
    for k, g in enumerate(congruence.group):
        if int(image_masks(g.perm, np.array([mask]))[0]) != target:
            continue
        image = map_scenario(robot, congruence.group, k, forces)
        key = tuple(image[i] for i in sorted(image))
        if best is None or key < best[0]:
            best = (key, image, k)
    return best[1], best[2]


def warn_loose_symmetry(robot):
    """Warn (stderr, not an error) when the layout has more symmetries to within LOOSE_TOL than to
    within MATCH_TOL, the tolerance used: rounded coordinates or directions silently drop them."""
    exact, loose = len(symmetry_group(robot)), len(symmetry_group(robot, LOOSE_TOL))
    if loose > exact:
        warnings.warn(f"{robot.source}: the layout maps onto itself under {loose} congruences to within "
                      f"{LOOSE_TOL:g} (relative) but under only {exact} to within {MATCH_TOL:g}, the tolerance "
                      f"used: rounded coordinates or directions drop symmetries (fewer congruence classes are "
                      f"merged); write them exactly if the robot is symmetric", stacklevel=2)
    return exact, loose
