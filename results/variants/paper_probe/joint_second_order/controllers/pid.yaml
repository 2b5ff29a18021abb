kind: pid
ts: 0.001
nc: 1
kp: [[0.0]]
ki: [[16.865209420786563]]
kd: [[0.0]]
derivative_filter_tau: 0.0
reference_model:
  kind: second_order
  wn: 10.0
  zeta: 0.3
passivity:
  certified: true
  min_eig_F: 0.0
  bound: 0.0
  grid: 0
training:
  samples: 35999
  seconds: 0.0072
  solver: pid_vrft
  objective: 3.064610058869726
  fit_ts: 0.005
  timings:
    resample: 0.00243
    virtual_error: 0.0018
    solve: 0.00296
  band_gain:
    band_rad_s:
    - 50.0
    - 628.3185307179587
    rms: 0.09627742697280581
    peak: 0.33733932683084933
