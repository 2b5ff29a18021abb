kind: pid
ts: 0.001
nc: 1
kp: [[1.533324860592658]]
ki: [[9.028340369494027]]
kd: [[0.002916465344200045]]
derivative_filter_tau: 0.0
reference_model:
  kind: first_order
  tau: 0.05
passivity:
  certified: true
  min_eig_F: 3.066649721185316
  bound: 3.066649721185316
  grid: 0
training:
  samples: 35999
  seconds: 0.0054
  solver: pid_vrft
  objective: 0.03630963940091695
  fit_ts: 0.005
  timings:
    resample: 0.00216
    virtual_error: 0.00131
    solve: 0.00191
