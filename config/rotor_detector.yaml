# Rotor fault detector (diagnostic hardware_id: rotor) on the rotor estimator preset
# (config/rotor.yaml), which estimates the unbalance *change* theta = [theta_c, theta_s]
# [kg m] from the commissioned baseline. The seed's C*sigma rule on each component.
# Calibration (fdi_ros rotor bags, 2 kHz, noise-free): on bags/rotor_measured the largest
# |theta_hat|/sigma after 0.05 s was 0.01 (both components); on bags/rotor_unbalance_change
# (+2.5 g at 63 mm, 90 deg, at t = 0.5 s) theta_s/sigma reached 31.9 and crossed C = 5 at
# t = 0.519 s. The bearing stiffness drop (bags/rotor_bearing_drop) is NOT detected by this
# detector (|theta_hat|/sigma <= 0.1): no bearing parameter is estimated.
detector:
  ros__parameters:
    hardware_id: rotor
    faults: [unbalance_c, unbalance_s]
    unbalance_c:
      param: theta_c
      label: unbalance
      unit: kg m
      rule: threshold
      C: 5.0
      on_count: 3
      off_count: 20
    unbalance_s:
      param: theta_s
      label: unbalance
      unit: kg m
      rule: threshold
      C: 5.0
      on_count: 3
      off_count: 20
