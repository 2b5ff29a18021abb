"""Fault injection on the realtime graph: one run, every fault, a figure per fault.

Bridge + controller (joint 7 PI, reference +-0.3 rad/s) with libfranka's 20 ms command timeout,
then bridge + probe. Faults, in order: hot swaps of an order-4000 controller asking for a 2^21-point
certificate (twice through ``controller/update``, once through the ``controller_file`` parameter),
a burst of bad commands (1e308, NaN, wrong length), the bridge SIGSTOPped for 0.2 s, the controller
killed -9 and restarted, and a 5 s realtime probe (five 1 s rolls). After each fault that aborts
the robot, ``~/recover`` is called and the reference driven again.

Per fault it prints: the worst command gap the controller itself saw (its ``command_gap_max``
diagnostic, wall time between two of its commands) and how many of its 0.25 s diagnostics windows
hold a gap over the 20 ms timeout, beside a stretch without a fault as long as the longest load
(what the machine's scheduling gives by itself), the worst command inter-arrival at the bridge
(its ``command_jitter_max`` + the 5 ms period), the aborts seen on ``franka/error``, the data lost
(joint states this process's own subscriber missed, a lower bound of nothing: it lags on a loaded
machine; probe samples lost by the writer or missing from the record),
the peak |dq7| in the 2 s after the fault (or after its recovery) against the 0.3 rad/s
reference, and the CPU time the hypervisor stole from this VM meanwhile (``steal_ms``).

    .venv/bin/python bench/faults.py [--priority 20]
"""
import argparse
import os
import re
import signal
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..', 'test'))
from ros_support import Graph, Recorder, ifir_spec, save_controller, write_params  # noqa: E402
from graph_timing import steal_seconds  # noqa: E402

V = 0.3
PERIOD = 0.005
TIMEOUT = 0.020   # libfranka's communication timeout, which the bridge is given here


class Bench:
    """The graph, the recorders and the figures of one fault at a time."""

    def __init__(self, tmp, priority):
        from diagnostic_msgs.msg import DiagnosticArray
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray, String
        from ifir_ros.nodes.common import (COMMAND_QOS, DIAGNOSTICS_QOS, LATCHED_QOS,
                                           REFERENCE_QOS)
        self.tmp = tmp
        save_controller(tmp / 'pi.yaml', ifir_spec(0.5, 5.0))
        for name, tap in (('big_a', 1e-6), ('big_b', 2e-6), ('big_c', 3e-6)):
            spec = ifir_spec(0.5, 5.0, extra=[tap] * 3999)
            spec.passivity = {'certified': True, 'grid': 2 ** 21}
            save_controller(tmp / f'{name}.yaml', spec)
        rt = {'realtime_priority': priority}
        params = write_params(tmp / 'p.yaml', {
            'bridge': dict(rt, time_mode='realtime', pose='joint_space', payload='none',
                           command_timeout=TIMEOUT),
            'controller': dict(rt, controller_file=str(tmp / 'pi.yaml'), diagnostics_period=0.25,
                               state_timeout=0.05),
            'probe': dict(rt, duration=5.0, out_dir=str(tmp / 'probe_out'))})
        self.graph = Graph(tmp, params)
        node = self.graph.node
        self.rec = Recorder(self.graph)
        self.errors, self.diags = [], []
        node.create_subscription(String, 'franka/error',
                                 lambda m: self.errors.append((time.monotonic(), m.data)),
                                 LATCHED_QOS)
        node.create_subscription(DiagnosticArray, 'diagnostics', self._diag, DIAGNOSTICS_QOS)
        self.JointState, self.Float64MultiArray, self.String = JointState, Float64MultiArray, String
        self.ref = node.create_publisher(JointState, 'reference/joint_velocity', REFERENCE_QOS)
        self.bad = node.create_publisher(Float64MultiArray, 'effort_controller/commands',
                                         COMMAND_QOS)
        self.update = node.create_publisher(String, 'controller/update', LATCHED_QOS)
        self.sign = 1.0
        self.rows = []

    def _diag(self, msg):
        for s in msg.status:
            self.diags.append((time.monotonic(), s.name, {kv.key: kv.value for kv in s.values}))

    def drive(self, seconds, until=None):
        """Drive joint 7 at +-V, turning back before its position limits (a load can take tens of
        seconds on a loaded machine)."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            q7 = self.rec.states[self.rec.last_tick()][0][6] if self.rec.states else 0.0
            if q7 * self.sign > 2.0:
                self.sign = -self.sign
            self.ref.publish(self.JointState(name=['fr3_joint7'], velocity=[self.sign * V]))
            self.graph.spin_for(0.05)
            if until is not None and until():
                return True
        return until is None

    def recover_if_aborted(self):
        from std_srvs.srv import Trigger
        if not (self.errors and self.errors[-1][1]):
            return False
        client = self.graph.node.create_client(Trigger, 'bridge/recover')
        client.wait_for_service(timeout_sec=10)
        future = client.call_async(Trigger.Request())
        self.graph.spin_until(future.done, 10)
        return True

    def settle(self):
        """Drive until joint 7 tracks (recovering load-caused aborts), turning back first when
        joint 7 has used half its range."""
        q7 = self.rec.states[self.rec.last_tick()][0][6] if self.rec.states else 0.0
        if q7:
            self.sign = -np.sign(q7)   # through the middle of joint 7's range, never to a limit
        for _ in range(20):
            self.recover_if_aborted()
            if self.drive(1.0, until=lambda: abs(self.dq7() - self.sign * V) < 0.05):
                return

    def dq7(self):
        return self.rec.states[self.rec.last_tick()][1][6] if self.rec.states else 0.0

    def fault(self, name, inject, recover=True):
        """Run ``inject``, drive 2 s (after a recovery when the robot aborted), record figures."""
        self.settle()
        t0, tick0, n_err = time.monotonic(), self.rec.last_tick(), len(self.errors)
        steal0 = steal_seconds()
        detail = inject() or {}
        self.drive(0.5)
        recovered = recover and self.recover_if_aborted()
        tick_after = self.rec.last_tick()
        self.drive(2.0)
        t1 = time.monotonic()
        aborts = [e for _, e in self.errors[n_err:] if e]
        detail['steal_ms'] = round(1e3 * (steal_seconds() - steal0))
        self.rows.append(self._figures(name, t0, t1, tick0, tick_after, aborts, recovered, detail))
        print(self._line(self.rows[-1]), flush=True)

    def _figures(self, name, t0, t1, tick0, tick_after, aborts, recovered, detail):
        ctrl = [d for t, n, d in self.diags if n == 'controller' and t0 <= t <= t1 + 0.5]
        bridge = [d for t, n, d in self.diags if n == 'bridge' and t0 <= t <= t1 + 1.5]
        gap_ctrl = max((float(d['command_gap_max']) for d in ctrl), default=float('nan'))
        jit = [float(d['command_jitter_max']) for d in bridge if 'command_jitter_max' in d]
        ticks = [k for k in self.rec.states if tick0 <= k]
        missed = self.rec.states_missed(tick0)
        after = [abs(self.rec.states[k][1][6]) for k in ticks if k > tick_after]
        over = sum(float(d['command_gap_max']) > TIMEOUT for d in ctrl)
        return dict(fault=name, gap_controller_ms=1e3 * gap_ctrl,
                    windows_over_timeout=f'{over}/{len(ctrl)}', seconds=round(t1 - t0, 1),
                    gap_bridge_ms=1e3 * (max(jit) + PERIOD) if jit else float('nan'),
                    aborts=aborts, recovered=recovered, states_missed=missed,
                    peak_dq7=max(after) if after else float('nan'), **detail)

    @staticmethod
    def _line(r):
        extra = ' '.join(f'{k}={v}' for k, v in r.items() if k not in (
            'fault', 'gap_controller_ms', 'gap_bridge_ms', 'aborts', 'recovered', 'states_missed',
            'peak_dq7', 'windows_over_timeout', 'seconds'))
        return (f"{r['fault']:<30} {r['seconds']:5.1f} s  gap ctrl {r['gap_controller_ms']:6.1f} ms "
                f"(0.25 s windows over {1e3 * TIMEOUT:.0f} ms: {r['windows_over_timeout']})  bridge "
                f"{r['gap_bridge_ms']:6.1f} ms  aborts {len(r['aborts'])} {r['aborts'][:1]}  "
                f"states missed here {r['states_missed']:5d}  peak |dq7| {r['peak_dq7']:.3f} "
                f"({r['peak_dq7'] / V:.2f}x ref) {extra}")

    # ---------------------------------------------------------------- the faults
    def quiet(self, seconds):
        """No fault for ``seconds``: how often the machine alone gives a gap over the timeout in
        a stretch as long as a fault's (a hot swap lasts as long as its load)."""
        def inject():
            self.drive(seconds)
        return inject

    def hot_swap_update(self, name):
        def inject():
            n = self.graph.log('controller').count('from update')
            self.update.publish(self.String(data=(self.tmp / f'{name}.yaml').read_text()))
            t = time.monotonic()
            self.drive(60.0, until=lambda: self.graph.log('controller').count('from update') > n)
            return {'load_s': round(time.monotonic() - t, 2)}
        return inject

    def hot_swap_param(self):
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter
        client = self.graph.node.create_client(SetParameters, 'controller/set_parameters')
        client.wait_for_service(timeout_sec=10)
        n = self.graph.log('controller').count('from param')
        t = time.monotonic()
        future = client.call_async(SetParameters.Request(parameters=[Parameter(
            'controller_file', value=str(self.tmp / 'big_c.yaml')).to_parameter_msg()]))
        self.drive(60.0, until=lambda: self.graph.log('controller').count('from param') > n)
        return {'load_s': round(time.monotonic() - t, 2), 'accepted': future.done()}

    def bad_burst(self):
        burst = ([1e308, 1e308, 0, 0, 0, 0, 0], [float('nan')] * 7, [0.0] * 6, [0.0] * 6 + [1e6])
        for k in range(500):
            self.bad.publish(self.Float64MultiArray(data=[float(x) for x in burst[k % 4]]))
            if k % 25 == 0:
                self.drive(0.02)
        return {'sent': 500}

    def bridge_stop(self):
        bridge = self.graph.procs.procs['bridge']
        bridge.send_signal(signal.SIGSTOP)
        time.sleep(0.2)
        bridge.send_signal(signal.SIGCONT)

    def controller_kill(self):
        self.graph.kill('controller')
        self.drive(0.5)
        self.graph.start('controller')
        n = len(self.rec.commands)
        self.graph.spin_until(lambda: len(self.rec.commands) > n + 50, 60)

    def probe(self):
        from ifir_ros.formats.probe_file import load_probe_data
        self.graph.stop('controller')
        # The controller's stop aborts the robot (communication loss): recover before probing.
        self.graph.spin_until(lambda: self.errors and self.errors[-1][1], 5)
        self.recover_if_aborted()
        self.graph.spin_until(lambda: self.errors and not self.errors[-1][1], 5)
        self.graph.start('probe')
        done = lambda: 'probe done' in self.graph.log('probe')  # noqa: E731
        self.graph.spin_until(done, 90)
        log = self.graph.log('probe')
        found = re.search(r'\((\d+) lost\)', log)
        lost = int(found.group(1)) if found else -1
        n = load_probe_data(self.tmp / 'probe_out' / 'probe.npz').n if done() else 0
        cpu = [float(x.split(' ms cpu')[0]) for x in log.split('longest callback ')[1:]]
        detail = {'samples': n, 'missing': 5000 - n, 'writer_lost': lost,
                  'longest_callback_ms_cpu': max(cpu, default=float('nan'))}
        if not done():
            detail['probe_log_tail'] = log.strip().splitlines()[-3:]
        return detail


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--priority', type=int, default=20,
                        help='realtime_priority (SCHED_FIFO) of the nodes; 0: normal scheduling')
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as d:
        bench = Bench(Path(d), args.priority)
        try:
            bench.graph.start('bridge')
            bench.graph.start('controller')
            bench.graph.spin_until(lambda: len(bench.rec.commands) > 50, 60)
            bench.fault('baseline (no fault)', lambda: None)
            bench.fault('hot swap update #1', bench.hot_swap_update('big_a'))
            bench.fault('hot swap update #2', bench.hot_swap_update('big_b'))
            bench.fault('hot swap parameter', bench.hot_swap_param)
            longest = max(r['load_s'] for r in bench.rows if 'load_s' in r)
            bench.fault('no fault, as long as a load', bench.quiet(longest))
            bench.fault('bad command burst', bench.bad_burst)
            bench.fault('bridge SIGSTOP 0.2 s', bench.bridge_stop)
            bench.fault('controller kill -9+restart', bench.controller_kill)
            bench.fault('probe 5 s (5 rolls)', bench.probe, recover=False)
        finally:
            bench.graph.close()
        log = {n: bench.graph.log(n) for n in ('bridge', 'controller', 'probe')}
    tracebacks = sum(text.count('Traceback') for text in log.values())
    print(yaml.safe_dump({'tracebacks_in_node_logs': tracebacks}, sort_keys=False).strip())


if __name__ == '__main__':
    main()
