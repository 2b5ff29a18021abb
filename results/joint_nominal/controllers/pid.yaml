kind: pid
ts: 0.001
nc: 1
kp: [[2.3266573496362613]]
ki: [[8.830483900814178]]
kd: [[0.0010624160741518826]]
derivative_filter_tau: 0.0
reference_model:
  kind: first_order
  tau: 0.05
passivity:
  certified: true
  min_eig_F: 4.6533146992725225
  bound: 4.6533146992725225
  grid: 0
training:
  samples: 35999
  seconds: 0.0057
  solver: pid_vrft
  objective: 0.04728045066576309
  fit_ts: 0.005
  timings:
    resample: 0.00253
    virtual_error: 0.00108
    solve: 0.00207
