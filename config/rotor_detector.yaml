# Rotor detector thresholds written by 'fdi rotor calibrate' (re-run it; see docs/ROTOR.md).
# estimator: rotor
# fault-free bags: ['/work/main/bags/rotor_measured']
# margin: 1.0
# max alarmable statistic: {'unbalance': 0.003689, 'bearing': 1.467e-06}
# floors: vector rule C >= 5 (the seed's C); nis rule none
/**/detector:
  ros__parameters:
    hardware_id: rotor
    stale_timeout: 1.0
    faults:
    - unbalance
    - bearing
    unbalance:
      rule: vector
      param:
      - theta_c
      - theta_s
      label: unbalance
      unit: kg m
      on_count: 3
      off_count: 20
      warn_fraction: 0.8
      warmup: 0.1
      C: 5.0
    bearing:
      rule: nis
      label: bearing
      window: 20
      on_count: 80
      off_count: 100
      warn_fraction: 0.8
      warmup: 0.25
      inhibit:
      - unbalance
      C: 2.933e-06
