"""kappa_fb: the feedback-linearising controller of Sec. 5.1.

Gain choice (documented): k1, k2, k3 of (5.3) are the continuous-time LQR gains of
the feedback-linearised system (5.1) with the case's weights (Appendix B:
diag(1,1,1,1,1), diag(10,10,10)). For diagonal weights equal on x and y the LQR
gain has exactly the structure (5.3); other weights are rejected. The law (5.2) is
saturated by truncation (Def. 10): F -> gamma F with the largest gamma in (0, 1]
keeping F in U (a scaling along the ray, which preserves the signs of u).
"""

from dataclasses import dataclass

import numpy as np
from scipy.linalg import solve_continuous_are

from design.errors import DesignError
from design.orbit.orbit_model import A_FL, B_FL, f_e5, rot3


@dataclass(frozen=True)
class FeedbackGains:
    k1: float
    k2: float
    k3: float

    @property
    def K(self):
        """K of eq. (5.3)."""
        k1, k2, k3 = self.k1, self.k2, self.k3
        return np.array([[k1, 0, k2, 0, 0], [0, k1, 0, k2, 0], [0, 0, 0, 0, k3]], dtype=float)


def lqr_gains(Q, R):
    """Continuous LQR of (5.1); checked to have the structure (5.3)."""
    P = solve_continuous_are(A_FL, B_FL, Q, R)
    K = np.linalg.solve(R, B_FL.T @ P)
    gains = FeedbackGains(float(K[0, 0]), float(K[0, 2]), float(K[2, 4]))
    if np.abs(K - gains.K).max() > 1e-9 * np.abs(K).max() or abs(K[1, 1] - K[0, 0]) > 1e-9 or \
            min(gains.k1, gains.k2, gains.k3) <= 0:
        raise DesignError("tuning.kappa_fb: the LQR gain does not have the structure (5.3); "
                          "use diagonal weights, equal for x and y")
    return gains


def truncate(F, U):
    """Saturation through truncation (Def. 10) against U = {A F <= b} (0 in int U)."""
    F = np.asarray(F, float)
    AF = U.A @ F
    pos = AF > 0
    gamma = min(1.0, float(np.min(U.b[pos] / AF[pos]))) if pos.any() else 1.0
    return gamma * F, gamma


def kappa_fb(e, gains, omega0, radius, M, U, chi_ddot=(0.0, 0.0)):
    """Law (5.2) then truncation. e = (e1..e5, alpha). Returns (F, u, gamma) with
    F in the local frame (excluding F_virt) and u = R M F."""
    e = np.asarray(e, float)
    alpha = e[5]
    f = f_e5(e[4], omega0, radius)
    u = np.array([-np.sin(alpha) * f + chi_ddot[0], np.cos(alpha) * f + chi_ddot[1], 0.0]) - gains.K @ e[:5]
    F = np.linalg.solve(M, rot3(alpha).T @ u)            # eq. (4.19): F = M^-1 R^-1 u
    F_sat, gamma = truncate(F, U)
    return F_sat, gamma * u, gamma
