# Rotor estimator preset (ROTOR.md rotor, docs/ROTOR.md): augmented EKF on the Guyan-reduced
# model (22 translational DOFs -> 44 states [q; q_dot]) + theta = [theta_c, theta_s], the
# unbalance *change* [kg m] from the commissioned baseline theta_known = m*e*[cos phi, sin phi].
# Measurements: /rotor/displacements [n3_y, n3_z, n9_y, n9_z] at 2 kHz (bags/rotor_*).
# Input u = Omega^2 [cos(Omega t), sin(Omega t)] from /rotor/shaft (angle, speed).
# Propagation: the model's exact discretisation (model.discretize, cached per dt).
# Q1: eq. 23 white-noise acceleration, intensity s_a = 1e-4 m^2/s^3 on the 22 accelerations
#     (Van Loan, exact for the rotor dynamics); R: eq. 24 with sigma_z = 1 um probes.
# Q2: (1e-3 m*e)^2 per 1e-4 s of data, i.e. 1.24e-13 per 5e-4 s sample.
estimator:
  ros__parameters:
    preset: rotor
    model: rotor
    estimate: [theta_c, theta_s]
    plant:
      reduction: guyan
      measured: [n3_y, n3_z, n9_y, n9_z]
      rpm: 1000.0
      theta_known: [1.575e-4, 0.0]
    Q1: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
         1.0e-4, 1.0e-4, 1.0e-4, 1.0e-4, 1.0e-4, 1.0e-4, 1.0e-4, 1.0e-4, 1.0e-4, 1.0e-4, 1.0e-4, 1.0e-4, 1.0e-4, 1.0e-4, 1.0e-4, 1.0e-4, 1.0e-4, 1.0e-4, 1.0e-4, 1.0e-4, 1.0e-4, 1.0e-4]
    Q2: [1.24e-13, 1.24e-13]
    R: 1.0e-12
    # P0: (10 um)^2 on q, (1 mm/s)^2 on q_dot, (2e-4 kg m)^2 on theta
    P0: [1.0e-10, 1.0e-10, 1.0e-10, 1.0e-10, 1.0e-10, 1.0e-10, 1.0e-10, 1.0e-10, 1.0e-10, 1.0e-10, 1.0e-10,
         1.0e-10, 1.0e-10, 1.0e-10, 1.0e-10, 1.0e-10, 1.0e-10, 1.0e-10, 1.0e-10, 1.0e-10, 1.0e-10, 1.0e-10,
         1.0e-6, 1.0e-6, 1.0e-6, 1.0e-6, 1.0e-6, 1.0e-6, 1.0e-6, 1.0e-6, 1.0e-6, 1.0e-6, 1.0e-6,
         1.0e-6, 1.0e-6, 1.0e-6, 1.0e-6, 1.0e-6, 1.0e-6, 1.0e-6, 1.0e-6, 1.0e-6, 1.0e-6, 1.0e-6,
         4.0e-8, 4.0e-8]
    x0: 0.0
    theta0: [0.0, 0.0]
    theta_decay: [0.0, 0.0]
    sample_time: 0.0005
    q_discretization: van_loan
