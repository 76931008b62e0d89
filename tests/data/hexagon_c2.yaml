# Test case (not shipped): hexagon_tangential.yaml with H0 = H2 = f_max (C2, no opposing pairs).
name: hexagon_c2
robot: hexagon_tangential.yaml
faults:
  H0: 0.5
  H2: 0.5
tuning:
  radius: 0.5                 # m; omega0 follows from the virtual fault (eq. 4.6)
  delta: 0.1                  # s, controller sampling time
  interpretation: adopted     # M.U input sets (READINGS §6); thesis_literal for M^-1.U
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
      horizon: 50
      Q: [1, 1, 1, 1]
      R: [10, 10]
      state_box: [5.0, 5.0, 1.5, 1.5]
      polygon_sides: 4
  simulation:
    delta_env: 0.01           # s
    noise_position: 0.25      # m per second, uniform, scaled by delta_env
    noise_orientation: 0.25   # rad per second
