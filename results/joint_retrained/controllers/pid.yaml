kind: pid
ts: 0.001
nc: 1
kp: [[1.2476193214186522]]
ki: [[11.03218343647148]]
kd: [[0.007892598994529532]]
derivative_filter_tau: 0.0
reference_model:
  kind: first_order
  tau: 0.05
passivity:
  certified: true
  min_eig_F: 2.4952386428373043
  bound: 2.4952386428373043
  grid: 0
training:
  samples: 35999
  seconds: 0.0084
  solver: pid_vrft
  objective: 0.2809773232126482
  fit_ts: 0.005
  timings:
    resample: 0.00318
    virtual_error: 0.00188
    solve: 0.00333
