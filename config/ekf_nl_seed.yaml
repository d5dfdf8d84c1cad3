# EKF-NL with the seed's tuning, exactly (Walker & Huang 1994, p. 483-484), small signals.
# Soft nonlinear model (6 states [n_f, i2, n_m, n_l, s0, s_l]) + theta = [f_a, f_s].
/**/estimator:
  ros__parameters:
    preset: ekf_nl_seed
    model: soft
    estimate: [f_a, f_s]
    # Q1 = diag(0.4^2, 0.2^2, 0.4^2, 0.5^2, 0.005^2, 0.005^2)/dt  (intensity)
    Q1: [16.0, 4.0, 16.0, 25.0, 0.0025, 0.0025]
    # Q2 = diag(0.4^2, 0.005^2) per sample (1 sigma/step = 0.2 x largest fault)
    Q2: [0.16, 2.5e-5]
    # R for y = [n_m, s_m/alpha]
    R: [0.16, 2.5e-5]
    P0: 1.0
    theta_decay: [0.02, 0.01]
    sample_time: 0.01
    integrator: rk4
    substeps: 20
    q_discretization: euler
    input_noise_std: 0.0
