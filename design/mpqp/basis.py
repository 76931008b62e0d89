"""The exact KKT solution of one active set S of the condensed QP (design/mpqp/kkt.py), eq.
(2.21)-(2.22) in kkt.py's scaling: mu_S(x) = -M_SS^-1 (w_S + T_S x), U(x) = -H^-1 (C x + G_S' mu_S(x)).

Solved in double by the Cholesky factor of M_SS (LAPACK dpotrf/dpotrs); where the estimated error
of that solution exceeds REFINE_ABOVE it is refined to double rounding with longdouble residuals
(design/mpqp/refine.py, READINGS R14.5). The products with G_S skip its zeros: most rows of a large
active set are unit rows +-e_c (input bounds, and state rows that read +-u_k), applied exactly
(GRows; READINGS S2 of issue 11 item 2, fourth round).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg.lapack import dpotrf, dpotrs

from design.mpqp import refine

LI_TOL = 1e-9      # Cholesky pivot (relative) below which an active set is not linearly independent
REFINE_ABOVE = 1e-14   # estimated relative error of a basis' double KKT solution above which it is refined


class GRows:
    """The rows G_S of an active set in longdouble as unit rows (+-e_c, applied exactly) and the
    other (dense) rows, for the refinement's products G_S X and G_S' Y at the cost of the dense rows
    only: at N = 50 about 97 % of the rows of a large active set are unit rows (qp.unit_col; the
    columns of an independent S's unit rows are distinct)."""

    def __init__(self, qp, s):
        col = qp.unit_col[s]
        unit = col >= 0
        self.pu, self.pd = unit.nonzero()[0], (~unit).nonzero()[0]
        self.cu = col[self.pu]
        self.sg = qp.G[s[self.pu], self.cu][:, None]
        self.Gd = qp.ld["G"][s[self.pd]]
        self.n_rows, self.n_cols = len(s), qp.G.shape[1]

    def dot(self, X):
        """G_S X."""
        out = np.empty((self.n_rows, X.shape[1]), dtype=X.dtype)
        out[self.pu] = self.sg * X[self.cu]
        if self.pd.size:
            out[self.pd] = np.dot(self.Gd, X)
        return out

    def tdot(self, Y):
        """G_S' Y."""
        out = np.zeros((self.n_cols, Y.shape[1]), dtype=Y.dtype)
        out[self.cu] = self.sg * Y[self.pu]
        if self.pd.size:
            out += np.dot(self.Gd.T, Y[self.pd])
        return out


@dataclass(frozen=True, eq=False)
class BasisLaw:
    """Affine optimiser of active set S: mu_S = Lmu x + lmu (`mu` = [Lmu | lmu]), U = FU x + gU.

    `factor` is the lower Cholesky factor of M_SS (LAPACK dpotrf); the eps-coefficients of mu_S
    (lexicographic perturbation) are -M_SS^-1, obtained from it column by column only when
    needed. The explorer keeps the factor only while a basis is in its cache (`without_factor`
    for the regions it stores: |S|^2 floats per region would dominate the memory at long
    horizons).
    """

    S: tuple
    mu: np.ndarray
    FU: np.ndarray
    gU: np.ndarray
    factor: np.ndarray
    inv_norm: float
    GtL: np.ndarray = None       # G_S' [Lmu | lmu] (region_rows)

    @property
    def Lmu(self):
        return self.mu[:, :-1]

    @property
    def lmu(self):
        return self.mu[:, -1]

    def solve(self, rhs):
        """M_SS^-1 rhs by the Cholesky factor (LAPACK dpotrs)."""
        return factor_solve(self.factor, rhs)

    def eps_coef(self, i):
        """eps-coefficients of mu_S[i] (coordinates S, i.e. ordered by row index)."""
        e = np.zeros(len(self.S))
        e[i] = 1.0
        return -self.solve(e)

    def without_factor(self):
        return BasisLaw(self.S, self.mu, self.FU, self.gU, None, self.inv_norm)


def basis_law(qp, S):
    """Exact KKT solution of active set S (a sorted tuple of QP rows); None if G_S is rank-deficient."""
    S = tuple(S)
    if not S:
        return BasisLaw(S, np.zeros((0, qp.n_params + 1)), -qp.Hinv @ qp.C,
                        np.zeros(qp.H.shape[0]), None, 0.0)
    s = np.array(S)
    Mss = m_block(qp, s, s)
    fac, info = dpotrf(Mss, lower=1, clean=0)
    if info != 0:
        return None
    diag = np.abs(np.diag(fac))
    if diag.min() <= LI_TOL * np.sqrt(np.max(np.diag(Mss))):
        return None
    mu = -dpotrs(fac, qp.Tw[s], lower=1)[0]
    GtL = qp.G[s].T @ mu
    FgU = -qp.Hinv @ (qp.Cz + GtL)
    inv_norm = float(diag.min() ** -2)
    # error bound of the double solution (relative): conditioning of M_SS and the cancellation of
    # G_S' mu in U; refined where it exceeds REFINE_ABOVE (R14.5; about a third of the bases)
    err = refine.EPS * (inv_norm * float(np.max(np.diag(Mss)))
                        + float(np.abs(mu).max()) * qp.ld["Hinv_max"] / max(float(np.abs(FgU).max()), 1e-300))
    if err > REFINE_ABOVE:
        FgU, mu, GtL = _refined_law(qp, s, fac, FgU, mu)
    return BasisLaw(S, mu, FgU[:, :-1], FgU[:, -1], fac, inv_norm, GtL)


def m_block(qp, rows, cols):
    """M[rows][:, cols] gathered from the flat M (only the block is read, not whole rows of M)."""
    return qp.M.ravel().take((rows * qp.M.shape[1])[:, None] + cols)


def basis_factor(qp, S):
    """The Cholesky factor of M_SS of an independent basis S, as basis_law computes it (for the
    ratio test of a basis whose law has left the explorer's cache: no KKT solve, no refinement)."""
    s = np.array(S)
    return dpotrf(m_block(qp, s, s), lower=1, clean=0)[0]


def factor_solve(factor, rhs):
    """M_SS^-1 rhs from the Cholesky factor of M_SS (LAPACK dpotrs)."""
    return dpotrs(factor, rhs, lower=1)[0]


def _refined_law(qp, s, fac, FgU, mu):
    """(FgU, mu, G_S' mu) refined to double rounding (design/mpqp/refine.py): the double solution
    of a large active set is accurate to ~1e-7 only and depends on the BLAS kernel. G_S' mu is
    returned as -(H FgU + [C | 0]) (stationarity), free of the cancellation of mu ~ 1e8."""
    GHi_s, G_s = qp.GHi[s], qp.G[s]

    def correct(r1, r2):                   # H dU + G_S' dmu = r1, G_S dU = r2 (Schur complement)
        dmu = dpotrs(fac, GHi_s @ r1 - r2, lower=1)[0]
        return qp.Hinv @ (r1 - G_s.T @ dmu), dmu
    d = qp.ld
    U, mu, GtL, _ = refine.refine_kkt(d["H"], GRows(qp, s), d["Cz"], d["Ew"][s], FgU, mu, correct,
                                     H_d=qp.H)
    return refine.rounded(U), refine.rounded(mu), refine.rounded(GtL)
