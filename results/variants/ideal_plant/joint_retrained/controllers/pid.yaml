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
  seconds: 0.0059
  solver: pid_vrft
  objective: 0.08241648696785517
  fit_ts: 0.005
  timings:
    resample: 0.00222
    virtual_error: 0.00129
    solve: 0.00239
  band_gain:
    band_rad_s:
    - 100.0
    - 628.3185307179587
    rms: 2.477578235999988
    peak: 3.5495665661556557
