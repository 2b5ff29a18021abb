plant:
  values:
    delay_ticks: 1
    torque_bandwidth_hz: 200.0
    dq_filter_hz: 200.0
    friction: gaz
    joint_stiffness:
    - 0.0
    - 0.0
    - 0.0
    - 0.0
    - 0.0
    - 0.0
    - 5000.0
    transmission_damping:
    - 0.0
    - 0.0
    - 0.0
    - 0.0
    - 0.0
    - 0.0
    - 0.0
    strip_width: 0.3
    strip_thickness: 0.002
    strip_damping_ratio: 0.01
    strip_mount: end
  ranges:
    delay_ticks:
    - 0
    - 3
    torque_bandwidth_hz:
    - 100.0
    - 1000.0
    dq_filter_hz:
    - 50.0
    - 500.0
    friction:
    - coulomb
    - gaz
    joint_stiffness:
    - 2000.0
    - 15000.0
    transmission_damping:
    - 0.0
    - 1.0
    strip_mount:
    - end
    - middle
    strip_damping_ratio:
    - 0.005
    - 0.02
    strip_width:
    - 0.02
    - 0.3
    strip_thickness:
    - 0.002
    - 0.01
  sources:
    delay_ticks: 'libfranka: a command acts one or more 1 ms ticks after the state it was computed from;
      1 extra tick on top of the zero-order hold'
    torque_bandwidth_hz: no Franka figure; joint torque loops of torque-sensing arms close at a few hundred
      Hz
    dq_filter_hz: 'no Franka figure (fr3.md: dq is the derivative of the measured position, filtered)'
    friction: Gaz et al. 2019, identified Panda joint 7 sigmoid (fr3.md)
    joint_stiffness: harmonic drive of a wrist joint in series with its torque sensor, order 10^3-10^4
      Nm/rad (joint 7 only)
    transmission_damping: none modelled; the discrete integrator damps the transmission mode numerically
      (zeta ~ pi f h)
    strip_mount: 'the paper: a long plate carried by joint 7; clamped at one end'
    strip_damping_ratio: wood 0.5-1 % (Wood Handbook), plus air and clamp losses
    strip_width: 'unknown (paper: "long plate"); a wooden plate on a 3 kg-payload arm: at 3 mm, 0.30 m
      wide weighs 0.65 kg'
    strip_thickness: unknown; the 100 cm plate's first mode is 1.3 Hz at 2 mm, 2.0 Hz at 3 mm (f1 grows
      with the thickness)
  fit:
    target: the paper's PID NRMSE only (joint rows searched, Cartesian rows checked)
    searched:
      strip_width:
      - 0.02
      - 0.05
      - 0.1
      - 0.15
      - 0.2
      - 0.25
      - 0.3
      strip_thickness:
      - 0.002
      - 0.003
      - 0.004
      - 0.005
      - 0.006
      - 0.008
      - 0.01
    joint:
    - experiment: joint_nominal
      profile: step
      pid: 0.0929
      paper_pid: 0.156
      deviation: -0.4042
    - experiment: joint_dynamics_change
      profile: step
      pid: 0.0506
      paper_pid: 0.146
      deviation: -0.6534
    - experiment: joint_retrained
      profile: step
      pid: 0.0281
      paper_pid: 0.093
      deviation: -0.6979
    cartesian:
    - experiment: cartesian_siso_mr1
      profile: random
      pid: 0.3179
      paper_pid: 0.326
      deviation: -0.0248
    - experiment: cartesian_siso_mr1
      profile: trapezoid
      pid: 0.1242
      paper_pid: 0.113
      deviation: 0.0991
    - experiment: cartesian_mimo_mr1
      profile: random
      pid: 0.2638
      paper_pid: 0.268
      deviation: -0.0156
    - experiment: cartesian_mimo_mr1
      profile: trapezoid
      pid: 0.1111
      paper_pid: 0.119
      deviation: -0.0663
    - experiment: cartesian_mimo_mr2
      profile: random
      pid: 0.997
      paper_pid: 1.108
      deviation: -0.1002
    - experiment: cartesian_mimo_mr2
      profile: trapezoid
      pid: 0.5337
      paper_pid: 0.66
      deviation: -0.1913
    grid:
    - point:
        strip_width: 0.02
        strip_thickness: 0.002
      worst_joint_deviation: 0.9273
    - point:
        strip_width: 0.02
        strip_thickness: 0.003
      worst_joint_deviation: 0.9222
    - point:
        strip_width: 0.02
        strip_thickness: 0.004
      worst_joint_deviation: 0.941
    - point:
        strip_width: 0.02
        strip_thickness: 0.005
      worst_joint_deviation: 0.9378
    - point:
        strip_width: 0.02
        strip_thickness: 0.006
      worst_joint_deviation: 0.9292
    - point:
        strip_width: 0.02
        strip_thickness: 0.008
      worst_joint_deviation: 0.9074
    - point:
        strip_width: 0.02
        strip_thickness: 0.01
      worst_joint_deviation: 0.8845
    - point:
        strip_width: 0.05
        strip_thickness: 0.002
      worst_joint_deviation: 0.8569
    - point:
        strip_width: 0.05
        strip_thickness: 0.003
      worst_joint_deviation: 0.8433
    - point:
        strip_width: 0.05
        strip_thickness: 0.004
      worst_joint_deviation: 0.85
    - point:
        strip_width: 0.05
        strip_thickness: 0.005
      worst_joint_deviation: 0.8559
    - point:
        strip_width: 0.05
        strip_thickness: 0.006
      worst_joint_deviation: 0.8605
    - point:
        strip_width: 0.05
        strip_thickness: 0.008
      worst_joint_deviation: 0.8673
    - point:
        strip_width: 0.05
        strip_thickness: 0.01
      worst_joint_deviation: 0.8719
    - point:
        strip_width: 0.1
        strip_thickness: 0.002
      worst_joint_deviation: 0.8024
    - point:
        strip_width: 0.1
        strip_thickness: 0.003
      worst_joint_deviation: 0.8153
    - point:
        strip_width: 0.1
        strip_thickness: 0.004
      worst_joint_deviation: 0.8303
    - point:
        strip_width: 0.1
        strip_thickness: 0.005
      worst_joint_deviation: 0.8429
    - point:
        strip_width: 0.1
        strip_thickness: 0.006
      worst_joint_deviation: 0.8527
    - point:
        strip_width: 0.1
        strip_thickness: 0.008
      worst_joint_deviation: 0.8665
    - point:
        strip_width: 0.1
        strip_thickness: 0.01
      worst_joint_deviation: 0.8751
    - point:
        strip_width: 0.15
        strip_thickness: 0.002
      worst_joint_deviation: 0.7703
    - point:
        strip_width: 0.15
        strip_thickness: 0.003
      worst_joint_deviation: 0.7911
    - point:
        strip_width: 0.15
        strip_thickness: 0.004
      worst_joint_deviation: 0.8133
    - point:
        strip_width: 0.15
        strip_thickness: 0.005
      worst_joint_deviation: 0.8313
    - point:
        strip_width: 0.15
        strip_thickness: 0.006
      worst_joint_deviation: 0.846
    - point:
        strip_width: 0.15
        strip_thickness: 0.008
      worst_joint_deviation: 0.8667
    - point:
        strip_width: 0.15
        strip_thickness: 0.01
      worst_joint_deviation: 0.8767
    - point:
        strip_width: 0.2
        strip_thickness: 0.002
      worst_joint_deviation: 0.7428
    - point:
        strip_width: 0.2
        strip_thickness: 0.003
      worst_joint_deviation: 0.7708
    - point:
        strip_width: 0.2
        strip_thickness: 0.004
      worst_joint_deviation: 0.7989
    - point:
        strip_width: 0.2
        strip_thickness: 0.005
      worst_joint_deviation: 0.823
    - point:
        strip_width: 0.2
        strip_thickness: 0.006
      worst_joint_deviation: 0.8429
    - point:
        strip_width: 0.2
        strip_thickness: 0.008
      worst_joint_deviation: 0.8665
    - point:
        strip_width: 0.2
        strip_thickness: 0.01
      worst_joint_deviation: 0.8757
    - point:
        strip_width: 0.25
        strip_thickness: 0.002
      worst_joint_deviation: 0.7189
    - point:
        strip_width: 0.25
        strip_thickness: 0.003
      worst_joint_deviation: 0.7535
    - point:
        strip_width: 0.25
        strip_thickness: 0.004
      worst_joint_deviation: 0.7878
    - point:
        strip_width: 0.25
        strip_thickness: 0.005
      worst_joint_deviation: 0.8186
    - point:
        strip_width: 0.25
        strip_thickness: 0.006
      worst_joint_deviation: 0.841
    - point:
        strip_width: 0.25
        strip_thickness: 0.008
      worst_joint_deviation: 0.865
    - point:
        strip_width: 0.25
        strip_thickness: 0.01
      worst_joint_deviation: 0.8728
    - point:
        strip_width: 0.3
        strip_thickness: 0.002
      worst_joint_deviation: 0.6979
    - point:
        strip_width: 0.3
        strip_thickness: 0.003
      worst_joint_deviation: 0.7385
    - point:
        strip_width: 0.3
        strip_thickness: 0.004
      worst_joint_deviation: 0.7807
    - point:
        strip_width: 0.3
        strip_thickness: 0.005
      worst_joint_deviation: 0.8154
    - point:
        strip_width: 0.3
        strip_thickness: 0.006
      worst_joint_deviation: 0.8391
    - point:
        strip_width: 0.3
        strip_thickness: 0.008
      worst_joint_deviation: 0.8622
    - point:
        strip_width: 0.3
        strip_thickness: 0.01
      worst_joint_deviation: 0.8664
  command: ifir_calibrate
