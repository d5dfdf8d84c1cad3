# EKF-L tuned for this benchmark: linear model (3 states [i2, n_m, s0]) + theta = [f_a, f_s].
# Same derivation as ekf_nl.yaml: R from the true noise, the held speed-demand noise through
# the exact ZOH input map, Q1 for the rigid-gear/no-friction model error on n_m, small P0.
/**/estimator:
  ros__parameters:
    preset: ekf_l
    model: linear
    estimate: [f_a, f_s]
    Q1: [1.0e-6, 400.0, 1.0e-6]
    Q2: [0.16, 2.5e-5]
    R: [0.09, 4.2e-6]
    P0: [1.0e-6, 1.0e-2, 1.0e-8, 1.0e-2, 1.0e-6]
    theta_decay: [0.02, 0.01]
    sample_time: 0.01
    integrator: rk4
    substeps: 4
    q_discretization: euler
    input_noise_std: 1.0
    backend: auto        # compiled step (numba) when installed; identical to numpy to 1e-9
