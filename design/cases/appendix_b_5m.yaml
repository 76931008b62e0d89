# Thesis Appendix B / Chapter 6 with the eMPC horizon for Sec. 6.1's "kappa2 terminal set stretches over
# 5 m" under the adopted M.U reading (issue 11): the smallest N_hat with e1_reach >= 4.9 m, found by
# `pipeline.py horizon design/cases/appendix_b_5m.yaml --reach 4.9` (doubling, then bisection on
# the exact backward-recursion sets X_t,1(N_hat); e1_reach is monotone in N_hat): N_hat = 138 gives
# 4.8654 m, 139 gives 4.9172 m (READINGS K2.12). The thesis_literal reading gets 5 m from M^-1.U
# instead (appendix_b_literal).
name: appendix_b_5m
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
      horizon: 139            # e1_reach >= 4.9 m (138: 4.865 m); Appendix B: 50, appendix_b_long: 89
      Q: [1, 1, 1, 1]
      R: [10, 10]
      state_box: [5.0, 5.0, 1.5, 1.5]
      polygon_sides: 4
  simulation:
    delta_env: 0.01           # s
    noise_position: 0.25      # m per second, uniform, scaled by delta_env
    noise_orientation: 0.25   # rad per second
