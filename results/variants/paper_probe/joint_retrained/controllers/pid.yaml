kind: pid
ts: 0.001
nc: 1
kp: [[1.8251369748070432]]
ki: [[8.774580068099736]]
kd: [[0.0]]
derivative_filter_tau: 0.0
reference_model:
  kind: first_order
  tau: 0.05
passivity:
  certified: true
  min_eig_F: 3.6502739496140864
  bound: 3.6502739496140864
  grid: 0
training:
  samples: 35999
  seconds: 0.0073
  solver: pid_vrft
  objective: 0.01819823553723463
  fit_ts: 0.005
  timings:
    resample: 0.00259
    virtual_error: 0.00173
    solve: 0.00293
