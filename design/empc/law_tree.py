"""Law-only point location (issue 14 item 1): an exact binary tree over the facet planes of the
eMPC partition whose leaves are labels, not regions.

Labels. The first input's affine laws u0 = F x + g of the critical regions are grouped (laws.py):
regions whose (F, g) agree to LAW_TOL (relative to the data scale, far above solver rounding and far
below the published membership tolerance) share one law (appendix_b: 13 429 regions, ~1 700 laws;
11 738 regions have F = 0, saturated at +-u_max); a label is a law. One more label, OUTSIDE, covers the complement of the feasible set inside the root box.

Exactness. The root cell is the box B (the feasible set's bounding box, widened by BOX_MARGIN; a
state outside B is "outside" before the walk). B is tiled exactly by the regions and the convex
pieces of B minus the feasible set (B ∩ {a_i x >= b_i} ∩ {a_j x <= b_j, j < i} over the feasible
set's facets i), each with its label. A node splits its cell on one facet plane of its pieces;
pieces crossing the plane are clipped into both children; a cell becomes a leaf when all its pieces
carry one label, so every point of a leaf's cell has that label, up to states within ``eps`` of a
facet, which may be sent across it: there the neighbouring law agrees to eps times its slope (u0
is continuous in x, Sec. 2.4), and the outside/inside answer is ambiguous only within eps of the
feasible set's boundary (READINGS "Issue 14 (law tables)").

Reproducibility (issue 14 item 5): planes are canonical unit rows grouped to PLANE_TOL
(design/empc/clusters.py) and numbered in the order of their groups, so plane numbering and every
tie break (by plane index) do not depend on rounding noise of the partition; vertex signs are decided with eps = 1e-10 scale, five
orders above BLAS noise. Split choice: the candidate minimising (max(#labels left, #labels right),
#labels left + right, max(#pieces left, #pieces right), plane index), with labels renumbered per
cell so the count is a sparse product, never a dense (labels x candidates) matrix.
"""
from __future__ import annotations

import numpy as np
from scipy import sparse

from design.empc.clusters import group
from design.empc.pieces import canonical, clip_points, clip_polygon, region_vertices
from design.errors import DesignError

CHUNK = 128           # candidate planes scored per numpy block
MAX_CANDIDATES = 384  # at large nodes an evenly spaced subset (in canonical order) is scored
PLANE_TOL = 1e-11     # copies of one plane: coefficients (d relative to scale) agree to this (< eps 1e-10)
STORE_DIGITS = 12     # stored plane coefficients rounded to this (d relative to scale)
BOX_MARGIN = 0.05     # root box = feasible bounding box widened by this fraction (each side)
OUTSIDE = -1          # label value meaning "outside the feasible set"
GRID_CELLS = 512      # StartGrid: cells per axis over the first two coordinates of the box
GRID_MARGIN = 1e-9    # StartGrid: a cell takes a branch when its corners clear the plane by this x scale
GRID_PAD = 1e-6       # StartGrid: cells widened by this fraction of their width (a state's cell index rounds)


def _box(lo, hi):
    """Root box: [lo, hi] widened by BOX_MARGIN and rounded outward to a grid of 1/100 of the
    extent's decade (not on rounding noise of the vertices)."""
    ext = float(np.max(hi - lo))
    grid = 10.0 ** (np.floor(np.log10(ext)) - 2)
    lo = np.floor((lo - BOX_MARGIN * (hi - lo)) / grid) * grid
    hi = np.ceil((hi + BOX_MARGIN * (hi - lo)) / grid) * grid
    return lo + 0.0, hi + 0.0


def _outside_pieces(hull_A, hull_b, lo, hi, scale):
    """Convex pieces tiling box [lo, hi] minus the feasible set {hull_A x <= hull_b}:
    [(rows of hull_A bounding the piece, vertices)]."""
    n = len(lo)
    box_A = np.vstack([np.eye(n), -np.eye(n)])
    box_b = np.concatenate([hi, -lo])
    out = []
    for i in range(len(hull_b)):
        A = np.vstack([box_A, -hull_A[i:i + 1], hull_A[:i]])
        b = np.concatenate([box_b, -hull_b[i:i + 1], hull_b[:i]])
        try:
            V = region_vertices(A, b, scale)
        except DesignError:          # empty or flat piece
            continue
        out.append((list(range(i + 1)), V))
    return out


class _Planes:
    """Canonical, deduplicated planes; indices in canonical order once frozen. Copies of one plane
    (the shared facet of neighbouring regions, computed from different active sets) are grouped
    to PLANE_TOL (design/empc/clusters.py, not rounded keys: no grid line to flip on noise); a
    plane is its first copy, numbered in the order of its group's smallest copy."""

    def __init__(self, scale):
        self.scale, self.ad, self.side = scale, [], []

    def add(self, A, b):
        """Row ids of the rows of {A x <= b}; records on which side of its plane each lies."""
        first = len(self.ad)
        for a_row, b_row in zip(np.asarray(A, float), np.asarray(b, float)):
            a, d = canonical(a_row, b_row)
            self.ad.append(np.append(a, d))
            self.side.append(1 if np.dot(a, a_row) > 0 else -1)
        return list(range(first, len(self.ad)))

    def boundary(self, V, eps):
        """The feasible set (the convex union of the regions) as {A x <= b} and the plane indices
        of its rows: the canonical planes with regions on one side only that no region vertex (V)
        violates by more than eps; each is a supporting line of the union, and every facet of the
        union lies on one (stored values, canonical order: reproducible)."""
        rows = []
        for j, sides in enumerate(self.sides):
            if len(sides) == 1:
                sg = next(iter(sides))
                if np.max(sg * (V @ self.H[j] - self.d[j])) <= eps:
                    rows.append((j, sg))
        return (np.array([sg * self.H[j] for j, sg in rows]), np.array([sg * self.d[j] for j, sg in rows]),
                [j for j, _ in rows])

    def freeze(self):
        AD = np.array(self.ad)
        s = self.scale
        self.index, first = group(np.column_stack([AD[:, :-1], AD[:, -1] / s]), PLANE_TOL)
        self.sides = [set() for _ in first]
        for j, sg in zip(self.index.tolist(), self.side):
            self.sides[j].add(sg)
        rep = AD[first]
        self.H = np.round(rep[:, :-1], STORE_DIGITS) + 0.0
        self.d = np.round(rep[:, -1] / s, STORE_DIGITS) * s + 0.0


def build_law_tree(regions, labels, scale):
    """Tree over ``regions`` = [(A, b)] with ``labels`` = [int >= 0] (one per region).

    Returns {"planes_h", "planes_d" (all candidate planes, canonical order), "node_plane",
    "node_left", "node_right" (child >= 0 node, < 0 leaf label -child - 1 with OUTSIDE as
    label n_labels), "root", "depth", "eps", "box_lo", "box_hi"}; only planes used by nodes are
    kept, renumbered in canonical order."""
    n = np.asarray(regions[0][0]).shape[1]
    eps = 1e-10 * scale
    planes = _Planes(scale)
    keys, verts = [], []
    for A, b in regions:
        keys.append(planes.add(A, b))
        verts.append(region_vertices(A, b, scale))
    allv = np.vstack(verts)
    lo, hi = _box(allv.min(axis=0), allv.max(axis=0))
    planes.freeze()
    hull_A, hull_b, hull_planes = planes.boundary(allv, eps)
    piece_planes = [np.array(sorted({planes.index[k] for k in ks}), dtype=np.int64) for ks in keys]
    pieces_lab = list(labels)
    for rows, V in _outside_pieces(hull_A, hull_b, lo, hi, scale):
        piece_planes.append(np.array(sorted({hull_planes[i] for i in rows}), dtype=np.int64))
        verts.append(V)
        pieces_lab.append(OUTSIDE)
    lab = np.array(pieces_lab)
    n_labels = int(max(labels)) + 1
    leaf_code = np.where(lab == OUTSIDE, n_labels, lab)
    tree = _grow([(p, verts[p]) for p in range(len(verts))], leaf_code, piece_planes, planes, eps,
                 clip_polygon if n == 2 else clip_points)
    return _compact(tree, planes, eps, lo, hi, n_labels)


def _grow(root_pieces, code, piece_planes, planes, eps, clip):
    """Explicit-stack pre-order growth; returns (nodes [(plane, left, right)], root, depth)."""
    nodes, result, max_depth = [], {}, 0
    stack = [(root_pieces, None, None, 0)]
    while stack:
        pieces, parent, side, depth = stack.pop()
        max_depth = max(max_depth, depth)
        codes = np.unique(code[[p for p, _ in pieces]]) if pieces else np.array([code.max()])
        if len(codes) == 1:           # (no piece: a sliver thinner than eps clipped away, "outside")
            ref = -int(codes[0]) - 1
        else:
            j, left_mask, right_mask = _best_split(pieces, code, piece_planes, planes, eps)
            ref = len(nodes)
            nodes.append([j, None, None])
            left, right = [], []
            for (p, V), lm, rm in zip(pieces, left_mask, right_mask):
                if lm and rm:
                    Vl, Vr = clip(V, planes.H[j], planes.d[j], eps), clip(V, -planes.H[j], -planes.d[j], eps)
                    if Vl is not None:
                        left.append((p, Vl))
                    if Vr is not None:
                        right.append((p, Vr))
                elif lm:
                    left.append((p, V))
                elif rm:
                    right.append((p, V))
            stack.append((right, ref, 2, depth + 1))
            stack.append((left, ref, 1, depth + 1))
        if parent is None:
            result["root"] = ref
        else:
            nodes[parent][side] = ref
    return nodes, result["root"], max_depth


def _best_split(pieces, code, piece_planes, planes, eps):
    """(plane, left mask, right mask) of the best split of a cell (module docstring)."""
    cand = np.unique(np.concatenate([piece_planes[p] for p, _ in pieces]))
    if len(cand) > MAX_CANDIDATES:
        cand = cand[np.unique(np.linspace(0, len(cand) - 1, MAX_CANDIDATES).round().astype(int))]
    VT = np.vstack([V for _, V in pieces]).T
    starts = np.cumsum([0] + [len(V) for _, V in pieces[:-1]])
    _, local = np.unique(code[[p for p, _ in pieces]], return_inverse=True)   # labels renumbered per cell
    onehot = sparse.csr_matrix((np.ones(len(local)), (local, np.arange(len(local)))),
                               shape=(int(local.max()) + 1, len(local)))
    best = None
    for k in range(0, len(cand), CHUNK):
        c = cand[k:k + CHUNK]
        S = planes.H[c] @ VT - planes.d[c][:, None]
        lmask = np.logical_or.reduceat(S < -eps, starts, axis=1)   # (candidates, pieces): touches left
        rmask = np.logical_or.reduceat(S > eps, starts, axis=1)
        nl, nr = lmask.sum(axis=1), rmask.sum(axis=1)
        valid = (nl < len(pieces)) & (nr < len(pieces))             # both children lose a piece
        if not valid.any():
            continue
        ll = np.asarray((onehot @ lmask.T.astype(np.float64)) > 0).sum(axis=0)
        lr = np.asarray((onehot @ rmask.T.astype(np.float64)) > 0).sum(axis=0)
        order = np.lexsort((c, np.maximum(nl, nr), ll + lr, np.maximum(ll, lr)))
        i = next(i for i in order if valid[i])
        key = (int(max(ll[i], lr[i])), int(ll[i] + lr[i]), int(max(nl[i], nr[i])), int(c[i]))
        if best is None or key < best[0]:
            best = (key, int(c[i]), lmask[i].copy(), rmask[i].copy())
    if best is None:
        raise DesignError("law tree: no facet plane separates the pieces of a cell with several "
                          f"labels ({len(pieces)} pieces); the partition is not a tiling")
    return best[1], best[2], best[3]


def _compact(tree, planes, eps, lo, hi, n_labels):
    nodes, root, depth = tree
    used = sorted({j for j, _, _ in nodes})
    new = {j: i for i, j in enumerate(used)}
    return {"planes_h": planes.H[used].reshape(len(used), -1), "planes_d": planes.d[used],
            "node_plane": [new[j] for j, _, _ in nodes], "node_left": [lf for _, lf, _ in nodes],
            "node_right": [r for _, _, r in nodes], "root": root, "depth": depth, "eps": eps,
            "box_lo": lo, "box_hi": hi, "n_labels": n_labels + 1, "outside_label": n_labels,
            "candidate_planes": len(planes.d)}


def _arrays(tree, a):
    """The tree's node and plane arrays for the walk at scale a (planes h.x <= a d)."""
    return (np.asarray(tree["node_plane"], dtype=np.int64), np.asarray(tree["node_left"], dtype=np.int64),
            np.asarray(tree["node_right"], dtype=np.int64), np.asarray(tree["planes_h"], float),
            a * np.asarray(tree["planes_d"], float))


def _inbox(tree, X, a):
    """lo <= x <= hi in every coordinate (a [lo, hi]; column by column: short rows reduce slowly)."""
    lo, hi = a * np.asarray(tree["box_lo"], float), a * np.asarray(tree["box_hi"], float)
    inside = (X[:, 0] >= lo[0]) & (X[:, 0] <= hi[0])
    for c in range(1, X.shape[1]):
        inside &= (X[:, c] >= lo[c]) & (X[:, c] <= hi[c])
    return inside


def _descend(arrays, X, ref, depth):
    """Walk the states X from the nodes ``ref`` (>= 0: a node, < 0: already a leaf) to their leaves,
    the C's arithmetic: s = -(a d), s += h_j x_j in order; s <= 0 goes left. Only the states still
    walking are carried from level to level. Returns ref with every entry a leaf (< 0)."""
    plane, left, right, H, d = arrays
    ref = np.array(ref, dtype=np.int64)
    idx = np.flatnonzero(ref >= 0)
    r, cols = ref[idx], [X[idx, c] for c in range(X.shape[1])]
    for _ in range(depth):
        if not idx.size:
            break
        j = plane[r]
        s = -d[j]
        for c, xc in enumerate(cols):
            s = s + H[j, c] * xc
        r = np.where(s <= 0.0, left[r], right[r])
        leaf = r < 0
        if leaf.any():
            ref[idx[leaf]] = r[leaf]
            go = ~leaf
            idx, r, cols = idx[go], r[go], [xc[go] for xc in cols]
    return ref


def walk(tree, X, scale_a=1.0):
    """Python reference of the C walk (templates/runtime/fsmpc_empc.c) for states X (k x n): the
    label of each state (tree["outside_label"] outside the box or in an outside leaf). Arithmetic
    as the C: s = -(a d), s += h_j x_j in order; s <= 0 goes left. ``scale_a`` = a walks the tree
    of the normalized table for the scaled problem u = a k(x/a): planes h.x <= a d, box a [lo, hi]
    (READINGS S13.1; a = 1: the tree as stored)."""
    X = np.atleast_2d(np.asarray(X, float))
    a = float(scale_a)
    out = np.full(len(X), tree["outside_label"], dtype=np.int64)
    inbox = _inbox(tree, X, a)
    ref = _descend(_arrays(tree, a), X[inbox], np.full(int(inbox.sum()), tree["root"]), tree["depth"])
    out[inbox] = -ref - 1
    return out


class StartGrid:
    """walk(tree, ., a) with a head start, the same labels (design-time speed: the closed-loop paths
    of kappa2's certificate walk ~10^7 states). A uniform grid of ``cells`` x ``cells`` over the
    first two coordinates of the box a [lo, hi] (the others over their whole range) stores per cell
    the node at which the walks of its states part: from the root, a cell follows a node's branch
    while all its corners (the cell widened by GRID_PAD of its width) lie on one side of the plane by
    more than GRID_MARGIN x scale. The cell is convex and s is affine, so every state of the cell
    takes that branch exactly, and the walk's rounding (~1e-16 scale) is far below the margin: the
    walk from the cell's node gives walk()'s label, bit for bit (tests/test_law_tree_grid.py)."""

    def __init__(self, tree, scale_a=1.0, cells=GRID_CELLS):
        self.tree, self.a, self.cells = tree, float(scale_a), int(cells)
        self.arrays = _arrays(tree, self.a)
        lo, hi = self.a * np.asarray(tree["box_lo"], float), self.a * np.asarray(tree["box_hi"], float)
        self.lo, self.width = lo, (hi - lo)[:2] / self.cells
        n = len(lo)
        margin = GRID_MARGIN * max(1.0, float(np.abs(self.arrays[4]).max(initial=0.0)), float(np.abs(lo).max()),
                                   float(np.abs(hi).max()))
        bits = (np.arange(2 ** n)[:, None] >> np.arange(n)[None]) & 1            # corner k: bit c = upper in c
        i = np.arange(self.cells ** 2)
        cl = np.tile(lo, (len(i), 1))
        ch = np.tile(hi, (len(i), 1))
        for c, k in ((0, i // self.cells), (1, i % self.cells)):
            pad = GRID_PAD * self.width[c]
            cl[:, c], ch[:, c] = lo[c] + k * self.width[c] - pad, lo[c] + (k + 1) * self.width[c] + pad
        corners = np.where(bits[None] == 1, ch[:, None, :], cl[:, None, :])    # (cells^2, 2^n, n)
        self.start = self._parting_nodes(corners, margin)

    def _parting_nodes(self, corners, margin):
        plane, left, right, H, d = self.arrays
        ref = np.full(len(corners), self.tree["root"], dtype=np.int64)
        idx = np.flatnonzero(ref >= 0)
        for _ in range(self.tree["depth"]):
            if not idx.size:
                break
            j = plane[ref[idx]]
            s = np.einsum("pkc,pc->pk", corners[idx], H[j]) - d[j][:, None]
            go_left, go_right = s.max(axis=1) < -margin, s.min(axis=1) > margin
            ref[idx[go_left]] = left[ref[idx[go_left]]]
            ref[idx[go_right]] = right[ref[idx[go_right]]]
            idx = idx[(go_left | go_right) & (ref[idx] >= 0)]
        return ref

    def __call__(self, X):
        """walk(tree, X, scale_a) of the module, from each state's cell node."""
        X = np.atleast_2d(np.asarray(X, float))
        out = np.full(len(X), self.tree["outside_label"], dtype=np.int64)
        inbox = _inbox(self.tree, X, self.a)
        Xi = X[inbox]
        k = np.clip(np.floor((Xi[:, :2] - self.lo[:2]) / self.width).astype(np.int64), 0, self.cells - 1)
        ref = _descend(self.arrays, Xi, self.start[k[:, 0] * self.cells + k[:, 1]], self.tree["depth"])
        out[inbox] = -ref - 1
        return out
