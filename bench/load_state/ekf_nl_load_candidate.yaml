# Measured candidate, NOT a preset (issue 15.3; docs/CONTINUOUS_DESIGN.md, "Load as an explicit
# state"): ekf_nl_shift with the load torque Q_l as a third estimated parameter, the best
# setting of bench/load_state_sweep.py on calibration seeds (Q2 [0.16, 2.5e-5, 25], decays
# [0.005, 0.01, 0.005], P0(Q_l) 1 N.m^2, no load compensation).
/**/estimator:
  ros__parameters:
    preset: ekf_nl_load_candidate
    model: soft
    estimate: [f_a, f_s, Q_l]
    Q1: [1.0e-06, 1.0e-06, 100.0, 100.0, 1.0e-06, 1.0e-06]
    Q2: [0.16, 2.5e-05, 25.0]
    R: [0.09, 4.2e-06]
    P0: [1.0e-06, 1.0e-06, 0.01, 0.01, 1.0e-08, 1.0e-08, 0.01, 1.0e-06, 1.0]
    theta_decay: [0.005, 0.01, 0.005]
    sample_time: 0.01
    integrator: rk4
    substeps: 20
    q_discretization: euler
    input_noise_std: 1.0
    load_compensation: 0.0
    plant.limit_width: 0.5
    backend: auto
