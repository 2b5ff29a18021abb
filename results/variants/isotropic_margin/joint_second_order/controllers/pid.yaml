kind: pid
ts: 0.001
nc: 1
kp: [[0.014351175610043744]]
ki: [[7.182948386003395]]
kd: [[0.0]]
derivative_filter_tau: 0.0
reference_model:
  kind: second_order
  wn: 10.0
  zeta: 0.3
passivity:
  certified: true
  min_eig_F: 0.028702351220087487
  bound: 0.028702351220087487
  grid: 0
training:
  samples: 35999
  seconds: 0.0076
  solver: pid_vrft
  objective: 1.8234823095087815
  fit_ts: 0.005
  timings:
    resample: 0.0025
    virtual_error: 0.00185
    solve: 0.00322
  band_gain:
    band_rad_s:
    - 50.0
    - 628.3185307179587
    rms: 0.04461434403461386
    peak: 0.14474542860229764
