# EKF-NL for continuous operation (issue 15; docs/CONTINUOUS_DESIGN.md): the tuned ekf_nl
# (soft nonlinear model, 6 states + theta = [f_a, f_s]; its derivation is in ekf_nl.yaml)
# with one change: weaker parameter decay (theta_decay [0.002, 0] instead of the seed's
# [0.02, 0.01]).
#  - f_a: the seed's decay pulls f_a towards 0 along the direction the data cannot see (the
#    f_a / integrator-i2 split, ACTUATOR.md): during a load f_a decays while i2 absorbs the
#    load, and the removal then lifts f_a far above its pre-load level - a current-fault
#    look-alike. Without any decay the split random-walks by amperes over minutes, and the
#    load compensation then places the embedded current limit wrongly; 0.002 per sample (a
#    5 s time constant) keeps that wander smaller and a load of seconds mostly in f_a
#    (bench/step_ledger_probe.py --levels).
#  - f_s: the same mechanism on the position. s0 has no process noise, so a held offset
#    is only explained by f_s; the 1 %/step decay pulls f_s down during the hold and the
#    filter moves s0/s_l to keep s0 + f_s on the measurement (12 mrad in 0.9 s of a 107 mrad
#    offset). At the removal f_s then undershoots by that amount (the sensor false alarms
#    of the first shift preset), and an offset held for seconds fades out of f_s (measured:
#    35-49 % of a 5 s / 30 s hold alarmed, against 99.6 % without the decay). Without it,
#    sigma(f_s) grows like sqrt(t) (the common shift of s0, s_l against f_s is not
#    observable: the model has no absolute position reference); that direction does not
#    enter the gain, and the detector decides on changes of f_s (rule `offset`), not on
#    |f_s|/sigma.
/**/estimator:
  ros__parameters:
    preset: ekf_nl_shift
    model: soft
    estimate: [f_a, f_s]
    Q1: [1.0e-6, 1.0e-6, 100.0, 100.0, 1.0e-6, 1.0e-6]
    Q2: [0.16, 2.5e-5]
    R: [0.09, 4.2e-6]
    P0: [1.0e-6, 1.0e-6, 1.0e-2, 1.0e-2, 1.0e-8, 1.0e-8, 1.0e-2, 1.0e-6]
    theta_decay: [0.002, 0.0]
    sample_time: 0.01
    integrator: rk4
    substeps: 20
    q_discretization: euler
    input_noise_std: 1.0
    load_compensation: 0.3
    plant:
      limit_width: 0.5
    backend: auto
