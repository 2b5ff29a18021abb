# Probed and retrained on the 57 cm strip (paper Sec. V-C, Table I row "Dynamics change
# (with retraining)").
# One file for every node: --ros-args --params-file config/joint_retrained.yaml
bridge:
  ros__parameters:
    time_mode: lockstep
    lockstep_period_ticks: 5
    payload: strip
    pose: joint_space
    plant: calibrated              # the effects and plate of config/plant/calibrated.yaml (docs/plant.md);
                                   # plant: ideal gives the rigid, delay-free plant with the strip below
    strip_length: 0.57
    strip_width: 0.030
    strip_thickness: 0.003
    strip_damping_ratio: 0.01      # beech material damping 0.5-1 % (fr3.md)
    strip_segments: 10
    dq_noise_std: 0.0005           # rad/s, white; the FR3 publishes a filtered derivative of q
    seed: 0

probe:
  ros__parameters:
    space: joint
    joints: [fr3_joint7]
    duration: 180.0                # 3 min as the paper
    n_sines: 10                    # design: paper only (its ten lines in [1, 10] rad/s); the
    w_min: 1.0                     # default design, broadband, takes its lines from broadband_lines,
    w_max: 10.0                    # broadband_w_min and broadband_w_max instead
    out_dir: probe_data

trainer:
  ros__parameters:
    ts: 0.005                      # iFIR at 200 Hz
    order: 500
    reference_model: {kind: first_order, tau: 0.05}
    # grid_M is only the exchange method's starting grid (the certificate covers all of [0, pi]
    # whatever it is). rho0 scales the QP's box |H_k| <= rho0 rho^k, which must not bind: in the
    # trained joint controllers |H_k| / rho^k stays below 13 Nm s/rad (Cartesian configs need 1e4).
    passivity: {enforce: true, grid_M: 1000, rho0: 1000.0, rho: 0.995}
    baselines: [pid]
    pid: {ts: 0.001, fit_ts: 0.005} # runs at 1 kHz on full-rate measurements, as the paper; gains
                                   # fitted on the same 200 Hz data as the iFIR (rate-free gains)

controller:
  ros__parameters:
    space: joint
    joints: [fr3_joint7]
    mode: ifir
    rate_hz: 200.0
    controller_file: controllers/ifir.yaml
    # The paper's protocol evaluates a true step (and sines up to 30 rad/s, beyond 10 rad/s^2):
    # this experiment feeds its references unlimited, so its results stay the paper's. Off
    # here only; the robot-facing default (ros_demo.yaml) keeps the limiter on.
    reference_rate_limit: false

experiment:
  ros__parameters:
    title: "Probed and retrained on the 57 cm strip"
    case: dynamics change (with retraining)
    space: joint
    controllers: [pid, ifir]
    train: {payload: strip, strip_length: 0.57, pose: joint_space}
    eval: {payload: strip, strip_length: 0.57, pose: joint_space}
    profiles: [step, bode]
    step: {amplitude: 1.0, t0: 0.2, duration: 2.5}
    bode: {frequencies: [1.0, 2.0, 4.0, 8.0, 12.0, 20.0, 30.0], amplitude: 1.0, periods: 3, settle: 1.0}
    paper: {profiles: [step], pid: [0.093], ifir: [0.096], improvement_pct: [-3.2]}
    notes:
      - "Strip under plant: ideal (the bridge parameters above): 30 x 3 mm beech (E 11.9 GPa, 720 kg/m^3), the example of fr3.md, wide face vertical; first mode 1.97 Hz (1.00 m) and 6.08 Hz (0.57 m) by Euler-Bernoulli, 10-segment hinge chain (-0.5 %). Under plant: calibrated the plate's width, thickness, damping and mount are those of config/plant/calibrated.yaml (the simulated plant line above)."
      - "Strip damping ratio 1 % (beech material damping 0.5-1 %); joint 7 friction, damping and armature from fr3.md."
      - "Measurement noise: white 0.0005 rad/s on dq (no official FR3 figure); libfranka's rate limiter on (its default)."
      - "PID: fitted on the same 200 Hz data as the iFIR and run at 1 kHz on full-rate measurements (pid.fit_ts)."
      - "Passive iFIR: eps by the trainer's rule (passivity.eps_rule predicted: of 0.5, 1, 2 and 4 times the VRFT PID's certified margin on F, the one whose passive iFIR the probe data predict to track a step best)."
