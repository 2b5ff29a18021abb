kind: pid
ts: 0.001
nc: 1
kp: [[1.2459828053942565]]
ki: [[14.733360256159703]]
kd: [[0.007965483102347728]]
derivative_filter_tau: 0.0
reference_model:
  kind: first_order
  tau: 0.05
passivity:
  certified: true
  min_eig_F: 2.491965610788513
  bound: 2.491965610788513
  grid: 0
training:
  samples: 35999
  seconds: 0.0067
  solver: pid_vrft
  objective: 1.7808464319094133
  fit_ts: 0.005
  timings:
    resample: 0.0025
    virtual_error: 0.00151
    solve: 0.00268
  band_gain:
    band_rad_s:
    - 100.0
    - 628.3185307179587
    rms: 3.5471653580391607
    peak: 5.422895698704274
