# EKF-L with the seed's tuning, exactly (Walker & Huang 1994, p. 483-484), small signals.
# Linear model (3 states [i2, n_m, s0]) + theta = [f_a, f_s].
/**/estimator:
  ros__parameters:
    preset: ekf_l_seed
    model: linear
    estimate: [f_a, f_s]
    # Q1 = diag(0.2^2, 0.4^2, 0.005^2)/dt  (intensity)
    Q1: [4.0, 16.0, 0.0025]
    Q2: [0.16, 2.5e-5]
    R: [0.16, 2.5e-5]
    P0: 1.0
    theta_decay: [0.02, 0.01]
    sample_time: 0.01
    integrator: rk4
    substeps: 4
    q_discretization: euler
    input_noise_std: 0.0
