kind: pid
ts: 0.001
nc: 1
kp: [[2.2949356026576497]]
ki: [[24.05348199927977]]
kd: [[0.0]]
derivative_filter_tau: 0.0
reference_model:
  kind: first_order
  tau: 0.05
passivity:
  certified: true
  min_eig_F: 4.5898712053152995
  bound: 4.5898712053152995
  grid: 0
training:
  samples: 35999
  seconds: 0.0059
  solver: pid_vrft
  objective: 2.1884534340944457
  fit_ts: 0.005
  timings:
    resample: 0.00179
    virtual_error: 0.0015
    solve: 0.00256
