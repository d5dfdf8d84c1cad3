# Measured candidate, NOT a preset (issue 15.3; docs/CONTINUOUS_DESIGN.md, "Load as an explicit
# state"), for bench/load_state/ekf_nl_load_candidate.yaml. actuator_current: rule level on
# f_a in A, one-sided, b = 0, C = 1.1 x the largest fault-free statistic of 8 calibration shift
# runs (bench/load_state_sweep.py). position_sensor: the level rule of detector_ekf_nl_shift.yaml.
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
      rule: level
      on_count: 2
      off_count: 3
      warn_fraction: 0.8
      C: 3.371
      direction: 1
      warmup: 0.1
    position_sensor:
      param: f_s
      label: position sensor
      unit: rad
      rule: level
      tau: 1.0
      direction: 0
      C: 0.0067
      on_count: 2
      off_count: 2
      warn_fraction: 0.8
      hold: 3
      nis_gate: 40.0
      warmup: 0.1
