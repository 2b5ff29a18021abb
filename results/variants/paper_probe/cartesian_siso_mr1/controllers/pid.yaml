kind: pid
ts: 0.001
nc: 3
kp: [[197.90123022395787, 0.0, 0.0], [0.0, 88.18280639242569, 0.0], [0.0, 0.0, 106.2758758510606]]
ki: [[1469.3199190993153, 0.0, 0.0], [0.0, 482.6917409651377, 0.0], [0.0, 0.0, 462.2888022991214]]
kd: [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
derivative_filter_tau: 0.0
reference_model:
  kind: first_order
  tau: 0.05
passivity:
  certified: true
  min_eig_F: 176.36561278485138
  bound: 176.36561278485138
  grid: 0
training:
  seconds: 0.0221
  samples: 11994
  solver: pid_vrft
  per_axis:
  - samples: 11994
    seconds: 0.0074
    solver: pid_vrft
    objective: 9.062585944061723
    fit_ts: 0.005
    timings:
      resample: 0.00107
      virtual_error: 0.00461
      solve: 0.00174
    band_gain:
      band_rad_s:
      - 100.0
      - 628.3185307179587
      rms: 198.72221684767288
      peak: 199.17767757611077
  - samples: 11994
    seconds: 0.0074
    solver: pid_vrft
    objective: 1.4642765701378018
    fit_ts: 0.005
    timings:
      resample: 0.00112
      virtual_error: 0.00461
      solve: 0.00166
    band_gain:
      band_rad_s:
      - 100.0
      - 628.3185307179587
      rms: 88.44508286603761
      peak: 88.55558148936333
  - samples: 11994
    seconds: 0.0073
    solver: pid_vrft
    objective: 2.891920646352724
    fit_ts: 0.005
    timings:
      resample: 0.00109
      virtual_error: 0.00451
      solve: 0.00169
    band_gain:
      band_rad_s:
      - 100.0
      - 628.3185307179587
      rms: 106.52295995890486
      peak: 106.60713319049773
