kind: pid
ts: 0.001
nc: 1
kp: [[1.3767194631702266]]
ki: [[9.52768338047899]]
kd: [[0.004664278464302262]]
derivative_filter_tau: 0.0
reference_model:
  kind: first_order
  tau: 0.05
passivity:
  certified: true
  min_eig_F: 2.7534389263404533
  bound: 2.7534389263404533
  grid: 0
training:
  samples: 35999
  seconds: 0.0029
  solver: pid_vrft
  objective: 0.08241648696785517
  fit_ts: 0.005
  timings:
    resample: 0.00105
    virtual_error: 0.00062
    solve: 0.00122
