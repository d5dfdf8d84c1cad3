# EKF-NL for continuous operation (issue 15; docs/CONTINUOUS_DESIGN.md): the tuned ekf_nl
# (soft nonlinear model, 6 states + theta = [f_a, f_s]; its derivation is in ekf_nl.yaml)
# with one change: no decay on f_a (theta_decay [0, 0.01] instead of the seed's [0.02, 0.01]).
#  - The seed's decay pulls f_a towards 0 along the direction the data cannot see (the
#    f_a / integrator-i2 split, ACTUATOR.md): during a load f_a decays while i2 absorbs the
#    load, and the removal then lifts f_a far above its pre-load level - a current-fault
#    look-alike. Without it the settled step of f_a at a load's onset and at its removal are
#    equal to ~10 % (measured, docs/CONTINUOUS_DESIGN.md), which the `ledger` rule of
#    detector_ekf_nl_shift.yaml uses.
#  - f_s keeps its decay: the position sensor is decided on the level of f_s (rule `level`),
#    which the decay keeps bounded.
/**/estimator:
  ros__parameters:
    preset: ekf_nl_shift
    model: soft
    estimate: [f_a, f_s]
    Q1: [1.0e-6, 1.0e-6, 100.0, 100.0, 1.0e-6, 1.0e-6]
    Q2: [0.16, 2.5e-5]
    R: [0.09, 4.2e-6]
    P0: [1.0e-6, 1.0e-6, 1.0e-2, 1.0e-2, 1.0e-8, 1.0e-8, 1.0e-2, 1.0e-6]
    theta_decay: [0.0, 0.01]
    sample_time: 0.01
    integrator: rk4
    substeps: 20
    q_discretization: euler
    input_noise_std: 1.0
    load_compensation: 0.3
    plant:
      limit_width: 0.5
    backend: auto
