# Decision logic template for 'fdi calibrate' (thresholds C are measured, not set here).
#  actuator_current: one-sided threshold on f_a/sigma (the usual load, Q_l > 0, looks like a
#    negative current bias; a positive current fault does not), alarm starts blocked for
#    'hold' samples after a NIS above nis_gate (innovations the fault model cannot explain:
#    reference steps into saturation, load steps), 3 consecutive exceedances to raise.
#    Command gate: no current alarm starts for 5 samples after the filtered speed command
#    n_f jumped by more than 20 rad/s in one sample (a reference step: Kp*dA = 40-380 rad/s;
#    faults and loads move it by a few rad/s); the soft model's transient there is poor.
#  position_sensor: two-sided threshold with the same NIS gate, 2 consecutive exceedances.
/**/detector:
  ros__parameters:
    hardware_id: industrial_actuator
    stale_timeout: 1.0
    faults: [actuator_current, position_sensor]
    actuator_current:
      param: f_a
      rule: threshold
      direction: 1
      nis_gate: 20.0
      hold: 3
      on_count: 3
      off_count: 3
      step_gate_param: n_f
      step_gate: 20.0
      step_hold: 5
    position_sensor:
      param: f_s
      rule: threshold
      nis_gate: 40.0
      hold: 3
      on_count: 2
      off_count: 2
