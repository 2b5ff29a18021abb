kind: pid
ts: 0.001
nc: 1
kp: [[0.016028526738510105]]
ki: [[7.158196921548408]]
kd: [[0.0]]
derivative_filter_tau: 0.0
reference_model:
  kind: second_order
  wn: 10.0
  zeta: 0.3
passivity:
  certified: true
  min_eig_F: 0.03205705347702021
  bound: 0.03205705347702021
  grid: 0
training:
  samples: 35999
  seconds: 0.0129
  solver: pid_vrft
  objective: 1.3081431645754331
  fit_ts: 0.005
  timings:
    resample: 0.00227
    virtual_error: 0.002
    solve: 0.00862
