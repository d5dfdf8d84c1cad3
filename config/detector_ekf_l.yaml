# Detector thresholds written by 'fdi calibrate' (do not edit by hand; re-run it).
# estimator: ekf_l
# rules: detector_rules
# runs: 400 (fault-free sets [1, 2, 3, 4], seeds 1000..1009, seeds 2000..2009, 40 variants per set and family)
# margin: 0.1
# max statistic: {'actuator_current': 7.7932, 'position_sensor': 4.7714}
# worst run: {'actuator_current': 'set4_cal2020_nofault', 'position_sensor': 'set4_cal2002_nofault'}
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
      rule: load_baseline
      on_count: 2
      off_count: 3
      warn_fraction: 0.8
      C: 8.5725
      direction: 1
      hold: 3
      tau: 0.2
      load_margin: 1.0
      load_clear: 0.5
      nis_gate: 20.0
      warmup: 0.1
      ambiguous_load: 15.0
    position_sensor:
      param: f_s
      label: position sensor
      unit: rad
      rule: threshold
      on_count: 2
      off_count: 2
      warn_fraction: 0.8
      C: 5.2485
      direction: 0
      hold: 3
      nis_gate: 40.0
      warmup: 0.1
