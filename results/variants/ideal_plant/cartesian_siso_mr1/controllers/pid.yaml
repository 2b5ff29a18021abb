kind: pid
ts: 0.001
nc: 3
kp: [[123.13390561510826, 0.0, 0.0], [0.0, 83.69806321003558, 0.0], [0.0, 0.0, 86.34695102377239]]
ki: [[2964.7300764655915, 0.0, 0.0], [0.0, 831.5843183816154, 0.0], [0.0, 0.0, 776.9760851299131]]
kd: [[0.38325076548772596, 0.0, 0.0], [0.0, 0.17454651252677086, 0.0], [0.0, 0.0, 0.13092953973813773]]
derivative_filter_tau: 0.0
reference_model:
  kind: first_order
  tau: 0.05
passivity:
  certified: true
  min_eig_F: 167.39612642007117
  bound: 167.39612642007117
  grid: 0
training:
  seconds: 0.0077
  samples: 11994
  solver: pid_vrft
  per_axis:
  - samples: 11994
    seconds: 0.0027
    solver: pid_vrft
    objective: 11.295383805305727
    fit_ts: 0.005
    timings:
      resample: 0.00048
      virtual_error: 0.00148
      solve: 0.00071
  - samples: 11994
    seconds: 0.0024
    solver: pid_vrft
    objective: 1.1903921924322352
    fit_ts: 0.005
    timings:
      resample: 0.00042
      virtual_error: 0.00139
      solve: 0.00062
  - samples: 11994
    seconds: 0.0026
    solver: pid_vrft
    objective: 3.6140796627734653
    fit_ts: 0.005
    timings:
      resample: 0.00045
      virtual_error: 0.00145
      solve: 0.00067
