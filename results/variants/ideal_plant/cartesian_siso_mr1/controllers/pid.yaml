kind: pid
ts: 0.001
nc: 3
kp: [[123.13390561510828, 0.0, 0.0], [0.0, 83.69806321003558, 0.0], [0.0, 0.0, 86.34695102377242]]
ki: [[2964.7300764655924, 0.0, 0.0], [0.0, 831.5843183816154, 0.0], [0.0, 0.0, 776.9760851299122]]
kd: [[0.3832507654877254, 0.0, 0.0], [0.0, 0.17454651252677086, 0.0], [0.0, 0.0, 0.13092953973813742]]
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
  seconds: 0.0213
  samples: 11994
  solver: pid_vrft
  per_axis:
  - samples: 11994
    seconds: 0.0073
    solver: pid_vrft
    objective: 11.295383805305727
    fit_ts: 0.005
    timings:
      resample: 0.0011
      virtual_error: 0.00467
      solve: 0.00153
    band_gain:
      band_rad_s:
      - 100.0
      - 628.3185307179587
      rms: 207.9895378456083
      peak: 296.3791310175345
  - samples: 11994
    seconds: 0.0072
    solver: pid_vrft
    objective: 1.1903921924322352
    fit_ts: 0.005
    timings:
      resample: 0.00104
      virtual_error: 0.00462
      solve: 0.00159
    band_gain:
      band_rad_s:
      - 100.0
      - 628.3185307179587
      rms: 117.10579932184748
      peak: 155.11061187119853
  - samples: 11994
    seconds: 0.0068
    solver: pid_vrft
    objective: 3.6140796627734653
    fit_ts: 0.005
    timings:
      resample: 0.00106
      virtual_error: 0.00437
      solve: 0.00141
    band_gain:
      band_rad_s:
      - 100.0
      - 628.3185307179587
      rms: 108.15141912048962
      peak: 135.00370307478562
