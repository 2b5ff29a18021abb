kind: pid
ts: 0.001
nc: 3
kp: [[119.14845210648664, 0.0, 0.0], [0.0, 83.52744344287058, 0.0], [0.0, 0.0, 83.83743722822155]]
ki: [[2931.5838731646586, 0.0, 0.0], [0.0, 751.3996674214383, 0.0], [0.0, 0.0, 763.4943065602998]]
kd: [[0.5668950493464102, 0.0, 0.0], [0.0, 0.34019553895472987, 0.0], [0.0, 0.0, 0.2955892935913688]]
derivative_filter_tau: 0.0
reference_model:
  kind: first_order
  tau: 0.05
passivity:
  certified: true
  min_eig_F: 167.05488688574115
  bound: 167.05488688574115
  grid: 0
training:
  seconds: 0.0206
  samples: 11994
  solver: pid_vrft
  per_axis:
  - samples: 11994
    seconds: 0.0071
    solver: pid_vrft
    objective: 11.575906571825387
    fit_ts: 0.005
    timings:
      resample: 0.00104
      virtual_error: 0.00453
      solve: 0.00151
    band_gain:
      band_rad_s:
      - 100.0
      - 628.3185307179587
      rms: 266.6672722839174
      peak: 400.538785931768
  - samples: 11994
    seconds: 0.0068
    solver: pid_vrft
    objective: 1.212368105874596
    fit_ts: 0.005
    timings:
      resample: 0.00101
      virtual_error: 0.00439
      solve: 0.00137
    band_gain:
      band_rad_s:
      - 100.0
      - 628.3185307179587
      rms: 169.1999115550262
      peak: 248.36940215444199
  - samples: 11994
    seconds: 0.0067
    solver: pid_vrft
    objective: 3.784511659462118
    fit_ts: 0.005
    timings:
      resample: 0.00099
      virtual_error: 0.00435
      solve: 0.00136
    band_gain:
      band_rad_s:
      - 100.0
      - 628.3185307179587
      rms: 154.41122903929954
      peak: 222.6393752300947
