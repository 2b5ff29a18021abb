kind: pid
ts: 0.001
nc: 1
kp: [[0.0]]
ki: [[7.339347731147642]]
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
  seconds: 0.0065
  solver: pid_vrft
  objective: 0.23768643512565565
  fit_ts: 0.005
  timings:
    resample: 0.00217
    virtual_error: 0.00155
    solve: 0.0028
  band_gain:
    band_rad_s:
    - 50.0
    - 628.3185307179587
    rms: 0.04189770180634021
    peak: 0.14680224604571782
