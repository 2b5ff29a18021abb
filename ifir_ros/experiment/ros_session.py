"""The ROS session of one evaluation: an rclpy node in the graph's domain that publishes the
reference at every controller period boundary and records the bridge's states and the commands.

Timing of one run, in bridge ticks b (the bridge's published time is b ms; its state b is the
embedded runner's sample b - 1):

* on the state of each period boundary b (b % P == 0, b < n) the session publishes the
  reference r_grid[b + 1] stamped with that state's time (the controller's ``reference_lockstep``
  waits for it; the embedded runner reads the 1 kHz grid at the simulator time b + 1 ms), exactly
  once and only after the reference publisher has matched the controller's subscription and the
  command subscription the controller's publisher (reliable QoS then delivers it). A second copy
  could reach the controller after the tick it was meant for and stand as the next tick's
  reference. Boundary 0 is stamped 1 ns after the state: the controller reads a zero stamp as
  "unstamped", good for whichever tick comes next, so a late copy stamped zero would open tick
  P's gate;
* the controller ticks and commands, the bridge advances P ticks and publishes them;
* states 1..n are recorded (n = duration / 1 ms); an abort arrives on ``franka/error``.
"""
import itertools
import time

import numpy as np

from ifir_ros.core.errors import IfirError

__all__ = ['GraphError', 'DomainTaken', 'abort_tick', 'LockstepSession']

_START_TIMEOUT = 60.0   # [s] wall: node start-up (imports, MJCF compile, certificate) until state 0
_STALL_TIMEOUT = 20.0   # [s] wall: no new state for this long during a run means the graph hangs
_ERROR_GRACE = 0.1      # [s] wall: after the last state, wait this long for a late franka/error
_LOG_TAIL = 1500        # characters of a node's log quoted when the graph fails
_SESSIONS = itertools.count()   # rcl keys a process's rosout publishers by node name: one name per run


class GraphError(IfirError, RuntimeError):
    """The ROS graph of an evaluation failed (a node died, refused its parameters, or hung)."""


class DomainTaken(GraphError):
    """Another graph used the same ROS_DOMAIN_ID during the run (its messages may have mixed in)."""


def abort_tick(effort, received, last):
    """Bridge tick at which the robot aborted, from the recorded states.

    After an abort the bridge sends zero torque and the simulator brakes, so from the next tick
    on the measured joint torque is exactly zero on every joint, while a running controller's
    low-passed torque is never exactly zero once it has moved the arm.

    Parameters
    ----------
    effort : (n + 1, 7) ndarray
        Measured torque per bridge tick [Nm] (row b = tick b).
    received : (n + 1,) bool ndarray
        Which ticks were recorded.
    last : int
        Fallback: the last tick recorded (the abort was at the end of the recording).

    Returns
    -------
    int
    """
    ticks = np.flatnonzero(received)
    zero = np.all(effort[ticks] == 0.0, axis=1)
    moving = np.flatnonzero(~zero)
    if moving.size:
        braked = np.flatnonzero(zero[moving[0]:])
        if braked.size:
            # The last recorded tick before the first braked one (the aborting state itself).
            return int(ticks[moving[0] + braked[0] - 1])
    return int(last)


class LockstepSession:
    """This process's side of one lockstep graph: reference driver and recorder (rclpy node).

    Parameters
    ----------
    domain : int
    setup : setup_config.Setup
    r_grid : (n_grid, nc) ndarray
        The reference on the 1 kHz grid of run time [rad/s or m/s].
    n : int
        1 ms states to record (ticks 1..n).
    period_ticks : int
        P, bridge ticks per controller tick.

    Attributes
    ----------
    q, dq, effort : (n + 1, 7) ndarray
        Recorded joint positions [rad], velocities [rad/s] and applied torques [Nm] (row b = tick b).
    received : (n + 1,) bool ndarray
        Which ticks were recorded.
    commands : list of (7,) ndarray
        The controller's torque commands in arrival order, one per controller tick.
    error : str or None
        The bridge's abort reason, if any.
    last : int
        Highest tick recorded (-1 before the first).
    first_command_wall : float or None
        ``time.monotonic()`` when the first command arrived.
    """

    def __init__(self, domain, setup, r_grid, n, period_ticks):
        import rclpy
        from rclpy.qos import QoSProfile
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray, String
        from ifir_ros.nodes.common import COMMAND_QOS, LATCHED_QOS, STATE_QOS
        self.rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node(f'ifir_experiment_{next(_SESSIONS)}', context=self.context)
        self.executor = _executor(rclpy, self.context)
        self.executor.add_node(self.node)
        self.r_grid, self.n, self.P = r_grid, n, period_ticks
        self.q, self.dq, self.effort = (np.zeros((n + 1, 7)) for _ in range(3))
        self.received = np.zeros(n + 1, bool)
        self.commands = []
        self.error = None
        self.first_command_wall = None
        self._sent = set()      # boundary ticks whose reference went out (each exactly once)
        self._due = []          # (tick, (sec, nanosec)) boundaries waiting for the match
        self._matched = False
        self.last = -1
        self.last_wall = time.monotonic()
        self._make_reference_publisher(setup)
        deep = QoSProfile(depth=1000, reliability=STATE_QOS.reliability)
        self.node.create_subscription(String, 'franka/error', self._on_error, LATCHED_QOS)
        # The applied torque (without gravity) shows the abort: franka/joint_states' effort is tau_J.
        self.node.create_subscription(
            JointState, 'franka_robot_state_broadcaster/desired_joint_states', self._on_state, deep)
        self.cmd_sub = self.node.create_subscription(Float64MultiArray, 'effort_controller/commands',
                                                     self._on_command, QoSProfile(depth=1000,
                                                                   reliability=COMMAND_QOS.reliability))

    def _make_reference_publisher(self, setup):
        from geometry_msgs.msg import Twist, TwistStamped
        from sensor_msgs.msg import JointState
        from ifir_ros.nodes.common import REFERENCE_QOS
        c = setup.controller
        if c['space'] == 'joint':
            self.kind, msg_type, topic = 'joint', JointState, 'reference/joint_velocity'
        else:
            self.kind = 'twist_stamped' if c['reference_stamped'] else 'twist'
            msg_type = TwistStamped if c['reference_stamped'] else Twist
            topic = 'reference/twist'
        self.ref_msg = msg_type()
        if self.kind == 'joint':
            self.ref_msg.name = list(c['joints'])
        self.pub = self.node.create_publisher(msg_type, topic, REFERENCE_QOS)

    # ------------------------------------------------------------- callbacks
    def _on_error(self, msg):
        if msg.data and self.error is None:
            self.error = msg.data

    def _on_command(self, msg):
        if not self.commands:
            self.first_command_wall = time.monotonic()
        self.commands.append(np.array(msg.data))

    def _on_state(self, msg):
        b = round((msg.header.stamp.sec * 10 ** 9 + msg.header.stamp.nanosec) / 1e6)
        if b > self.n:
            return
        if b > 0 and not self.received[b]:
            self.q[b], self.dq[b], self.effort[b] = msg.position, msg.velocity, msg.effort
            self.received[b] = True
            self.last = max(self.last, b)
            self.last_wall = time.monotonic()
        # The bridge re-sends a state while it waits: each boundary is answered once only.
        if b % self.P == 0 and b < self.n and b not in self._sent and not self._braked_seen():
            self._sent.add(b)
            stamp = msg.header.stamp
            # A zero stamp means "unstamped" to the controller (see the module docstring).
            self._due.append((b, (stamp.sec, stamp.nanosec or (1 if stamp.sec == 0 else 0))))
        self.send_due()

    def matched(self):
        """Whether the controller's reference subscription and command publisher are matched."""
        if not self._matched:
            self._matched = (self.pub.get_subscription_count() > 0
                             and self.cmd_sub.get_publisher_count() > 0)
        return self._matched

    def send_due(self):
        """Publish the waiting boundary references once the graph is matched (else keep them)."""
        if not self._due or not self.matched():
            return
        for b, stamp in self._due:
            self._publish_reference(stamp, self.r_grid[min(b + 1, len(self.r_grid) - 1)])
            if b == 0:
                self.last_wall = time.monotonic()
        self._due = []

    def _braked_seen(self):
        """After an abort, drive only until one braked state shows where it happened."""
        return self.error is not None and abort_tick(self.effort, self.received, -1) >= 0

    def _publish_reference(self, stamp, r):
        out = self.ref_msg
        if self.kind == 'joint':
            out.header.stamp.sec, out.header.stamp.nanosec = stamp
            out.velocity = r.tolist()
        else:
            twist = out if self.kind == 'twist' else out.twist
            if self.kind == 'twist_stamped':
                out.header.stamp.sec, out.header.stamp.nanosec = stamp
            twist.linear.x, twist.linear.y, twist.linear.z = (float(v) for v in r)
        self.pub.publish(out)

    # ------------------------------------------------------------- driving
    def finished(self):
        return self.last >= self.n or self._braked_seen()

    def last_tick(self):
        """The run's last tick: the aborting one after an abort, else the last recorded."""
        if self.error is None:
            return self.last
        return abort_tick(self.effort, self.received, self.last)

    def spin(self, supervisor):
        """Spin until every state is in (or the abort is located); raises GraphError on failure."""
        started = time.monotonic()
        while not self.finished():
            self.executor.spin_once(timeout_sec=0.05)
            self.send_due()
            died = supervisor.dead()
            if died is not None:
                raise GraphError(f'{died[0]} exited with code {died[1]} during the evaluation:\n'
                                 f'{_tail(supervisor, died[0])}')
            now = time.monotonic()
            if self.last < 0 and now - started > _START_TIMEOUT:
                raise GraphError(f'no joint state within {_START_TIMEOUT:.0f} s of starting the '
                                 f'graph:\n{_tail(supervisor, "bridge")}\n'
                                 f'{_tail(supervisor, "controller")}')
            if self.last >= 0 and now - self.last_wall > _STALL_TIMEOUT:
                raise GraphError(f'the lockstep graph stalled at tick {self.last}:\n'
                                 f'{_tail(supervisor, "controller")}')
        # An abort on the last ticks is published just after their states: give it a moment.
        end = time.monotonic() + _ERROR_GRACE
        while self.error is None and time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.01)
        crowd = self.foreign()
        if crowd:
            raise DomainTaken(f'ROS domain shared with another graph ({crowd})')

    def foreign(self):
        """Why the domain holds more than this graph (another graph picked the same domain id), or ''."""
        node, topic = self.node, self.pub.topic_name
        counts = {'franka/joint_states publishers': node.count_publishers('franka/joint_states'),
                  'effort_controller/commands publishers':
                      node.count_publishers('effort_controller/commands'),
                  f'{topic} publishers': node.count_publishers(topic),
                  f'{topic} subscribers': node.count_subscribers(topic)}
        return ', '.join(f'{v} {k}' for k, v in counts.items() if v > 1)

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self.rclpy.shutdown(context=self.context)


def _executor(rclpy, context):
    """rclpy's C++ EventsExecutor when present (this process takes every 1 kHz state, where the
    Python SingleThreadedExecutor's per-callback overhead dominates a PID run), else the latter."""
    try:
        from rclpy.experimental import EventsExecutor
    except ImportError:
        return rclpy.executors.SingleThreadedExecutor(context=context)
    return EventsExecutor(context=context)


def _tail(supervisor, name):
    text = supervisor.log_text(name)
    return text[-_LOG_TAIL:] if text else f'(no log at {supervisor.log_path(name)})'
