# Rotor estimator preset (ROTOR.md rotor, docs/ROTOR.md): augmented EKF on the Guyan-reduced
# model (22 translational DOFs -> 44 states [q; q_dot]) + theta = [theta_c, theta_s], the
# unbalance *change* [kg m] from the commissioned baseline theta_known = m*e*[cos phi, sin phi],
# + [kb_n2, kb_n10], the relative stiffness change of the bearings at nodes 2 and 10
# (k = k0 (1 + kb) on y and z; -0.7 = a 70 % drop), bounded to [-0.9, 2].
# Measurements: /rotor/displacements [n3_y, n3_z, n9_y, n9_z] at 2 kHz (bags/rotor_*).
# Input u = Omega^2 [cos(Omega t), sin(Omega t)] from /rotor/shaft (angle, speed).
# Propagation: the model's exact discretisation (model.discretize, cached per dt).
# Propagation with kb: the exact discretisation tabulated per bearing every 0.02 in kb and
#     interpolated (models.rotor.BearingDiscretization).
# Q1: eq. 23 white-noise acceleration, intensity s_a = 1e-9 m^2/s^3 on the 22 accelerations
#     (Van Loan). It was 1e-4 before the bearing parameters: that much state noise absorbs
#     the 0.05-0.1 um a bearing drop changes at the probes, and kb stays unobservable.
# R: eq. 24 with sigma_z = 100 nm probes (the design noise level; the bearing detector is
#     calibrated on fault-free runs with 100 nm noise). For 1 um probes set R: 1.0e-12 and
#     re-calibrate (docs/ROTOR.md: the bearing drop is then not detectable within 0.5 s).
# Q2: theta: (1e-3 m*e)^2 per 1e-4 s of data, i.e. 1.24e-13 per 5e-4 s sample;
#     kb: 1e-5 per sample (random walk, 0.14 per sqrt(s)).
/**/estimator:    # applies in every namespace (a bare "estimator:" only in the root)
  ros__parameters:
    preset: rotor
    model: rotor
    estimate: [theta_c, theta_s, kb_n2, kb_n10]
    plant:
      reduction: guyan
      measured: [n3_y, n3_z, n9_y, n9_z]
      rpm: 1000.0
      theta_known: [1.575e-4, 0.0]
      bearing_params: [2, 10]
    Q1: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
         1.0e-9, 1.0e-9, 1.0e-9, 1.0e-9, 1.0e-9, 1.0e-9, 1.0e-9, 1.0e-9, 1.0e-9, 1.0e-9, 1.0e-9, 1.0e-9, 1.0e-9, 1.0e-9, 1.0e-9, 1.0e-9, 1.0e-9, 1.0e-9, 1.0e-9, 1.0e-9, 1.0e-9, 1.0e-9]
    Q2: [1.24e-13, 1.24e-13, 1.0e-5, 1.0e-5]
    R: 1.0e-14
    # P0: (10 um)^2 on q, (1 mm/s)^2 on q_dot, (2e-4 kg m)^2 on theta, 0.3^2 on kb
    P0: [1.0e-10, 1.0e-10, 1.0e-10, 1.0e-10, 1.0e-10, 1.0e-10, 1.0e-10, 1.0e-10, 1.0e-10, 1.0e-10, 1.0e-10,
         1.0e-10, 1.0e-10, 1.0e-10, 1.0e-10, 1.0e-10, 1.0e-10, 1.0e-10, 1.0e-10, 1.0e-10, 1.0e-10, 1.0e-10,
         1.0e-6, 1.0e-6, 1.0e-6, 1.0e-6, 1.0e-6, 1.0e-6, 1.0e-6, 1.0e-6, 1.0e-6, 1.0e-6, 1.0e-6,
         1.0e-6, 1.0e-6, 1.0e-6, 1.0e-6, 1.0e-6, 1.0e-6, 1.0e-6, 1.0e-6, 1.0e-6, 1.0e-6, 1.0e-6,
         4.0e-8, 4.0e-8, 0.09, 0.09]
    x0: 0.0
    theta0: [0.0, 0.0, 0.0, 0.0]
    theta_decay: [0.0, 0.0, 0.0, 0.0]
    theta_min: [-1.0, -1.0, -0.9, -0.9]
    theta_max: [1.0, 1.0, 2.0, 2.0]
    sample_time: 0.0005
    q_discretization: van_loan
    backend: auto        # compiled rotor backend (numba, estimation/backends/rotor_numba.py) when installed; equal to numpy to 1e-9
