# ros_runner.py - ``ifir_experiment --ros``: the identical experiment, evaluated through the ROS graph
"""Probe -> train -> evaluate where every evaluation runs ``ifir_bridge`` + ``ifir_controller`` as
processes in lockstep and this process drives the reference over ROS topics.

Probing and training are the embedded runner's (`run.prepare_controllers`): they are
offline steps whose result is the controller files, and the embedded probe already drives the same
`ProbeRuntime` the probe node wraps; putting 180 s of 1 kHz probing through the graph would only
add wall time. The evaluation is what the issue asks to run through the graph.

Per (controller, test) a fresh bridge + controller pair starts in its own ROS domain (localhost
discovery) from a generated parameter file, so the simulator, its noise generator and the
controller state start exactly as `run.evaluate` creates them. Timing of one run, in bridge ticks
b (the bridge's published time is b ms; its state b is the embedded runner's sample b - 1):

* on the state of each period boundary b (b % P == 0, b < n) this process publishes the
  reference r_grid[b + 1] stamped with that state's time (the controller's ``reference_lockstep``
  waits for it; the embedded runner reads the 1 kHz grid at the simulator time b + 1 ms), exactly
  once and only after the reference publisher has matched the controller's subscription and the
  command subscription the controller's publisher (reliable QoS then delivers it). A second copy
  could reach the controller after the tick it was meant for and stand as the next tick's
  reference; boundary 0 is stamped 1 ns after the state because the controller reads a zero stamp
  as "unstamped" (good for whichever tick comes next), which made such a copy open tick P's gate;
* the controller ticks and commands, the bridge advances P ticks and publishes them;
* states 1..n are recorded (n = duration / 1 ms); an abort arrives on ``franka/error``.

The result is the same `run.Run` as `run.evaluate` (1 kHz t, r, target, y, error), so
`report.write_report` works unchanged and, without measurement noise, the numbers agree bit for bit.
"""
import itertools
import os
import tempfile
import time

import numpy as np

from ifir_ros.core.robot import kinematics
from ifir_ros.core.errors import IfirError, InputError
from ifir_ros.formats.controller_file import save_controller
from ifir_ros.params.schema import write_parameter_file
from ifir_ros.runtime.clocks import SIM_DT
from ifir_ros.supervisor import Supervisor, fresh_domain_id, graph_env
from ifir_ros.params.nodes import controller_config
from ifir_ros.experiment.run import Outcome, Run, prepare_controllers, profile_tests

__all__ = ['run_experiment_ros', 'evaluate_ros', 'GraphRun', 'graph_sections', 'abort_tick', 'GraphError',
           'DomainTaken']

_START_TIMEOUT = 60.0   # [s] wall: node start-up (imports, MJCF compile, certificate) until state 0
_STALL_TIMEOUT = 20.0   # [s] wall: no new state for this long during a run means the graph hangs
_ERROR_GRACE = 0.1      # [s] wall: after the last state, wait this long for a late franka/error
_ATTEMPTS = 3          # runs of one evaluation when its domain turned out to be shared
_LOG_TAIL = 1500        # characters of a node's log quoted when the graph fails
_SESSIONS = itertools.count()   # rcl keys a process's rosout publishers by node name: one name per run


class GraphError(IfirError, RuntimeError):
    """The ROS graph of an evaluation failed (a node died, refused its parameters, or hung)."""


class DomainTaken(GraphError):
    """Another graph used the same ROS_DOMAIN_ID during the run (its messages may have mixed in)."""


# --------------------------------------------------------------------------------------- parameters
def graph_sections(setup, name, spec, controller_file):
    """Bridge and controller parameters of one evaluation, as `run.evaluate` configures its objects.

    Parameters
    ----------
    setup : run.Setup
    name : str
        Controller name (``pid``, ``ifir``, ``ifir_unconstrained``).
    spec : ControllerSpec
        The controller evaluated; its ``ts`` sets the lockstep period.
    controller_file : str
        Where `spec` was saved (the controller node loads it).

    Returns
    -------
    dict
        ``{'bridge': {...}, 'controller': {...}}`` of validated-type values.
    """
    period_ticks = int(round(spec.ts / SIM_DT))
    phase = setup.phase('eval')
    bridge = dict(setup.bridge)
    bridge.update(time_mode='lockstep', lockstep_period_ticks=period_ticks, payload=phase['payload'],
                  strip_length=float(phase['strip_length']), pose=phase['pose'],
                  seed=int(setup.exp['seed']), realtime_priority=0,
                  publish_twist=False)  # nobody reads it here; saves a Jacobian per tick
    controller = dict(setup.controller)
    controller.update(mode=spec.kind, rate_hz=1.0 / spec.ts, controller_file=str(controller_file),
                      pid_file='', allow_non_passive=(name == 'ifir_unconstrained'),
                      time_mode='lockstep', reference_lockstep=True, realtime_priority=0)
    return {'bridge': bridge, 'controller': controller}


# --------------------------------------------------------------------------------------- abort tick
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


# --------------------------------------------------------------------------------------- one session
class _Session:
    """This process's side of one lockstep graph: reference driver and recorder (rclpy node).

    Parameters
    ----------
    domain : int
    setup : run.Setup
    r_grid : (n_grid, nc) ndarray
        The reference on the 1 kHz grid of run time [rad/s or m/s].
    n : int
        1 ms states to record (ticks 1..n).
    period_ticks : int
        P, bridge ticks per controller tick.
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
        self.last = -1          # highest tick recorded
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


# --------------------------------------------------------------------------------------- evaluation
def evaluate_ros(setup, name, spec, test, work_dir):
    """Run one controller on one test through the ROS graph; returns the same Run as `run.evaluate`.

    Parameters
    ----------
    setup : run.Setup
    name : str
        Controller name.
    spec : ControllerSpec
    test : tuple
        ``(profile, w, duration, reference)`` from `run.profile_tests`.
    work_dir : str
        Where the parameter file, controller file and node logs of this run are written.

    Returns
    -------
    run.Run
        ``extra`` holds ``tau_cmd`` (N, 7) [Nm], the command held during each 1 ms sample, and
        ``wall`` [s]: ``startup`` (finish() called -> first command), ``run``, ``total``.

    Raises
    ------
    GraphError
        A node died, refused its configuration or the graph hung.
    """
    graph_run = GraphRun(setup, name, spec, test, work_dir)
    try:
        return graph_run.finish()
    finally:
        graph_run.close()


class GraphRun:
    """One evaluation's graph, started at construction and driven by `finish`.

    Starting is separate from driving so that the next run's processes can import, build the
    model and discover each other while the current run is driven (`run_experiment_ros` keeps one
    graph ahead); nothing moves before `finish`, because the bridge waits for the first command and
    the controller for this process's first reference.
    """

    def __init__(self, setup, name, spec, test, work_dir):
        self.setup, self.name, self.test = setup, name, test
        n = int(round(test[2] / SIM_DT))
        self.tau = np.arange(n + 2) * SIM_DT
        self.r_grid = test[3](self.tau)
        self.target_grid = setup.model.simulate(self.r_grid, SIM_DT)
        controller_file = os.path.join(work_dir, f'{name}.yaml')
        save_controller(controller_file, spec)
        sections = graph_sections(setup, name, spec, controller_file)
        params = write_parameter_file(os.path.join(work_dir, 'params.yaml'), sections)
        # A fresh domain per evaluation: no stale latched messages of an earlier graph.
        domain = fresh_domain_id()
        self.t_created = time.monotonic()
        self.session = _Session(domain, setup, self.r_grid, n, sections['bridge']['lockstep_period_ticks'])
        self.graph = Supervisor(params, ('bridge', 'controller'), env=graph_env(domain),
                                log=lambda line: None, log_dir=work_dir)
        self._closed = False
        try:
            self.graph.start()
        except OSError as exc:
            self.close()
            raise GraphError(f'cannot start the node processes: {exc}') from None

    def _close_session(self):
        if not self._closed:
            self._closed = True
            self.session.close()

    def close(self):
        """Stop (or reap) the node processes and close this process's ROS context (idempotent)."""
        self._close_session()
        self.graph.stop()

    def finish(self):
        """Drive the run to its end, stop the graph and return the `run.Run`."""
        t0 = time.monotonic()
        session = self.session
        try:
            session.spin(self.graph)
            ran = time.monotonic()
        except BaseException:
            self.close()
            raise
        # The nodes shut down in the background (close() reaps them), overlapping the next run.
        self._close_session()
        self.graph.interrupt()
        first = session.first_command_wall or ran
        wall = {'startup': max(first - t0, 0.0), 'run': ran - max(first, t0),
                'total': time.monotonic() - t0, 'since_start': time.monotonic() - self.t_created}
        m = session.last if session.error is None else abort_tick(session.effort, session.received,
                                                                  session.last)
        return _to_run(self.setup, self.name, self.test, session, m, self.tau, self.r_grid,
                       self.target_grid, wall)


def _to_run(setup, name, test, session, m, tau, r_grid, target_grid, wall):
    """Run of bridge ticks 1..m (embedded samples 0..m-1, grid indices 2..m+1)."""
    profile, w = test[0], test[1]
    ticks = np.arange(1, m + 1)
    if not np.all(session.received[ticks]):
        missing = ticks[~session.received[ticks]]
        raise GraphError(f'{missing.size} joint states missing (first: tick {missing[0]})')
    q, dq = session.q[ticks], session.dq[ticks]
    if setup.exp['space'] == 'joint':
        y = dq[:, list(controller_config(setup.controller).joint_indices)]
    else:
        y = np.array([kinematics.jacobian(q[i])[:3] @ dq[i] for i in range(m)])
    error = session.error
    speed_limit = setup.exp['stability.max_speed']
    if error is None and speed_limit and np.max(np.abs(y)) > speed_limit:
        error = 'speed_limit'
    k = np.minimum(ticks + 1, len(tau) - 1)
    return Run(name, profile, tau[k], r_grid[k], target_grid[k], y, error=error, w=w,
               extra={'tau_cmd': _held_commands(session, m), 'wall': wall})


def _held_commands(session, m):
    """(m, 7) command held during each 1 ms sample: command i covers samples iP .. iP + P - 1."""
    out = np.full((m, 7), np.nan)
    for i, c in enumerate(session.commands):
        lo = i * session.P
        if lo >= m:
            break
        out[lo:lo + session.P] = c
    return out


# --------------------------------------------------------------------------------------- one experiment
def run_experiment_ros(setup, out_dir, say=print, cache=None):
    """Probe, train (as the embedded runner) and evaluate through the ROS graph; returns run.Outcome.

    Parameters
    ----------
    setup : run.Setup
    out_dir : str
    say : callable(str)
        Progress lines.
    cache : dict, optional
        Reuses probe + training across experiments with an identical training setup.

    Returns
    -------
    run.Outcome
        ``wall`` adds ``ros_startup_and_teardown`` and ``ros_real_time_factor``.
    """
    t0 = time.perf_counter()
    data, specs, training, wall = prepare_controllers(setup, out_dir, say, cache)
    for name in setup.exp['controllers']:
        if name not in specs:
            raise InputError('controllers', f'{name!r} was not trained (add it to trainer baselines)')
    runs = _evaluate_all(setup, specs, say)
    t_eval = time.perf_counter() - t0 - wall['probe_and_train']
    simulated = sum(len(r.y) for r in runs) * SIM_DT
    wall['evaluate'] = t_eval
    wall['ros_real_time_factor'] = simulated / max(t_eval, 1e-9)
    wall['total'] = time.perf_counter() - t0
    say(f'ros evaluation: {len(runs)} graph runs, {simulated:.1f} s simulated in {t_eval:.1f} s wall '
        f'(real-time factor {wall["ros_real_time_factor"]:.2f})')
    return Outcome(setup, data, specs, training, runs, wall)


def _evaluate_all(setup, specs, say):
    """Every (test, controller) through its own graph, the next graph starting during the current run."""
    tests = profile_tests(setup)
    names = setup.exp['controllers']
    jobs = [(i, test, name) for i, test in enumerate(tests) for name in names]
    runs = []
    with tempfile.TemporaryDirectory(prefix='ifir_ros_eval_') as tmp:
        def start(job, retry=0):
            i, test, name = job
            work = os.path.join(tmp, f'{i}_{name}_{retry}')
            os.makedirs(work)
            return GraphRun(setup, name, specs[name], test, work)

        live = []     # every graph started, so that a failure stops all of them
        try:
            for j, (i, test, name) in enumerate(jobs):
                if j == 0:
                    live.append(start(jobs[0]))
                if j + 1 < len(jobs):
                    live.append(start(jobs[j + 1]))
                runs.append(_finish(live, j, start, jobs[j], say))
                if j:
                    live[j - 1].close()
                if name == names[-1]:
                    say(_progress_line(i, tests, runs[-len(names):]))
        finally:
            for graph_run in live:
                graph_run.close()
    return runs


def _finish(live, j, start, job, say):
    """Drive graph j; a run whose domain turned out to be shared is repeated in a fresh domain."""
    for attempt in range(_ATTEMPTS):
        try:
            return live[j].finish()
        except DomainTaken as exc:
            if attempt + 1 == _ATTEMPTS:
                raise
            say(f'{job[2]} on test {job[0] + 1}: {exc}; running it again in another domain')
            live[j].close()
            live[j] = start(job, retry=attempt + 1)


def _progress_line(i, tests, runs):
    test = tests[i]
    return (f'evaluate {i + 1}/{len(tests)} (ros): {test[0]}' + (f' w={test[1]:g} rad/s' if test[1] else '') +
            ''.join(f'  {r.controller}: ' + ('unstable (' + r.error + ')' if not r.stable else
                                             f'nrmse {r.nrmse:.3f}') +
                    f' [{r.extra["wall"]["startup"]:.1f}+{r.extra["wall"]["run"]:.1f} s]' for r in runs))
