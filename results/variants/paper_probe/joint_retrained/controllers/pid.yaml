kind: pid
ts: 0.001
nc: 1
kp: [[2.014838575680439]]
ki: [[8.688236923774316]]
kd: [[0.0]]
derivative_filter_tau: 0.0
reference_model:
  kind: first_order
  tau: 0.05
passivity:
  certified: true
  min_eig_F: 4.029677151360878
  bound: 4.029677151360878
  grid: 0
training:
  samples: 35999
  seconds: 0.0067
  solver: pid_vrft
  objective: 0.01826840930507974
  fit_ts: 0.005
  timings:
    resample: 0.00246
    virtual_error: 0.00147
    solve: 0.00282
  band_gain:
    band_rad_s:
    - 100.0
    - 628.3185307179587
    rms: 2.019479669263654
    peak: 2.021047926360125
