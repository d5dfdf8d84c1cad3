# Rotor detector thresholds written by 'fdi rotor calibrate' (re-run it; see docs/ROTOR.md).
# estimator: rotor
# fault-free bags: ['rotor_measured']
# noise: noise-free and 1e-07 m, seeds [1000, 1001, 1002, 1003, 1004]
# margin: 1.0
# max alarmable statistic: {'unbalance': 1.228, 'bearing': 1.907}
# where: {'unbalance': 'rotor_measured + 1e-07 m noise, seed 1002', 'bearing': 'rotor_measured + 1e-07 m noise, seed 1003'}
# floors: vector rule C >= 5 (the seed's C); nis rule none
/**/detector:
  ros__parameters:
    hardware_id: rotor
    stale_timeout: 1.0
    raw_cdr: true
    take_all: true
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
      rule: vector
      param:
      - kb_n2
      - kb_n10
      label: bearing
      unit: ''
      on_count: 3
      off_count: 20
      warn_fraction: 0.8
      warmup: 0.25
      inhibit:
      - unbalance
      C: 5.0
