# Detector thresholds written by 'fdi calibrate' (do not edit by hand; re-run it).
# estimator: ekf_nl_seed
# rules: threshold
# runs: 40 (fault-free sets [1, 2, 3, 4], seeds 1000..1009, 0 variants per set and family)
# margin: 0.1
# max statistic: {'actuator_current': 0.9205, 'position_sensor': 0.2432}
# worst run: {'actuator_current': 'set4_nofault', 'position_sensor': 'set3_nofault'}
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
      on_count: 1
      off_count: 1
      warn_fraction: 0.8
      C: 1.0125
      direction: 0
      hold: 3
      warmup: 0.1
    position_sensor:
      param: f_s
      label: position sensor
      unit: rad
      rule: threshold
      on_count: 1
      off_count: 1
      warn_fraction: 0.8
      C: 0.2675
      direction: 0
      hold: 3
      warmup: 0.1
