"""Timing of the bridge + controller process graph (prints figures, asserts nothing).

Realtime run (``--duration`` s, default 60), all timing taken by the bridge on its monotonic
clock and reported per ~1 s diagnostics window: tick period error |T - 1 ms|, controller command
inter-arrival error |T - 5 ms| (the controller's jitter as the robot sees it), state publish ->
command arrival latency (controller compute plus both transports); the controller's own rate and
tick jitter; messages lost (joint states the bridge published between two of its diagnostics
messages that this third subscriber did not receive; commands the controller published minus
those the bridge received). Lockstep run (``--lockstep-duration`` s):
real-time factor from the bridge's simulated time over wall time.
Targets: bridge p99 period error <= 0.5 ms, controller p99 jitter <= 1 ms, latency p99
<= 1 ms, zero lost, lockstep >= 3x real time.

    .venv/bin/python bench/graph_timing.py [--duration 60] [--lockstep-duration 10] [--priority 0]
"""
import argparse
import os
import re
import tempfile
import time
from pathlib import Path

import numpy as np

from ifir_ros.core.controllers.spec import ControllerSpec
from ifir_ros.formats.controller_file import save_controller
from ifir_ros.params.schema import write_parameter_file
from ifir_ros.runtime.os_priority import steal_seconds  # noqa: F401 (faults.py, soak.py use it from here)
from ifir_ros.supervisor import Supervisor, fresh_domain_id, graph_env

STOP_GRACE = 10.0   # [s] a node's clean shutdown (its last log line is read) before SIGKILL


def stamp_ns(stamp):
    """A ``builtin_interfaces/Time`` as integer nanoseconds."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def states_lost(state_ns, hist):
    """(states lost, states published): joint states the bridge published between the first and
    the last diagnostics message of ``hist`` that this subscriber never received.

    The bridge stamps each diagnostics message on its state clock right after the state of the
    same tick, so exactly ``ticks + 1`` states carry a stamp at or before it (the first state is
    published before the first tick; no ``~/reset`` may fall inside ``hist``). Between two such
    markers it published the difference of their ``ticks``, and those states are told apart by
    their stamps, whatever the clock: counting stamps, not inferring ticks from them, because
    realtime stamps are wall time with jitter, where two states can fall in one millisecond.
    """
    (_, first, d0), (_, last, d1) = hist[0], hist[-1]
    published = int(last['ticks']) - int(first['ticks'])
    stamps = np.unique(np.asarray(state_ns, dtype=np.int64))  # lockstep re-sends count once
    received = int(np.count_nonzero((stamps > d0) & (stamps <= d1)))
    return published - received, published


def _params(tmp, time_mode, priority=0):
    ctrl = tmp / 'pi.yaml'
    save_controller(ctrl, ControllerSpec(kind='ifir', ts=0.005, nc=1, order=1, H=np.array([[[0.5]]]),
                                         Gamma=np.array([[5.0]]), passivity={'certified': True}))
    return write_parameter_file(tmp / f'{time_mode}.yaml', {
        'bridge': {'time_mode': time_mode, 'pose': 'joint_space', 'realtime_priority': priority},
        'controller': {'time_mode': time_mode, 'realtime_priority': priority,
                       'controller_file': str(ctrl)}})


class Listener:
    """In-bench subscriber of states, commands and diagnostics (arrival times on time.monotonic)."""

    def __init__(self, domain, states=True, priority=0):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        self.rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node('graph_timing', context=self.context)
        from rclpy.experimental import EventsExecutor
        self.executor = EventsExecutor(context=self.context)
        self.executor.add_node(self.node)
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self.state_t, self.state_ns, self.cmd_t, self.diag = [], [], [], {}
        # Per bridge diagnostics message: (arrival time, values, header stamp [ns]).
        self.diag_hist = {'bridge': []}
        if states:
            self.node.create_subscription(JointState, 'franka/joint_states', self._state, qos)
            self.node.create_subscription(Float64MultiArray, 'effort_controller/commands', self._cmd,
                                          qos)
        self.node.create_subscription(DiagnosticArray, 'diagnostics', self._diag, qos)
        if priority > 1:
            # Just below the graph's nodes: at normal priority beside two SCHED_FIFO nodes this
            # process lags the 1 kHz states and misses some, which the graph itself did not lose.
            from ifir_ros.nodes.common import set_realtime_priority
            set_realtime_priority(self.node, priority - 1)

    def _state(self, msg):
        self.state_t.append(time.monotonic())
        self.state_ns.append(stamp_ns(msg.header.stamp))

    def _cmd(self, msg):
        self.cmd_t.append(time.monotonic())

    def _diag(self, msg):
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            self.diag[status.name] = values
            if status.name == 'bridge':
                self.diag_hist['bridge'].append((time.monotonic(), values,
                                                 stamp_ns(msg.header.stamp)))

    def spin_for(self, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.05)

    def close(self):
        self.node.destroy_node()
        self.rclpy.shutdown(context=self.context)


def start_graph(params, domain, tmp):
    """Bridge and controller processes of one run, their output in ``tmp/<name>.log``."""
    graph = Supervisor(params, ('bridge', 'controller'), env=graph_env(domain),
                       log=lambda line: None, log_dir=tmp, grace=STOP_GRACE)
    graph.start()
    return graph


def _pct(x, q):
    return float(np.percentile(x, q)) if len(x) else float('nan')


def _windows(hist, key):
    """Per-window figures of the bridge diagnostics inside the measurement."""
    return np.array([float(v[key]) for _, v, _ in hist if key in v])


def realtime_run(duration, tmp, domain, priority=0):
    params = _params(tmp, 'realtime', priority)
    lis = Listener(domain)
    graph = start_graph(params, domain, tmp)
    try:
        end = time.monotonic() + 60
        while len(lis.cmd_t) < 400 and time.monotonic() < end:  # warm-up: 2 s of commands
            lis.spin_for(0.1)
        first = len(lis.diag_hist['bridge'])
        lis.spin_for(duration)
        hist = lis.diag_hist['bridge'][first + 1:]  # windows entirely inside the measurement
        ctrl_diag = dict(lis.diag.get('controller', {}))
        graph.stop_node('controller')
        lis.spin_for(2.5)  # the bridge reports its command count once more
        bridge_diag = dict(lis.diag.get('bridge', {}))
    finally:
        graph.stop()
        lis.close()
    if not hist or not bridge_diag:
        print('realtime run failed: no bridge diagnostics')
        return
    text = (tmp / 'controller.log').read_text()
    published = int(re.search(r'controller stopped: (\d+) commands published', text).group(1))
    lost, sent = states_lost(lis.state_ns, hist)
    ms = lambda x: 1e3 * x  # noqa: E731

    def line(label, key, target):
        p50, p99, mx = (_windows(hist, f'{key}_{q}') for q in ('p50', 'p99', 'max'))
        return (f'  {label} [ms]: p50 {ms(np.median(p50)):.3f}, p99 median {ms(np.median(p99)):.3f} '
                f'/ worst {ms(p99.max()):.3f}, max {ms(mx.max()):.3f} (target p99 <= {target})')
    print(f'realtime run: {duration:g} s, {len(hist)} one-second windows, realtime_priority {priority}'
          ' (figures from the bridge, per window: median over windows and the worst window)')
    print(line('bridge |period - 1 ms|', 'period_error', 0.5))
    print(line('controller |command period - 5 ms| at the bridge', 'command_jitter', 1))
    print(line('state publish -> command arrival', 'latency', 1))
    print(f"  controller's own: rate {float(ctrl_diag.get('rate_hz', 'nan')):.2f} Hz, tick jitter p99 "
          f"{ms(float(ctrl_diag.get('jitter_p99', 'nan'))):.3f} ms (last 1000 ticks)")
    print(f"  lost: {lost} of {sent} joint states at a third subscriber; commands published {published}, "
          f"received by the bridge {bridge_diag.get('commands')} (lost "
          f"{published - int(bridge_diag.get('commands', 0))}); dropped {bridge_diag.get('dropped')}")


def lockstep_run(duration, tmp, domain):
    params = _params(tmp, 'lockstep')
    lis = Listener(domain, states=False)  # no third 1 kHz subscriber: the graph alone
    graph = start_graph(params, domain, tmp)
    try:
        end = time.monotonic() + 60
        while (not lis.diag_hist['bridge'] or float(lis.diag_hist['bridge'][-1][1]['sim_time']) < 1.0) \
                and time.monotonic() < end:
            lis.spin_for(0.1)
        first = len(lis.diag_hist['bridge'])
        lis.spin_for(duration)
        hist = lis.diag_hist['bridge'][first:]
    finally:
        graph.stop()
        lis.close()
    (w0, d0, _), (w1, d1, _) = hist[0], hist[-1]
    rtf = (float(d1['sim_time']) - float(d0['sim_time'])) / (w1 - w0)
    print(f'lockstep run: {w1 - w0:.1f} s wall, {float(d1["sim_time"]) - float(d0["sim_time"]):.1f} s '
          f'simulated: real-time factor {rtf:.2f} (target >= 3)')


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--duration', type=float, default=60.0, help='realtime run [s]')
    parser.add_argument('--lockstep-duration', type=float, default=10.0, help='lockstep run [s]')
    parser.add_argument('--priority', type=int, default=0,
                        help='realtime_priority (SCHED_FIFO) of bridge and controller; 0: normal')
    args = parser.parse_args()
    os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        realtime_run(args.duration, tmp, fresh_domain_id(), args.priority)
        lockstep_run(args.lockstep_duration, tmp, fresh_domain_id())


if __name__ == '__main__':
    main()
