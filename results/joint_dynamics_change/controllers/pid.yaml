kind: pid
ts: 0.001
nc: 1
kp: [[1.248331812952083]]
ki: [[13.925618526200967]]
kd: [[0.00816475695405809]]
derivative_filter_tau: 0.0
reference_model:
  kind: first_order
  tau: 0.05
passivity:
  certified: true
  min_eig_F: 2.496663625904166
  bound: 2.496663625904166
  grid: 0
training:
  samples: 35999
  seconds: 0.0075
  solver: pid_vrft
  objective: 1.2729935486918385
  fit_ts: 0.005
  timings:
    resample: 0.00241
    virtual_error: 0.00163
    solve: 0.0035
