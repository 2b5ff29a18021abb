kind: pid
ts: 0.001
nc: 1
kp: [[1.3694717090457749]]
ki: [[9.900563809768778]]
kd: [[0.005017275468778348]]
derivative_filter_tau: 0.0
reference_model:
  kind: first_order
  tau: 0.05
passivity:
  certified: true
  min_eig_F: 2.7389434180915497
  bound: 2.7389434180915497
  grid: 0
training:
  samples: 35999
  seconds: 0.0072
  solver: pid_vrft
  objective: 0.16737839644446256
  fit_ts: 0.005
  timings:
    resample: 0.00276
    virtual_error: 0.00165
    solve: 0.00283
  band_gain:
    band_rad_s:
    - 100.0
    - 628.3185307179587
    rms: 2.588626320838804
    peak: 3.7481514802412366
