# Detector thresholds written by 'fdi calibrate' (do not edit by hand; re-run it).
# estimator: ekf_nl
# rule: rebase
# runs: 24 (fault-free sets [1, 2, 3, 4], seeds 1000..1002, 3 variants per set)
# margin: 0.1
# max statistic: {'actuator_current': 6.8934, 'position_sensor': 2.1032}
# worst run: {'actuator_current': 'set1_cal1_nofault', 'position_sensor': 'set3_nofault'}
detector:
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
      rule: rebase
      on_count: 1
      off_count: 1
      warn_fraction: 0.8
      C: 7.5827
      nis_gate: 40.0
      hold: 3
      tau: 0.0
    position_sensor:
      param: f_s
      label: position sensor
      unit: rad
      rule: rebase
      on_count: 1
      off_count: 1
      warn_fraction: 0.8
      C: 2.3135
      nis_gate: 40.0
      hold: 3
      tau: 0.0
