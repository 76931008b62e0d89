"""Kernel-independent accuracy of the mpQP algebra (issue 14 item 5, READINGS R14.5).

The explicit law of a large active set is ill-conditioned to compute: at N = 50, |S| = 50 (every
input pinned by state / terminal rows) M_SS = G_S H^-1 G_S' has condition ~3e9, the multipliers
reach 1e8 while U stays O(100), and U = -H^-1 (C x + G_S' mu) cancels eight digits; the law
computed in double by LAPACK / BLAS is then accurate to ~1e-7 only and moves with the BLAS kernel
(OPENBLAS_CORETYPE) by 1e-5. The DARE solution P of LAPACK differs between kernels by 1e-13.

Remedy: everything the partition is computed from is made accurate in np.longdouble, whose numpy
arithmetic (matmul included) runs in numpy's own loops, not in BLAS, hence gives the same bits on
every kernel and thread count:
- ``dare``: Newton (Hewer) iteration of the DARE from LAPACK's solution, residuals in longdouble;
- ``inverse``: Newton-Schulz iteration of a double inverse in longdouble;
- ``refine_kkt``: iterative refinement of the KKT solution of an active set (2.21)-(2.22),
  residuals of the full (uncondensed-in-mu) system in longdouble, corrections by the double
  factorisation of the caller; stopped when the correction is below longdouble resolution.
Corrections are computed with BLAS / LAPACK in double (fast); they only decide how fast the
iteration converges, not its limit, so the limit (rounded to double) is the same on every kernel.
"""
from __future__ import annotations

import numpy as np
from scipy.linalg import solve_discrete_are, solve_discrete_lyapunov

LD = np.longdouble
EPS = float(np.finfo(float).eps)
CONVERGED = 2.0 ** -60   # relative size of a correction below which an iteration has converged
QUADRATIC = 2.0 ** -30   # refine_kkt: a correction this small leaves an error ~ its square (below)
STAGNATION = 0.125     # a correction larger than this x the previous one: the iteration has stagnated
MAX_STEPS = 12


def ld(a):
    """``a`` as a longdouble array (exact: every double is a longdouble)."""
    return np.asarray(a, dtype=LD)


def rounded(a):
    """A longdouble array rounded to double (+0.0: no negative zeros)."""
    return np.asarray(a, dtype=LD).astype(float) + 0.0


def _relative(d, X):
    return float(np.max(np.abs(d), initial=0.0) / max(float(np.max(np.abs(X), initial=0.0)), 1e-300))


def _small(d, X):
    return _relative(d, X) <= CONVERGED


def inverse(A):
    """A^-1 of a symmetric positive definite A in longdouble: Cholesky factorisation and
    triangular solves in numpy's own loops (no LAPACK), so the same bits on every kernel."""
    A = ld(A)
    n = A.shape[0]
    L = np.zeros_like(A)
    for j in range(n):
        v = A[j:, j] - np.dot(L[j:, :j], L[j, :j])
        if not v[0] > 0:
            raise ArithmeticError("refine.inverse: the matrix is not positive definite")
        L[j:, j] = v / np.sqrt(v[0])
    Z = np.zeros_like(A)                   # Z = L^-1 (forward substitution, column by column)
    eye = np.eye(n, dtype=LD)
    for i in range(n):
        Z[i] = (eye[i] - np.dot(L[i, :i], Z[:i])) / L[i, i]
    return np.dot(Z.T, Z)


def dare(A, B, Q, R):
    """DARE solution P (A'PA - P + Q - A'PB (R + B'PB)^-1 B'PA = 0) and the LQR gain
    K = (R + B'PB)^-1 B'PA, both in longdouble. Start: LAPACK's solution; Newton step:
    the Stein equation Acl' dP Acl - dP + Res(P) = 0 (Acl = A - BK), solved in double."""
    A, B, Q, R = (ld(np.atleast_2d(np.asarray(M, float))) for M in (A, B, Q, R))
    P = ld(solve_discrete_are(A.astype(float), B.astype(float), Q.astype(float), R.astype(float)))
    P = (P + P.T) / 2
    for _ in range(MAX_STEPS):
        K = inverse(R + B.T @ P @ B) @ (B.T @ P @ A)
        res = A.T @ P @ A - P + Q - (A.T @ P @ B) @ K
        res = (res + res.T) / 2
        Acl = (A - B @ K).astype(float)
        dP = ld(solve_discrete_lyapunov(Acl.T, res.astype(float)))
        P = P + (dP + dP.T) / 2
        if _small(dP, P):
            return P, inverse(R + B.T @ P @ B) @ (B.T @ P @ A)
    raise ArithmeticError("refine.dare: Newton iteration of the Riccati equation did not converge")


class _Dense:
    """A dense longdouble G_S as refine_kkt's operator."""

    def __init__(self, G_S):
        self.G, self.G_T = G_S, np.ascontiguousarray(G_S.T)

    def dot(self, X):
        return np.dot(self.G, X)

    def tdot(self, Y):
        return np.dot(self.G_T, Y)


def refine_kkt(H, G_S, C_z, rhs, X_U, X_mu, correct, H_d=None):
    """Iterative refinement of the KKT system of an active set S (kkt.py, eq. (2.21)-(2.22)):

        H X_U + G_S' X_mu = -C_z,        G_S X_U = rhs

    (columns: the x-coefficients and the constant of U(x) and mu_S(x)). H, C_z, rhs are
    longdouble data (H_d: H in double, if known); G_S too, or an operator on it with .dot(X) =
    G_S X and .tdot(Y) = G_S' Y (design.mpqp.basis.GRows: unit rows exactly, the others in
    longdouble); X_U, X_mu the double solution; ``correct(r1, r2)`` -> (dU, dmu) solves the
    system with right-hand sides (r1, r2) in double. The double solve has a relative error e (its
    first correction), so each step multiplies the error by ~e: the iteration stops after the
    step whose relative correction is <= QUADRATIC (the error left is ~ its square, below the
    longdouble resolution; one step for a well-conditioned set, two for |S| = 50 at N = 50), or
    that no longer shrinks by STAGNATION (the residual's own rounding: G_S' X_mu cancels mu ~ 1e8
    down to O(1e3), so mu is resolved to ~1e-19 x 1e8 absolute).
    Returns (X_U, X_mu, G_S' X_mu, steps) in longdouble, G_S' X_mu as -(H X_U + C_z) (stationarity:
    free of the cancellation; H X_U of the last step plus H dU in double)."""
    X_U, X_mu = ld(X_U), ld(X_mu)
    if isinstance(G_S, np.ndarray):
        G_S = _Dense(G_S)
    H_d, last = (H.astype(float) if H_d is None else H_d), np.inf
    for step in range(1, MAX_STEPS + 1):
        HX = np.dot(H, X_U)
        r1 = -C_z - HX - G_S.tdot(X_mu)
        r2 = rhs - G_S.dot(X_U)
        dU, dmu = correct(r1.astype(float), r2.astype(float))
        X_U, X_mu = X_U + ld(dU), X_mu + ld(dmu)
        size = max(_relative(dU, X_U), _relative(dmu, X_mu))
        if size <= QUADRATIC or size > STAGNATION * last or step == MAX_STEPS:
            break
        last = size
    return X_U, X_mu, -(C_z + HX + ld(H_d @ dU)), step
