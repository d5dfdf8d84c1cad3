# Detector thresholds written by 'fdi calibrate' (do not edit by hand; re-run it).
# estimator: ekf_nl
# rules: detector_rules
# runs: 80 (fault-free sets [1, 2, 3, 4], seeds 1000..1009, 10 variants per set)
# margin: 0.1
# max statistic: {'actuator_current': 1.5389, 'position_sensor': 1.8614}
# worst run: {'actuator_current': 'set1_nofault', 'position_sensor': 'set4_cal4_nofault'}
/**/detector:
  ros__parameters:
    hardware_id: industrial_actuator
    stale_timeout: 1.0
    faults:
    - actuator_current
    - position_sensor
    actuator_current:
      param: f_a
      label: actuator current
      unit: A
      rule: threshold
      on_count: 3
      off_count: 3
      warn_fraction: 0.8
      C: 1.6928
      direction: 1
      hold: 3
      nis_gate: 20.0
      warmup: 0.1
    position_sensor:
      param: f_s
      label: position sensor
      unit: rad
      rule: threshold
      on_count: 2
      off_count: 2
      warn_fraction: 0.8
      C: 2.0476
      direction: 0
      hold: 3
      nis_gate: 40.0
      warmup: 0.1
