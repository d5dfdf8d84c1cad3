# Decision logic template for 'fdi calibrate' (thresholds C are measured, not set here).
#  actuator_current: load-aware level test in amperes (rule load_baseline): alarm while
#    f_a - b > C, b a baseline following f_a with tau = 0.2 s while no load is believed
#    present. The usual load (Q_l > 0) pulls f_a about Q_l/(N*Kq) below b (a load is believed
#    present once f_a < b - load_margin, until it is back above b - load_clear*load_margin);
#    meanwhile b is frozen, so the load's removal returns f_a to b and raises nothing, while a
#    current fault after it shows as f_a - b = F_a. Alarm starts blocked for 'hold' samples
#    after a NIS above nis_gate (innovations the fault model cannot explain: reference steps
#    into saturation, load steps); 2 consecutive exceedances to raise (set 4's fault is found
#    0.05 s after onset with 2, 0.06 s with 3).
#    Command gate: no current alarm starts for 5 samples after the filtered speed command
#    n_f jumped by more than 20 rad/s in one sample (a reference step: Kp*dA = 40-380 rad/s;
#    faults and loads move it by a few rad/s); the soft model's transient there is poor.
#  position_sensor: two-sided threshold on f_s/sigma with its own NIS gate, 2 consecutive
#    exceedances.
/**/detector:
  ros__parameters:
    hardware_id: industrial_actuator
    stale_timeout: 1.0
    faults: [actuator_current, position_sensor]
    actuator_current:
      param: f_a
      rule: load_baseline
      direction: 1
      tau: 0.2
      load_margin: 1.0
      load_clear: 0.5
      nis_gate: 20.0
      hold: 3
      on_count: 2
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
