kind: pid
ts: 0.001
nc: 1
kp: [[2.8479208945997376]]
ki: [[26.355014014006592]]
kd: [[0.0]]
derivative_filter_tau: 0.0
reference_model:
  kind: first_order
  tau: 0.05
passivity:
  certified: true
  min_eig_F: 5.695841789199475
  bound: 5.695841789199475
  grid: 0
training:
  samples: 35999
  seconds: 0.009
  solver: pid_vrft
  objective: 2.9957124945166242
  fit_ts: 0.005
  timings:
    resample: 0.00276
    virtual_error: 0.00213
    solve: 0.00411
  band_gain:
    band_rad_s:
    - 100.0
    - 628.3185307179587
    rms: 2.8630264223944266
    peak: 2.8731910838885195
