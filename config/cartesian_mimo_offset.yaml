# The controllers of cartesian_mimo_mr1 evaluated at a second pose away from the training pose
# (paper Sec. VI-B, Fig. "MIMO away from the training configuration"). One file for every node.
bridge:
  ros__parameters:
    time_mode: lockstep
    lockstep_period_ticks: 5
    payload: none
    pose: cartesian_train
    plant: calibrated              # the effects and plate of config/plant/calibrated.yaml (docs/plant.md);
                                   # plant: ideal gives the rigid, delay-free plant with the strip below
    dq_noise_std: 0.0005           # rad/s, white, as the joint experiments (see experiment.notes)
    seed: 0

probe:
  ros__parameters:
    space: cartesian
    duration: 60.0                 # 1 min over six directions, as the paper
    n_sines: 10                    # design: paper only (its ten lines in [1, 10] rad/s); the
    w_min: 1.0                     # default design, broadband, takes its lines from broadband_lines,
    w_max: 10.0                    # broadband_w_min and broadband_w_max instead
    radius: 0.05                   # within a 0.1 m diameter
    out_dir: probe_data

trainer:
  ros__parameters:
    ts: 0.005
    order: 200
    reference_model: {kind: first_order, tau: 0.05}
    # grid_M is only the exchange method's starting grid (the certificate covers all of [0, pi]
    # whatever it is); 400 keeps the Cartesian 3x3 QP's sampled constraints few. rho0 scales the
    # QP's box |H_k[i,j]| <= rho0 rho^k / nc, which must not bind: in the trained Cartesian
    # controllers nc |H_k[i,j]| / rho^k reaches 1.26e3 N s/m, above the joints' 1e3, so 1e4 here.
    passivity: {enforce: true, grid_M: 400, rho0: 10000.0, rho: 0.995}
    baselines: [pid]
    pid: {ts: 0.001, fit_ts: 0.005}   # runs at 1 kHz; gains fitted on the 200 Hz data (rate-free gains)

controller:
  ros__parameters:
    space: cartesian
    mode: ifir
    rate_hz: 200.0
    controller_file: controllers/ifir.yaml
    # The paper's protocol evaluates a true step (and sines up to 30 rad/s, beyond 10 rad/s^2):
    # this experiment feeds its references unlimited, so its results stay the paper's. Off
    # here only; the robot-facing default (ros_demo.yaml) keeps the limiter on.
    reference_rate_limit: false

experiment:
  ros__parameters:
    title: "Controllers of cartesian_mimo_mr1 evaluated at the second pose (operating-point shift)"
    case: MIMO M_r1, second pose
    space: cartesian
    controllers: [pid, ifir]
    train: {payload: none, pose: cartesian_train}
    eval: {payload: none, pose: cartesian_offset}
    profiles: [random, trapezoid, bode]
    random: {amplitude: 0.1, w_min: 1.0, w_max: 15.0, n: 10, duration: 6.0}
    trapezoid: {v_max: 0.1, t_ramp: 0.3, t_flat: 0.6, duration: 3.0}
    direction: [1.0, 1.0, 1.0]
    bode: {frequencies: [2.0, 4.0, 8.0, 12.0, 20.0, 30.0], amplitude: 0.1, periods: 3, settle: 1.0}
    # The paper reports this case qualitatively only (Fig. "MIMO away from the training configuration").
    notes:
      - "No payload; pose cartesian_train (and cartesian_offset, 0.15 m or more away, for the operating-point test)."
      - "Probing: PD tracking of a multisine along the six icosahedron axes (evenly spread lines), 10 s each, within a 0.1 m diameter: by default (probe.design: broadband) 24 quasi-logarithmic harmonic lines in [1, 100] rad/s of equal velocity amplitude with Schroeder phases; with --set probe.design=paper the paper's ten equal lines in [1, 10] rad/s."
      - "Measurement noise: white 0.0005 rad/s on dq, as the joint experiments; libfranka's rate limiter on (its default)."
      - "PID: 3x3 symmetric PSD gains (diagonal for SISO per axis), fitted on the 200 Hz data and run at 1 kHz."
      - "Orientation and null space held by a passive PD/damping task in both controllers (core/robot/pose_task.py pose_task_torque)."
