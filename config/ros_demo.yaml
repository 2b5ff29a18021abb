# Example parameter file for the ROS node graph (every node; see README "ROS 2 nodes").
#   ifir_launch config/ros_demo.yaml --nodes bridge,probe,trainer   # probe 3 min, then train
#   ifir_launch config/ros_demo.yaml --nodes bridge,controller      # run the trained controller
# or node by node: ros2 run ifir_ros ifir_bridge --ros-args --params-file config/ros_demo.yaml
# The probe and the controller both command the robot: never run them at the same time.
# Discovery stays on this machine (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, set by ifir_launch).
bridge:
  ros__parameters:
    time_mode: realtime          # realtime (paced like the robot) | lockstep (deterministic, fast)
    lockstep_period_ticks: 5     # lockstep: 1 ms ticks per command (5: 200 Hz controller, 1: probe)
    payload: strip               # none | strip | rigid
    pose: joint_space            # start pose and the pose of ~/reset
    strip_length: 1.0
    command_timeout: 0.020       # realtime: communication loss after 20 ms without a command
    dq_noise_std: 0.0005
    seed: 0
    publish_twist: true
    realtime_priority: 0         # realtime: SCHED_FIFO priority (e.g. 50; needs CAP_SYS_NICE)

probe:
  ros__parameters:
    space: joint
    joints: [fr3_joint7]
    duration: 180.0              # 3 min as the paper (Cartesian: 60)
    n_sines: 10                  # design: paper only (its ten lines in [1, 10] rad/s); the
    w_min: 1.0                   # default design, broadband, takes its lines from
    w_max: 10.0                  # broadband_lines, broadband_w_min and broadband_w_max
    out_dir: probe_data          # rosbag2 MCAP directory + probe_data/probe.npz (must not exist)

trainer:
  ros__parameters:
    ts: 0.005
    order: 500
    reference_model: {kind: first_order, tau: 0.05}
    passivity: {enforce: true, eps: 1.0e-4}
    baselines: [pid]
    data: probe_data/probe.npz   # what ~/train uses (probe/done overrides it)
    out_dir: controllers
    train_on_probe_done: true

controller:
  ros__parameters:
    mode: ifir                   # ifir | pid | hold
    controller_file: controllers/ifir.yaml
    rate_hz: 200.0
    time_mode: realtime          # must match the bridge
    space: joint                 # joint | cartesian
    joints: [fr3_joint7]
    allow_non_passive: false
    reference_stamped: true      # reference/twist is TwistStamped (false: Twist)
    reference_timeout: 0.5
    reference_rate_limit: true   # reference acceleration <= reference_accel_limit (10 rad/s^2)
    # reference_limit: [rad/s] per joint, default DQ_MAX / 2 (joint 7: 2.63); beyond: refused
    state_timeout: 0.01
    diagnostics_period: 1.0
    realtime_priority: 0
