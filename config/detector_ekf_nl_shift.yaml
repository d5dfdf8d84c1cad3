# Detector for continuous operation on ekf_nl_shift (issue 15; docs/CONTINUOUS_DESIGN.md).
# actuator_current: the shipped `load_baseline` rule (ekf_nl's detector) on the no-decay f_a.
# position_sensor: the `offset` rule: |f_s - b| > C in rad against a 1 s baseline b, frozen
# while in alarm; the alarm clears once |f_s - b| < max(C, 0.5 x the largest value it
# reached), and b is then re-set to f_s (sigma(f_s) grows without bound on ekf_nl_shift, so
# a C*sigma bound cannot be used; f_s is decided on its changes).
# C values: the largest fault-free statistic over the calibration shift runs x 1.1
# (sensor: 6.43 mrad over 40 runs x 300 s, seeds 10000-10009, sets 3 and 4, without faults and
# with current faults only: bench/sensor_offset_probe.py --calibrate; docs/CONTINUOUS_DESIGN.md).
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
      C: 0.9288
      direction: 1
      hold: 3
      step_gate_param: n_f
      step_gate: 20.0
      step_hold: 5
      tau: 0.2
      load_margin: 1.0
      load_clear: 0.5
      nis_gate: 20.0
      warmup: 0.1
    position_sensor:
      param: f_s
      label: position sensor
      unit: rad
      rule: offset
      tau: 1.0
      clear_fraction: 0.5
      direction: 0
      C: 0.0071
      on_count: 2
      off_count: 2
      warn_fraction: 0.8
      hold: 3
      nis_gate: 40.0
      warmup: 0.1
