kind: pid
ts: 0.001
nc: 1
kp: [[1.2325917249064073]]
ki: [[11.525388360637995]]
kd: [[0.007795819530638492]]
derivative_filter_tau: 0.0
reference_model:
  kind: first_order
  tau: 0.05
passivity:
  certified: true
  min_eig_F: 2.4651834498128147
  bound: 2.4651834498128147
  grid: 0
training:
  samples: 35999
  seconds: 0.0061
  solver: pid_vrft
  objective: 0.42854856433994787
  fit_ts: 0.005
  timings:
    resample: 0.00233
    virtual_error: 0.0013
    solve: 0.00247
  band_gain:
    band_rad_s:
    - 100.0
    - 628.3185307179587
    rms: 3.4838324778323178
    peak: 5.317207933621109
