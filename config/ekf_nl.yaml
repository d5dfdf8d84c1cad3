# EKF-NL tuned for this benchmark: soft nonlinear model (6 states [n_f, i2, n_m, n_l, s0, s_l])
# + theta = [f_a, f_s].  Derivation (README, "Tuning"):
#  - R from the true sensor noise: sigma_n = 0.3 rad/s, sigma_s/alpha = 0.002/0.978 rad.
#  - The speed-demand noise v_d (sigma 1 rad/s, held over each sample) enters through the
#    exact zero-order-hold input map Gamma: input_noise_std = 1.0 (instead of a guessed Q1 on n_f).
#  - Q1 only for what the soft model gets wrong against the complex plant: motor torque
#    (Coulomb/stiction differences ~0.025 N.m / Jm -> 100 (rad/s)^2/s on n_m) and load
#    torque (stiction, backlash, unknown load -> 100 on n_l); the integrator i2, the filter n_f
#    and the kinematic positions are exact (1e-6). n_m: 100, not 400 (a 0.05 N.m stiction
#    bound): with the anti-windup model both calibrate without false alarms, and 100 gives
#    the position-sensor threshold C = 2.3 instead of 3.7 (README, "Tuning", measured).
#  - P0: the plant starts at rest with known states (small), f_a prior sigma 0.1 A, f_s 1 mrad.
#  - Q2 keeps the seed's pseudonoise rule (1 sigma/step = 0.2 x fault size); decay as the seed.
#  - Load compensation (README, "Tuning"): the load the filter carries in f_a (as -f_a > 0)
#    moves its current limit and anti-windup to where the plant's are (rate 0.3 per sample,
#    dropping at once), and the limit is a clip with rounded corners (half width 0.5 A: a
#    drive's limiter) instead of imax*tanh(i/imax).
/**/estimator:
  ros__parameters:
    preset: ekf_nl
    model: soft
    estimate: [f_a, f_s]
    Q1: [1.0e-6, 1.0e-6, 100.0, 100.0, 1.0e-6, 1.0e-6]
    Q2: [0.16, 2.5e-5]
    R: [0.09, 4.2e-6]
    P0: [1.0e-6, 1.0e-6, 1.0e-2, 1.0e-2, 1.0e-8, 1.0e-8, 1.0e-2, 1.0e-6]
    theta_decay: [0.02, 0.01]
    sample_time: 0.01
    integrator: rk4
    substeps: 20
    q_discretization: euler
    input_noise_std: 1.0
    load_compensation: 0.3
    plant:
      limit_width: 0.5
    backend: auto        # compiled step (numba) when installed; identical to numpy to 1e-9
