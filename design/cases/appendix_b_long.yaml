# Thesis Appendix B / Chapter 6 with a longer eMPC horizon (issue 6): the smallest N_hat for which
# kappa2's NMPC (5.12), horizon N = 20, is feasible from Sec. 6.2's start c = (5, 5, 0.1, 0, 0, 0)
# (e5 = -omega0 there) under the adopted M.U reading. Found by `python -m design.kappa2_long
# design/cases/appendix_b.yaml`: bisection over N_hat with X_t,1(N_hat) from the backward recursion
# and the NMPC's phase-1 problem (IPOPT), every feasible verdict verified by an Euler rollout:
# N_hat = 88 infeasible (terminal excess sigma = 0.0117), 89 feasible (READINGS K2.10).
# With N_hat = 89 no quadratic terminal cost satisfies the decrease (5.58) on X_t,1 (READINGS K2.7):
# kappa2.json then carries the certified bound-only P_bar and the exact scaled eMPC value cost.
name: appendix_b_long
robot: ../robots/kth_freeflyer.yaml
faults:
  F31: 1.75
  F41: 1.75
tuning:
  radius: 0.5                 # m; omega0 follows from the virtual fault (eq. 4.6)
  delta: 0.1                  # s, controller sampling time
  interpretation: adopted     # M.U input sets (READINGS M1); thesis_literal for M^-1.U
  kappa_fb:                   # weights of the LQR that gives k1, k2, k3 of (5.3)
    Q: [1, 1, 1, 1, 1]
    R: [10, 10, 10]
  kappa1:
    horizon: 20
    Q_e: [5, 5, 0.2, 0.2, 100]
    Q_u: [1, 1, 1]
    Q_lin: [1, 1, 1, 1, 1]    # "linear controller" weights for K and P (Sec. 5.2.1)
    R_lin: [10, 10, 10]
  kappa2:
    horizon: 20
    Q_e: [1, 1, 1, 1, 1]
    Q_u: [0.1, 0.1, 0.1]
    k_w: 0.1
    empc:
      horizon: 89             # Appendix B / Sec. 6.1: 50 (X_t,1 reaches 1.50 m at rest; 89: 2.71 m)
      Q: [1, 1, 1, 1]
      R: [10, 10]
      state_box: [5.0, 5.0, 1.5, 1.5]
      polygon_sides: 4
  simulation:
    delta_env: 0.01           # s
    noise_position: 0.25      # m per second, uniform, scaled by delta_env
    noise_orientation: 0.25   # rad per second
