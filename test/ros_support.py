"""Helpers of the multi-process ROS tests: a private DDS domain, node processes, recorders.

Imported by the test_ros_*.py files and the process cases of test_reliability_faults.py (pytest puts
test/ on sys.path); importing it needs rclpy, so a test file asks ``pytest.importorskip('rclpy')``
before it imports this module or a message package.
"""
import signal
import time
from pathlib import Path

import numpy as np
import rclpy

from ifir_ros.core.controllers.spec import ControllerSpec
from ifir_ros.formats.controller_file import save_controller
from ifir_ros.params.schema import write_parameter_file as write_params
from ifir_ros.supervisor import Supervisor, fresh_domain_id, graph_env

__all__ = ['Graph', 'Recorder', 'LockstepDriver', 'ifir_spec', 'save_controller', 'write_params',
           'damps_a_recent_state', 'wait_stopped']


def ifir_spec(kp, ki, ts=0.005, nc=1, extra=()):
    """A PI-like iFIR: H_0 = kp I, H_k = extra[k-1] I, Gamma = ki I (passive when kp > 0, no extra)."""
    taps = [kp] + list(extra)
    H = np.array([t * np.eye(nc) for t in taps])
    return ControllerSpec(kind='ifir', ts=ts, nc=nc, order=len(taps), H=H, Gamma=ki * np.eye(nc),
                          passivity={'certified': bool(kp > 0)})


def damps_a_recent_state(rec, tau, kd, until=None, window=1.0, tol=0.02):
    """Whether ``tau`` is the safe torque -kd dq of a joint velocity the arm had in the ``window``
    [s] of recorded states before wall time ``until`` [s] (default: the newest), to ``tol``
    [rad/s] per joint.

    Not exact: on a loaded machine this test's subscriber lags the bridge, and the samples it had
    not acknowledged die with the stopped or killed bridge, so the controller's last state may be
    newer than any this test recorded.
    """
    end = rec.last_tick() if until is None else round(until * 1000)
    ticks = [k for k in rec.states if end - window * 1000 <= k <= end]
    if not ticks:
        print(f'no state recorded in the {window} s before {end} ms ({len(rec.states)} states, '
              f'last {rec.last_tick() - end} ms from it)')
        return False
    dq = np.array([rec.states[k][1] for k in ticks])
    implied = -np.asarray(tau) / np.asarray(kd)
    miss = np.max(np.abs(dq - implied), axis=1)
    best = int(np.argmin(miss))
    # What a failure shows: how near the closest recorded state came, and when it was.
    print(f'closest state to the one {tau} damps: {miss[best]:.4f} rad/s at {ticks[best] - end} ms '
          f'({len(ticks)} states from {ticks[0] - end} to {ticks[-1] - end} ms)')
    return bool(miss[best] <= tol)


def wait_stopped(proc, timeout=5.0):
    """Wait until every thread of ``proc`` is stopped (after SIGSTOP); returns the wall time [s]
    from which it can publish nothing until it is continued."""
    end = time.monotonic() + timeout
    tasks = Path(f'/proc/{proc.pid}/task')
    while time.monotonic() < end:
        states = [(t / 'stat').read_text().rsplit(')', 1)[1].split()[0] for t in tasks.iterdir()]
        if all(state in 'Tt' for state in states):
            return time.time()
        time.sleep(0.001)
    raise AssertionError(f'process {proc.pid} did not stop within {timeout} s')


class Graph:
    """Node processes in one private domain plus an in-test rclpy node to talk to them."""

    def __init__(self, tmp_path, params_file):
        self.domain = fresh_domain_id()
        self.procs = Supervisor(params_file, env=graph_env(self.domain), log=lambda line: None,
                                log_dir=tmp_path)
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=self.domain)
        self.node = rclpy.create_node('test_driver', context=self.context)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def start(self, name):
        """Start node ``name``; returns its Popen."""
        return self.procs.start(name)

    def log(self, name):
        return self.procs.log_text(name)

    def spin_until(self, predicate, timeout):
        """Spin the test node until predicate() is true; returns whether it became true.

        Raises AssertionError, with the node's log, as soon as a node exits with a nonzero code.
        """
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if predicate():
                return True
            self.executor.spin_once(timeout_sec=0.01)
            died = self.procs.dead(failed_only=True)
            if died is not None:
                raise AssertionError(f'{died[0]} died with {died[1]}:\n{self.log(died[0])}')
        return predicate()

    def spin_for(self, seconds):
        self.spin_until(lambda: False, seconds)

    def stop(self, name):
        """SIGINT node ``name`` (SIGKILL after the grace period); returns its exit code."""
        return self.procs.stop_node(name)

    def kill(self, name):
        """SIGKILL node ``name`` and wait for it; returns its exit code."""
        return self.procs.stop_node(name, sig=signal.SIGKILL)

    def close(self):
        self.procs.stop()
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


class Recorder:
    """Collect joint states (stamp -> (q, dq, tau)) and commands from the graph."""

    def __init__(self, graph, commands=True, topic='franka/joint_states'):
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray
        from ifir_ros.nodes.common import COMMAND_QOS, STATE_QOS
        from rclpy.qos import QoSProfile
        self.graph = graph
        self.states = {}
        # (stamp key, the bridge publisher's sequence number) per state received: realtime stamps
        # are wall time, so two states can share a key, but never a sequence number.
        self.state_seq = []
        self._received = 0.0  # monotonic time of the newest state's arrival
        self.commands = []
        self.sent = []  # wall time [s] each command was published (its DDS source timestamp)
        # Deep queues: on a loaded machine this process may take seconds to catch up with 1 kHz
        # states, and what the middleware already received must not be dropped meanwhile.
        big = QoSProfile(depth=30000, reliability=STATE_QOS.reliability)
        self.state_sub = graph.node.create_subscription(
            JointState, topic, lambda msg, info: self._take(self.state_sub, self._state, msg, info),
            big)
        if commands:
            self.command_sub = graph.node.create_subscription(
                Float64MultiArray, 'effort_controller/commands',
                lambda msg, info: self._take(self.command_sub, self._command, msg, info),
                QoSProfile(depth=6000, reliability=COMMAND_QOS.reliability))

    @staticmethod
    def _take(sub, handle, msg, info):
        """Handle ``msg`` and every message already queued behind it.

        rclpy's executor hands over one message per wait, about 0.2 ms each: a loaded machine
        gives this process too little CPU for that at 1 kHz. Taking the queue in one go (the
        executor's own take call) costs a tenth.
        """
        handle(msg, info)
        with sub.handle:
            while (got := sub.handle.take_message(sub.msg_type, sub.raw)) is not None:
                handle(*got)

    def _state(self, msg, info=None):
        t = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        self._received = time.monotonic()
        if info is not None:
            self.state_seq.append((round(t * 1000), info['publication_sequence_number']))
        self.states[round(t * 1000)] = (np.array(msg.position), np.array(msg.velocity),
                                        np.array(msg.effort), self._received)

    def _command(self, msg, info):
        self.commands.append((time.monotonic(), np.array(msg.data)))
        self.sent.append(info['source_timestamp'] * 1e-9)

    def commands_sent(self, after, before=float('inf')):
        """The commands the controller published between wall times ``after`` and ``before`` [s],
        in publication order.

        The DDS source timestamp, not the order of arrival: on a loaded machine this test's
        subscriber lags, and a sample lost before a node stopped is repaired only once it runs
        again, so what arrives after an event may have been sent before it.
        """
        return [c for (_, c), t in zip(self.commands, self.sent) if after < t < before]

    def wait_for_states(self, until=None, quiet=1.0, timeout=30.0):
        """Spin until the states stamped up to wall time ``until`` [s] have all arrived (or, with
        no ``until``, none for ``quiet`` s: the bridge is gone); returns whether they did.

        On a loaded machine this process can fall seconds behind 1 kHz states: a check of what
        the arm did at a given time first lets the queue drain.
        """
        if until is not None:
            return self.graph.spin_until(lambda: self.last_tick() >= round(until * 1000), timeout)
        return self.graph.spin_until(
            lambda: self.states and time.monotonic() - self._received > quiet, timeout)

    def states_missed(self, since):
        """States of one bridge publisher, stamped from key ``since`` on, that never arrived: the
        holes in their publication sequence numbers."""
        seqs = {n for k, n in self.state_seq if k >= since}
        return max(seqs) - min(seqs) + 1 - len(seqs) if seqs else 0

    def last_tick(self):
        return max(self.states) if self.states else -1

    def series(self):
        """(ticks, q, dq) of the recorded states in tick order."""
        ticks = np.array(sorted(self.states))
        dq = np.array([self.states[k][1] for k in ticks])
        q = np.array([self.states[k][0] for k in ticks])
        return ticks, q, dq


class LockstepDriver:
    """The experiment driver of a lockstep graph: on the state of each period boundary t_k it
    publishes the reference r(t_k) stamped t_k (the controller's reference_lockstep waits for it).

    kind: 'joint' (JointState on reference/joint_velocity), 'twist_stamped' or 'twist'
    (reference/twist).
    """

    def __init__(self, graph, reference, kind, joints=('fr3_joint7',), period_ticks=5):
        from geometry_msgs.msg import Twist, TwistStamped
        from sensor_msgs.msg import JointState
        from ifir_ros.nodes.common import REFERENCE_QOS, STATE_QOS
        self.reference, self.kind, self.joints, self.P = reference, kind, list(joints), period_ticks
        msg_type = {'joint': JointState, 'twist_stamped': TwistStamped, 'twist': Twist}[kind]
        topic = 'reference/joint_velocity' if kind == 'joint' else 'reference/twist'
        self.msg_type = msg_type
        self.pub = graph.node.create_publisher(msg_type, topic, REFERENCE_QOS)
        self.sent = set()
        graph.node.create_subscription(JointState, 'franka/joint_states', self._state, STATE_QOS)

    def _state(self, msg):
        ns = msg.header.stamp.sec * 10 ** 9 + msg.header.stamp.nanosec
        k = round(ns / 1e6)
        if k % self.P:
            return
        # Repeated states (the bridge re-sends while waiting) get the reference again: the first
        # one may have gone out before the controller's subscription was matched.
        self.sent.add(k)
        r = np.asarray(self.reference(k * 1e-3), dtype=float)
        out = self.msg_type()
        if self.kind == 'joint':
            out.header.stamp = msg.header.stamp
            out.name, out.velocity = self.joints, r.tolist()
        else:
            twist = out if self.kind == 'twist' else out.twist
            if self.kind == 'twist_stamped':
                out.header.stamp = msg.header.stamp
            twist.linear.x, twist.linear.y, twist.linear.z = r.tolist()
        self.pub.publish(out)
