"""Bridge node ``bridge``: runs `Fr3Sim` at 1 kHz and presents the franka_ros2 interface.

Publishes every tick ``franka/joint_states`` (JointState; effort is tau_J, the measured joint
torque including gravity, as franka_hardware's) and
``franka_robot_state_broadcaster/desired_joint_states`` (effort: the applied torque without
gravity, franka's tau_J_d); at about 30 Hz ``/joint_states`` (a copy, as franka_ros2's merged one)
and ``franka_robot_state_broadcaster/current_pose`` (PoseStamped, flange in ``base``); once,
transient local, ``robot_description`` (URDF of `sim_bridge.urdf`); ``franka/ee_twist``
(TwistStamped, flange twist in the base frame), ``franka/error`` (String, transient local, '' when
OK) and ``diagnostics``. Subscribes ``effort_controller/commands`` (Float64MultiArray, 7 torques
without gravity; invalid messages dropped, last valid held). Services ``~/reset`` (to the ``pose``
parameter) and ``~/recover``.

Diagnostics (``bridge`` status, about 1 Hz): level ERROR while aborted, WARN when the window's
timing is degraded or commands were dropped in it, else OK (`ifir_ros.nodes.bridge_status`); one
key per value: ticks, commands, ``dropped.<reason>``, error, simulated time, real-time factor and,
in realtime, per-window p50/p99/max of the tick period error, the command inter-arrival error and
the state-publish -> command-arrival latency [s], and ``overruns`` / ``skipped_ticks``: the times
the bridge itself woke more than half a command timeout (at most 0.1 s) late (its host paused it)
and the ticks it skipped then instead of racing through them (a real control box does not pause
with the controller's PC, so that pause is not charged to the controller as communication loss).

Time: ``realtime`` paces the ticks to the monotonic wall clock and stamps every message with the
node's clock (wall time, as a robot driver does), with no ``/clock``; ``lockstep`` advances
``lockstep_period_ticks`` ticks per received command (strict ping-pong, deterministic), stamps with
simulated time and publishes it on ``/clock`` (the controller then follows it with
``use_sim_time``). Simulated time never goes backwards: after ``~/reset`` it continues from the
next period boundary.
"""
from copy import copy
import time

import numpy as np
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, TwistStamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import Trigger

from ifir_ros.core.errors import InputError
from ifir_ros.nodes.common import (CLOCK_QOS, COMMAND_QOS, DIAGNOSTICS_QOS, JOINT_NAMES, LATCHED_QOS,
                                   STATE_QOS, ConfigRefused, declare_schema, diagnostic_array,
                                   run_node, running, sec_to_stamp, set_realtime_priority)
from ifir_ros.nodes.bridge_status import WindowStats, diagnostic_level
from ifir_ros.runtime.bridge import BridgeCore
from ifir_ros.runtime.lockstep import initial_state
from ifir_ros.runtime.clocks import SIM_DT, next_boundary
from ifir_ros.params.nodes import BRIDGE_SCHEMA, sim_kwargs

__all__ = ['BridgeNode', 'rotation_to_quaternion', 'main']

_DIAG_PERIOD = 1.0      # [s] wall time between diagnostics
_REPUBLISH = 0.5        # [s] lockstep: re-send the waiting state so a late controller gets it
# [s] realtime: the longest lateness the bridge catches up by racing through ticks; beyond it (or
# beyond half the command timeout, whichever is less) the bridge was paused itself (_spin_realtime).
_MAX_RACE = 0.1
_SLEEP_MARGIN = 3e-4    # [s] realtime: stop spinning this long before a tick, then sleep exactly
_SLOW_TICKS = 33        # /joint_states and current_pose every 33rd tick: franka_ros2's 30 Hz copy


def rotation_to_quaternion(R):
    """(x, y, z, w) unit quaternion of a rotation matrix (3, 3) (Shepperd: from its largest
    diagonal term, so a half-turn, where w = 0, keeps the signs of x, y, z right)."""
    R = np.asarray(R, dtype=float)
    trace = R[0, 0] + R[1, 1] + R[2, 2]
    k = int(np.argmax([trace, R[0, 0], R[1, 1], R[2, 2]]))
    if k == 0:
        s = 2.0 * np.sqrt(1.0 + trace)
        return ((R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, s / 4)
    i, j, m = {1: (0, 1, 2), 2: (1, 2, 0), 3: (2, 0, 1)}[k]
    s = 2.0 * np.sqrt(1.0 + R[i, i] - R[j, j] - R[m, m])
    out = np.empty(4)
    out[i], out[j], out[m] = s / 4, (R[j, i] + R[i, j]) / s, (R[m, i] + R[i, m]) / s
    out[3] = (R[m, j] - R[j, m]) / s
    return tuple(out)


class BridgeNode(Node):
    """The simulated robot as a ROS node (see the module docstring)."""

    def __init__(self):
        super().__init__('bridge', automatically_declare_parameters_from_overrides=True)
        self.values = v = declare_schema(self, BRIDGE_SCHEMA)
        from sim_bridge import Fr3Sim  # mujoco only once the parameters are known to be good
        try:
            self.sim = Fr3Sim(**sim_kwargs(v), pose=v['pose'])
            self.core = BridgeCore(self.sim, v['time_mode'], v['command_timeout'])
        except InputError as exc:
            raise ConfigRefused(exc.field, exc.message) from None
        self.lockstep = v['time_mode'] == 'lockstep'
        self.callback_errors = 0
        self._last_drop_log = -1e9
        self.command_publishers = 0
        self._brakes_said = None
        self.period_ticks = v['lockstep_period_ticks']
        # Nominal command period (lockstep_period_ticks also names the controller rate in realtime).
        self.command_period = self.period_ticks * SIM_DT
        self._create_interfaces(v)
        self._init_timing()
        self.state = initial_state(self.sim)
        # Published time starts at 0 on the first state, a period boundary (the controller ticks
        # on states whose index completes a period, as the embedded runner does on its first).
        self._t_offset = -float(self.state.t)
        self._error_sent = None
        self._publish_error()
        if not self.lockstep:
            set_realtime_priority(self, v['realtime_priority'])
        self.get_logger().info(f"bridge ready: {v['time_mode']}, payload {v['payload']}, "
                               f"pose {v['pose']}")
        self._log_brakes()

    def _create_interfaces(self, v):
        from sim_bridge.urdf import BASE_FRAME, fr3_urdf
        depth = max(10, 2 * self.period_ticks)
        self.pub_state = self.create_publisher(JointState, 'franka/joint_states',
                                               _depth(STATE_QOS, depth))
        self.pub_desired = self.create_publisher(
            JointState, 'franka_robot_state_broadcaster/desired_joint_states',
            _depth(STATE_QOS, depth))
        self.pub_joint_states = self.create_publisher(JointState, '/joint_states', STATE_QOS)
        self.pub_pose = self.create_publisher(PoseStamped,
                                              'franka_robot_state_broadcaster/current_pose',
                                              STATE_QOS)
        self.pub_description = self.create_publisher(String, 'robot_description', LATCHED_QOS)
        self.pub_description.publish(String(data=fr3_urdf()))
        # Simulated time exists only in lockstep; in realtime the node's (wall) clock is the time.
        self.pub_clock = (self.create_publisher(Clock, '/clock', CLOCK_QOS) if self.lockstep
                          else None)
        self.pub_twist = (self.create_publisher(TwistStamped, 'franka/ee_twist', STATE_QOS)
                          if v['publish_twist'] else None)
        self.pub_error = self.create_publisher(String, 'franka/error', LATCHED_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, 'diagnostics', DIAGNOSTICS_QOS)
        # A deep reader queue: a stalled process must not lose commands (only the newest acts).
        self.sub_command = self.create_subscription(Float64MultiArray, 'effort_controller/commands',
                                                    self.on_command, _depth(COMMAND_QOS, 100))
        self.create_service(Trigger, '~/reset', self.on_reset)
        self.create_service(Trigger, '~/recover', self.on_recover)
        # Messages reused every tick (allocation is a noticeable part of a 1 ms budget in Python).
        self._msg = JointState(name=list(JOINT_NAMES))
        self._desired = JointState(name=list(JOINT_NAMES))
        self._clock_msg = Clock()
        self._twist = TwistStamped()
        self._twist.header.frame_id = BASE_FRAME
        self._pose = PoseStamped()
        self._pose.header.frame_id = BASE_FRAME

    def _init_timing(self):
        # Realtime timing seen by the robot side: tick period error, command inter-arrival error
        # (the controller's jitter as the robot feels it) and state publish -> command arrival.
        self.stats = {'period_error': WindowStats('period_error'),
                      'command_jitter': WindowStats('command_jitter'),
                      'latency': WindowStats('latency')}
        self._last_tick_wall = None
        # Realtime: times the bridge itself was paused (woke later than _spin_realtime lets it
        # race) and the ticks it skipped then.
        self.overruns = 0
        self.skipped_ticks = 0
        self._overruns_before = 0
        self._last_publish_wall = None
        self._last_command_wall = None
        self._wall0 = time.monotonic()
        self._sim_t0 = 0.0
        self._last_diag = self._wall0
        self._window_wall0, self._window_sim0 = self._wall0, 0.0
        self._dropped_before = 0

    # ----------------------------------------------------------------- messages
    def on_command(self, msg):
        """Take one command; nothing a message carries may raise out of here (the robot's process)."""
        try:
            self._take_command(msg)
        except Exception as exc:  # noqa: BLE001 - the callback boundary: log, count, hold
            self.callback_errors += 1
            self.get_logger().error(f'command callback failed ({type(exc).__name__}: {exc}); '
                                    'holding the last valid command', throttle_duration_sec=1.0)

    def _take_command(self, msg):
        now = time.monotonic()
        if not self.core.on_command(msg.data):
            # A flood of bad messages must cost little per message: the good commands queue
            # behind them. Logged at most once a second, formatted only then; not a command for
            # the timing statistics.
            if now - self._last_drop_log >= 1.0:
                self._last_drop_log = now
                self.get_logger().error(
                    f'dropped command ({self.core.last_drop_reason}, {len(msg.data)} values); '
                    f'holding the last valid one; dropped so far {self.core.dropped}')
            return
        self._log_brakes()
        if self._last_publish_wall is not None and not self.lockstep:
            self.stats['latency'].add(now - self._last_publish_wall)
            if self._last_command_wall is not None:
                self.stats['command_jitter'].add(now - self._last_command_wall)
        self._last_command_wall = now

    def on_reset(self, request, response):
        try:
            self.core.reset(self.values['pose'])
        except InputError as exc:
            response.success, response.message = False, str(exc)
            return response
        # Published time stays monotonic: it continues from the next period boundary.
        boundary = next_boundary(self.now_sim(), self.period_ticks)
        self.state = initial_state(self.sim)
        self._t_offset = boundary - float(self.state.t)
        self.publish_state()
        self._publish_error()
        self._log_brakes()
        response.success, response.message = True, f"reset to {self.values['pose']}"
        return response

    def on_recover(self, request, response):
        was = self.core.error
        self.core.recover()
        self._publish_error()
        self._log_brakes()
        response.success = self.core.error is None
        response.message = f'recovered from {was}' if was else 'no error'
        return response

    def now_sim(self):
        """Published (monotonic) simulated time of the current state [s]."""
        return self._t_offset + float(self.state.t)

    def _stamp(self, stamp):
        """Fill ``stamp``: simulated time in lockstep, the node's (wall) clock in realtime."""
        if self.lockstep:
            return sec_to_stamp(stamp, self.now_sim())
        ns = self.get_clock().now().nanoseconds
        stamp.sec, stamp.nanosec = ns // 1_000_000_000, ns % 1_000_000_000
        return stamp

    def publish_state(self):
        msg, s = self._msg, self.state
        self._stamp(msg.header.stamp)
        msg.position, msg.velocity = s.q.tolist(), s.dq.tolist()
        msg.effort = _measured_torque(s).tolist()
        self.pub_state.publish(msg)
        self._last_publish_wall = time.monotonic()
        desired = self._desired
        desired.header.stamp = msg.header.stamp
        desired.position, desired.velocity = msg.position, msg.velocity
        desired.effort = s.tau.tolist()
        self.pub_desired.publish(desired)
        if self.pub_clock is not None:
            self._clock_msg.clock = msg.header.stamp
            self.pub_clock.publish(self._clock_msg)
        if self.pub_twist is not None:
            tw = self._twist
            tw.header.stamp = msg.header.stamp
            v = (self.sim.jacobian() @ s.dq).tolist()
            lin, ang = tw.twist.linear, tw.twist.angular
            lin.x, lin.y, lin.z, ang.x, ang.y, ang.z = v
            self.pub_twist.publish(tw)

    def _publish_slow(self, msg):
        """The 30 Hz topics: ``/joint_states`` and the flange pose."""
        self.pub_joint_states.publish(msg)
        pose = self.sim.flange_pose()
        p = self._pose
        p.header.stamp = msg.header.stamp
        pos, ori = p.pose.position, p.pose.orientation
        pos.x, pos.y, pos.z = (float(v) for v in pose[:3, 3])
        ori.x, ori.y, ori.z, ori.w = (float(v) for v in rotation_to_quaternion(pose[:3, :3]))
        self.pub_pose.publish(p)

    def _log_brakes(self):
        """Log the brakes once per change (the robot's own brakes, not the abort's: that is logged
        as the abort)."""
        held = self.core.brakes_engaged and self.core.error is None
        if held != self._brakes_said:
            self._brakes_said = held
            self.get_logger().info('brakes engaged until the first valid command' if held
                                   else 'brakes released: a valid command arrived')

    def _count_command_publishers(self):
        """Publishers on the command topic (its resolved name), logged once per change: two
        controllers commanding one robot fight, and the topic alone would not show it."""
        topic = self.sub_command.topic_name
        n = self.count_publishers(topic)
        # One call site per severity: rclpy refuses a call site that changes its severity.
        if n != self.command_publishers and n > 1:
            self.get_logger().warning(f'{n} publisher(s) on {topic}: more than one node commands '
                                      'the robot, which takes whichever command came last')
        elif n != self.command_publishers:
            self.get_logger().info(f'{n} publisher(s) on {topic}')
        self.command_publishers = n
        return n

    def _publish_error(self):
        err = self.core.error or ''
        if err != self._error_sent:
            self.pub_error.publish(String(data=err))
            self._error_sent = err
            if err:
                self.get_logger().error(f'robot aborted: {err} (call ~/recover)')

    def tick(self):
        """One simulator step with the held command, then publish its state."""
        self.state = self.core.tick()
        self.publish_state()
        if self.core.ticks % _SLOW_TICKS == 0:
            self._publish_slow(self._msg)
        self._publish_error()

    def publish_diagnostics(self):
        wall, sim_now = time.monotonic(), self.now_sim()
        d = self.core.diagnostics()
        d.update(self.stats['period_error'].summary(SIM_DT))
        d.update(self.stats['command_jitter'].summary(self.command_period))
        d.update(self.stats['latency'].summary())
        d['real_time_factor'] = (sim_now - self._sim_t0) / max(wall - self._wall0, 1e-9)
        if not self.lockstep:
            d['window_real_time_factor'] = ((sim_now - self._window_sim0)
                                            / max(wall - self._window_wall0, 1e-9))
        d['sim_time'] = sim_now
        d['command_publishers'] = self._count_command_publishers()
        if not self.lockstep:
            d['overruns'] = self.overruns
            d['skipped_ticks'] = self.skipped_ticks
        dropped = sum(self.core.dropped.values())
        level, message = diagnostic_level(d, self.core.error, dropped - self._dropped_before,
                                          self.command_period, not self.lockstep,
                                          self.overruns - self._overruns_before,
                                          d['command_publishers'])
        self._dropped_before = dropped
        self._overruns_before = self.overruns
        msg = diagnostic_array(self, 'bridge', d, level, message)
        self._stamp(msg.header.stamp)
        self.pub_diag.publish(msg)
        self._last_diag = self._window_wall0 = wall
        self._window_sim0 = sim_now


def _measured_torque(state):
    """tau_J: the applied torque plus the gravity torque the robot compensates (franka_hardware's
    ``effort``); the applied torque itself where the simulator offers no tau_J."""
    tau_j = getattr(state, 'tau_J', None)
    return state.tau if tau_j is None else tau_j


def _depth(qos, depth):
    q = copy(qos)
    q.depth = depth
    return q


def spin_bridge(node, executor):
    """The bridge's own loop: realtime pacing or lockstep ping-pong, callbacks in between."""
    node._wall0 = node._window_wall0 = time.monotonic()
    node._sim_t0 = node._window_sim0 = node.now_sim()
    if node.lockstep:
        _spin_lockstep(node, executor)
    else:
        _spin_realtime(node, executor)


def _spin_guarded(node, executor, timeout_sec):
    """executor.spin_once that logs and counts what a callback raised instead of ending the loop."""
    try:
        executor.spin_once(timeout_sec=timeout_sec)
    except (KeyboardInterrupt, ExternalShutdownException):
        raise
    except Exception as exc:  # noqa: BLE001 - the robot's loop must outlive any one callback
        node.callback_errors += 1
        node.get_logger().error(f'callback failed ({type(exc).__name__}: {exc}); the loop goes on',
                                throttle_duration_sec=1.0)


def _spin_realtime(node, executor):
    node.publish_state()
    deadline = time.monotonic()
    while running():
        deadline += SIM_DT
        _wait_until(node, executor, deadline)
        now = time.monotonic()
        late = now - deadline
        if late > min(_MAX_RACE, 0.5 * node.core.command_timeout):
            # The simulated robot itself slept through this (its host paused: SIGSTOP, a
            # hypervisor stall). An FR3's control box does not pause with the controller's PC, and
            # racing through the missed ticks would charge the pause to the controller, whose
            # commands cannot arrive during the race, and would run the held command open loop for
            # as long; so the ticks are skipped and counted. A pause of the controller alone still
            # finds the robot on time and aborts.
            node.overruns += 1
            node.skipped_ticks += int(late / SIM_DT)
            deadline = now
        if node._last_tick_wall is not None:
            node.stats['period_error'].add(now - node._last_tick_wall)
        node._last_tick_wall = now
        node.tick()
        if now - node._last_diag >= _DIAG_PERIOD:
            node.publish_diagnostics()


def _wait_until(node, executor, deadline):
    while True:
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            # Late (catching up): still take what arrived, or back-to-back catch-up ticks would
            # starve the command callback and trip the communication-loss check.
            _spin_guarded(node, executor, 1e-4)
            return
        if remaining > _SLEEP_MARGIN:
            _spin_guarded(node, executor, remaining - _SLEEP_MARGIN)
        else:
            time.sleep(remaining)


def _spin_lockstep(node, executor):
    node.publish_state()
    waited_since = time.monotonic()
    while running():
        if node.core.ready_to_advance(node.period_ticks):
            node.tick()
            waited_since = time.monotonic()
            continue
        _spin_guarded(node, executor, 0.05)
        now = time.monotonic()
        if not node.core.ready_to_advance(node.period_ticks) and now - waited_since > _REPUBLISH:
            node.publish_state()
            waited_since = now
        if now - node._last_diag >= _DIAG_PERIOD:
            node.publish_diagnostics()


def main(args=None):
    run_node(BridgeNode, args, spin=spin_bridge)


if __name__ == '__main__':
    main()
