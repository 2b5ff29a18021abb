kind: pid
ts: 0.001
nc: 3
kp: [[194.9367691101168, 0.0, 0.0], [0.0, 84.79689671554146, 0.0], [0.0, 0.0, 104.69491503863506]]
ki: [[1499.2326955705519, 0.0, 0.0], [0.0, 512.139628424465, 0.0], [0.0, 0.0, 480.4269631534629]]
kd: [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
derivative_filter_tau: 0.0
reference_model:
  kind: first_order
  tau: 0.05
passivity:
  certified: true
  min_eig_F: 169.59379343108293
  bound: 169.59379343108293
  grid: 0
training:
  seconds: 0.0126
  samples: 11994
  solver: pid_vrft
  per_axis:
  - samples: 11994
    seconds: 0.0042
    solver: pid_vrft
    objective: 9.035833973553109
    fit_ts: 0.005
    timings:
      resample: 0.00075
      virtual_error: 0.00222
      solve: 0.00127
  - samples: 11994
    seconds: 0.0042
    solver: pid_vrft
    objective: 1.5414671191636486
    fit_ts: 0.005
    timings:
      resample: 0.00082
      virtual_error: 0.00214
      solve: 0.00129
  - samples: 11994
    seconds: 0.0042
    solver: pid_vrft
    objective: 2.894630670498933
    fit_ts: 0.005
    timings:
      resample: 0.00086
      virtual_error: 0.00219
      solve: 0.00114
