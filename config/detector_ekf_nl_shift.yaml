# Detector for continuous operation on ekf_nl_shift (issue 15; docs/CONTINUOUS_DESIGN.md).
# actuator_current: the `steps` rule (fdi_ros/detection/steps.py): decisions on the steps of
# f_a, booked against the open load and fault by several hypotheses; the statistic is the
# booked open fault [A]. sat_demand = [Kr, taui, limit]: a step that starts while the embedded
# drive demand is at the current limit (10 A, 1 A margin) is a re-split of f_a and i2
# (spread sigma_sat), not a load or a fault. C: the smallest fault the alarm reports.
# position_sensor: the `offset` rule: |f_s - b| > C in rad against a 1 s baseline b, frozen
# while in alarm; the alarm clears once |f_s - b| < max(C, 0.5 x the largest value it
# reached), and b is then re-set to f_s (sigma(f_s) grows without bound on ekf_nl_shift, so
# a C*sigma bound cannot be used; f_s is decided on its changes).
# Sensor C: the largest fault-free statistic over the calibration shift runs x 1.1
# (7.87 mrad over 40 runs x 300 s, seeds 10000-10009, sets 3 and 4, without faults and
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
      rule: steps
      C: 1.0
      direction: 1
      load_sign: -1
      tau: 0.3
      event: 1.0
      size_sigma: 0.4
      size_rel: 0.1
      sigma_split: 0.5
      sigma_sat: 3.0
      cost_fault: 6.0
      cost_load: 2.0
      cost_overlap: 4.0
      cost_open: 0.3
      sat_demand: [0.1, 0.03, 9.0]
      on_count: 2
      off_count: 1
      warn_fraction: 0.8
      warmup: 0.1
    position_sensor:
      param: f_s
      label: position sensor
      unit: rad
      rule: offset
      tau: 1.0
      clear_fraction: 0.5
      direction: 0
      C: 0.0087
      on_count: 2
      off_count: 2
      warn_fraction: 0.8
      hold: 3
      nis_gate: 40.0
      warmup: 0.1
