"""Probe node ``probe``: closed-loop PD tracking of a multisine position reference (the paper's lines or the broadband design).

Ticks at 1 kHz on every ``franka/joint_states`` message (the bridge's lockstep_period_ticks must be
1 in lockstep), publishes ``effort_controller/commands``, records u, y, q, dq, tau into a kill-safe
rosbag2 MCAP directory plus ``probe.npz`` under ``out_dir`` (docs/interfaces.md), logs progress every
10 %, and on completion announces the ``.npz`` path on ``probe/done`` (String, transient local).
After completion it keeps holding the centre pose by PD.

The recording is written by a writer process (`RecordWriter`): the state callback only hands it
samples, so a roll never stalls the 1 kHz loop; the progress lines give the longest callback (CPU
time of the loop thread) and the samples lost to a writer that fell behind. ``franka/error`` is
watched: when the robot aborts mid-record the probe stops exciting (damping only), marks the record
invalid (``meta['invalid']``, which the trainer refuses) and does not announce it.
"""
import sys
import time

from rclpy.node import Node
import numpy as np
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String

from ifir_ros.core.errors import InputError
from ifir_ros.nodes.overrides import declare_overrides
from ifir_ros.nodes.common import (COMMAND_QOS, EXIT_CONFIG, LATCHED_QOS, STATE_QOS, ConfigRefused,
                                   declare_schema, request_stop, run_node,
                                   set_realtime_priority, stamp_to_sec)
from ifir_ros.runtime.probe import ProbeRuntime
from ifir_ros.runtime.recorder_process import RecordWriter
from ifir_ros.runtime.probe_recorder import ProbeRecorder
from ifir_ros.params.nodes import PROBE_SCHEMA, probe_config

__all__ = ['ProbeNode', 'main']

# [s] The loop thread waits at most this long for the GIL held by another thread of the process
# (the middleware's, the writer pipe's feeder); Python's default is 5 ms.
_SWITCH_INTERVAL = 5e-4


def _open_out_dir(out_dir):
    """Check ``out_dir`` the way the writer will use it (an existing file, /proc, unwritable)."""
    try:
        return ProbeRecorder(out_dir)
    except OSError as exc:
        raise ConfigRefused('out_dir', f'cannot record into {out_dir}: {exc.strerror or exc}') from None


class ProbeNode(Node):
    """The probe as a ROS node (see the module docstring)."""

    def __init__(self):
        super().__init__('probe', automatically_declare_parameters_from_overrides=False)
        declare_overrides(self, PROBE_SCHEMA)
        self.values = declare_schema(self, PROBE_SCHEMA)
        try:
            self.probe = ProbeRuntime(probe_config(self.values))
            recorder = _open_out_dir(self.values['out_dir'])
        except InputError as exc:
            raise ConfigRefused(exc.field, exc.message) from None
        self.path, self.npz_path = recorder.path, recorder.npz_path
        try:
            self.writer = RecordWriter(self.path, self.npz_path)
        except OSError as exc:
            raise ConfigRefused('out_dir', f'cannot record into {self.path}: {exc}') from None
        sys.setswitchinterval(_SWITCH_INTERVAL)
        set_realtime_priority(self, self.values['realtime_priority'])
        self.segment_starts = set(int(s) for s in self.probe.segments)
        self.exit_code = 0
        self._last_t = None
        self._next_report = 0.1
        self.announced = False
        self.aborted = None
        self.callback_cpu_max = 0.0
        self.pub_cmd = self.create_publisher(Float64MultiArray, 'effort_controller/commands',
                                             COMMAND_QOS)
        self.pub_done = self.create_publisher(String, 'probe/done', LATCHED_QOS)
        self.create_subscription(JointState, 'franka/joint_states', self.on_state, STATE_QOS)
        self.create_subscription(String, 'franka/error', self.on_robot_error, LATCHED_QOS)
        self.get_logger().info(f"probe ready: {self.values['space']} {self.probe.total / 1000:g} s "
                               f"recorded into {self.path}")

    def on_robot_error(self, msg):
        if not msg.data or self.aborted or self.writer.closing:
            return
        self.aborted = msg.data
        p = self.probe
        self.writer.mark_invalid(f'robot aborted: {msg.data}')
        meta = dict(p.meta(), invalid=f'robot aborted: {msg.data}')
        self.writer.close(meta, p.segments[p.segments < max(p.n, 1)])
        self.get_logger().error(f'robot aborted ({msg.data}) after {p.n / 1000:.1f} s of probing: '
                                f'probing stopped, record marked invalid in {self.npz_path}')

    def on_state(self, msg):
        cpu0 = time.thread_time()
        try:
            self._on_state(msg)
        except Exception as exc:  # noqa: BLE001 - the callback boundary: log, count, damp
            self.get_logger().error(f'state callback failed ({type(exc).__name__}: {exc})',
                                    throttle_duration_sec=1.0)
        finally:
            self.callback_cpu_max = max(self.callback_cpu_max, time.thread_time() - cpu0)

    def _on_state(self, msg):
        t = stamp_to_sec(msg.header.stamp)
        if self._last_t is not None and t <= self._last_t:
            return  # the bridge re-sends a state while it waits (lockstep): count it once
        if len(msg.position) != 7 or len(msg.velocity) != 7:
            self.get_logger().error('joint state without 7 positions and velocities ignored',
                                    throttle_duration_sec=1.0)
            return
        self._last_t = t
        if self.aborted:
            self._damp(np.array(msg.velocity))
            return
        effort = np.array(msg.effort) if len(msg.effort) == 7 else None
        before = self.probe.n
        try:
            tau = self.probe.tick(t, np.array(msg.position), np.array(msg.velocity), effort)
        except InputError as exc:
            self._fail(f'refusing to probe: {exc}')
            return
        if self.probe.n > before:
            self._record(before, tau)
        self.pub_cmd.publish(Float64MultiArray(data=tau.tolist()))
        if self.probe.done and not self.writer.closing:
            p = self.probe
            self.writer.close(p.meta(), p.segments[p.segments < max(p.n, 1)])
        if self.writer.closing and not self.announced:
            self._announce()

    def _damp(self, dq):
        """After an abort: no excitation any more, only the probe's damping of the arm's motion."""
        self.pub_cmd.publish(Float64MultiArray(data=(-self.probe.config.kd * dq).tolist()))

    def _record(self, i, command):
        p = self.probe
        if i in self.segment_starts:
            self.writer.start_segment()
        if i == 0:
            self.writer.set_meta(p.meta())
        self.writer.add(p.t[i], p.u[i], p.y[i], p.q[i], p.dq[i], p.tau[i], command=command)
        if p.progress >= self._next_report:
            self.get_logger().info(
                f'probe {100 * p.progress:.0f} % ({p.n / 1000:.1f} s recorded); longest callback '
                f'{1e3 * self.callback_cpu_max:.2f} ms cpu; {self.writer.lost} samples lost')
            self.callback_cpu_max = 0.0
            self._next_report += 0.1

    def _announce(self):
        result = self.writer.poll()
        if result is None:
            return
        self.announced = True
        kind, text = result
        if kind != 'closed':
            self.get_logger().error(f'recording failed: {text}; nothing announced')
            return
        self.pub_done.publish(String(data=text))
        self.get_logger().info(f'probe done: {self.probe.n} samples in {self.path} and {text} '
                               f'({self.writer.lost} lost)')

    def _fail(self, text):
        self.get_logger().fatal(text)
        self.exit_code = EXIT_CONFIG
        request_stop()

    def destroy_node(self):
        writer = getattr(self, 'writer', None)
        if writer is not None:
            if writer.closing:
                end = time.monotonic() + 10.0
                while writer.poll() is None and time.monotonic() < end:
                    time.sleep(0.05)
            writer.stop()
        super().destroy_node()


def main(args=None):
    run_node(ProbeNode, args)


if __name__ == '__main__':
    main()
