"""Steps 3-4 of stage "kappa1" (design/kappa1/stage.py): the terminal ellipsoid {e'Pe <= beta}
of Sec. 5.2.2. c1 (the input ball in M.U, READINGS K1.4), c3 = max_alpha ||K~(alpha)|| (5.32,
READINGS K1.5), C~ (5.34, READINGS K1.6) and beta from the S-procedure SDP (5.36), checked
against its closed form (READINGS K1.7, K1.10).
"""
import cvxpy as cp
import numpy as np
from scipy.optimize import minimize_scalar

from design.errors import DesignError
from design.terminal import certificate as cert

SDP_TOL = 1e-7          # relative feasibility residual of the SDP solution
SDP_AGREE = 1e-6        # relative agreement of SDP and closed-form beta
ALPHA_GRID = 3600       # grid for c3 (0.1 degree)
E55 = np.diag([0.0, 0.0, 0.0, 0.0, 1.0])


def sym(X):
    """The symmetric part of X."""
    return 0.5 * (X + X.T)


# --------------------------------------------------------------------- 3. c1, c2, c3
def input_ball_radius(A_U, b_U, M):
    """Radius of the largest ball centred at 0 in M.U = {u : A M^-1 u <= b}
    (READINGS K1.4): min_i b_i / ||(A M^-1)_i||. 0 must be interior to U."""
    A_U, b_U = np.asarray(A_U, float), np.asarray(b_U, float)
    if b_U.min() <= 0:
        raise DesignError(f"kappa1: 0 is not in the interior of U (min b = {b_U.min()!r})")
    rows = A_U @ np.linalg.inv(M)
    return float(np.min(b_U / np.linalg.norm(rows, axis=1)))


def k_tilde(alpha, K, omega0, radius):
    """K~(alpha) of (5.32): K~ e = 2 w0 r e5 (-sin a, cos a, 0)' - K e. alpha may be an
    array (returns (n, 3, 5))."""
    a = np.atleast_1d(np.asarray(alpha, float))
    v = np.stack([-np.sin(a), np.cos(a), np.zeros_like(a)], axis=1)          # (n, 3)
    Kt = 2.0 * omega0 * radius * v[:, :, None] * np.eye(5)[4][None, None, :] - K[None]
    return Kt if np.ndim(alpha) else Kt[0]


FLAT = 1e-12       # c3_bound: relative spread below which ||K~(alpha)|| counts as constant


def c3_bound(K, omega0, radius, n_grid=ALPHA_GRID):
    """c3 = max over alpha of ||K~(alpha)||_2 (READINGS K1.5): dense grid, then bounded
    scalar refinement around the best grid points. Returns (c3, alpha*, spread) with
    spread = max - min of the norm over the grid (0 up to rounding when K treats x and y
    alike, but this is not assumed; then alpha* is the grid's first point, issue 14 item 5)."""
    grid = cert.alpha_grid(n_grid)
    norms = np.linalg.norm(k_tilde(grid, K, omega0, radius), ord=2, axis=(1, 2))
    h = cert.TAU / n_grid
    best_a, best = float(grid[int(np.argmax(norms))]), float(norms.max())
    for i in np.argsort(-norms, kind="stable")[:8]:
        res = minimize_scalar(lambda a: -np.linalg.norm(k_tilde(a, K, omega0, radius), 2),
                              bounds=(grid[i] - h, grid[i] + h), method="bounded",
                              options={"xatol": 1e-12})
        if -res.fun > best:
            best, best_a = float(-res.fun), float(np.mod(res.x, cert.TAU))
    spread = float(norms.max() - norms.min())
    if spread <= FLAT * best:      # the norm does not depend on alpha: alpha* is rounding noise
        best_a = float(grid[0])    # (it moved by 0.34 rad with the BLAS kernel), so publish grid[0]
    return best, best_a, spread


def c_tilde(c1, c2, c3):
    """C~ = c3^2 I + 2 c1 c2 E55 (READINGS K1.6): e'C~e <= c1^2 implies
    c2 e5^2 + c3 ||e|| <= c1 (so the compensating input lies in the ball)."""
    return c3**2 * np.eye(5) + 2.0 * c1 * c2 * E55


# ------------------------------------------------------------------------- 4. beta
def beta_closed_form(P, C, c1):
    """max beta with e'Ce <= c1^2 on {e'Pe <= beta}: c1^2 / lambda_max(C P^-1)."""
    L = np.linalg.cholesky(P)
    Li = np.linalg.inv(L)
    return float(c1**2 / np.linalg.eigvalsh(sym(Li @ C @ Li.T)).max())


def beta_sdp(P, C, c1):
    """S-procedure SDP (5.36) with cvxpy + Clarabel: max beta s.t.
    [[P, 0], [0, -beta]] - lambda [[C, 0], [0, -c1^2]] >= 0, lambda > 0.
    Returns (beta, lambda, relative residual).

    Solved scaled (READINGS K1.10): with p = ||P||, c = ||C||, lambda = mu p / c and
    beta = t p c1^2 / c the LMI is [[P/p - mu C/c, 0], [0, mu - t]] >= 0 (its blocks scaled
    separately, which keeps a block-diagonal matrix semidefinite), every entry O(1); unscaled, a
    small c1 (beta ~ 1e-4 beside ||P|| ~ 1e2) left beta at the solver's absolute tolerance."""
    n = P.shape[0]
    p, c = float(np.linalg.norm(P, 2)), float(np.linalg.norm(C, 2))
    mu, t = cp.Variable(nonneg=True), cp.Variable()
    Z = np.zeros((n, 1))
    lmi = cp.bmat([[sym(P / p) - mu * sym(C / c), Z], [Z.T, cp.reshape(mu - t, (1, 1), order="C")]])
    prob = cp.Problem(cp.Maximize(t), [lmi >> 0])
    prob.solve(solver=cp.CLARABEL)
    if prob.status != cp.OPTIMAL:
        raise DesignError(f"kappa1: S-procedure SDP (5.36): solver status {prob.status}")
    b, l = float(t.value) * p * c1**2 / c, float(mu.value) * p / c
    if not l > 0:
        raise DesignError(f"kappa1: S-procedure SDP (5.36): lambda = {l!r} is not > 0")
    res = max(0.0, -float(np.linalg.eigvalsh(sym(P - l * C)).min()) / float(np.linalg.norm(P, 2)),
              -(l * c1**2 - b) / max(abs(b), 1e-300))
    if not res <= SDP_TOL:
        raise DesignError(f"kappa1: S-procedure SDP (5.36): residual {res!r} above {SDP_TOL}")
    return b, l, res
