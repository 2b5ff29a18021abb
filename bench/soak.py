"""Soak of the realtime bridge + controller graph: prints its figures and a verdict.

Runs the realtime graph for ``--duration`` s (default 600) with the joint-7 velocity reference
changing every ``--hold`` s (back and forth at random speeds up to 0.5 rad/s, re-sent at 20 Hz). Figures: aborts seen on
``franka/error``; lost messages (joint states the bridge published during the run that this third
subscriber, one SCHED_FIFO level below the nodes with ``--priority``, did not receive; commands the
controller published minus those the bridge received, dropped commands); resident memory of both
node processes after warm-up and at the end (growth target < 10 %); the graph benchmark's timing
figures per ~1 s window (bench/graph_timing.py targets: bridge p99 period error <= 0.5 ms,
command jitter p99 <= 1 ms, latency p99 <= 1 ms).

Faults of the run: ``--swaps`` hot swaps spread over it (an order-2000 iFIR asking for a 2^21-point
certificate on ``controller/update``, alternating with the PI it started with; each must be
swapped in, without an abort), and after it a probe roll: the controller is stopped, the robot
recovered, and a 5 s realtime probe (five 1 s rolls) records with no abort and no sample lost.

    .venv/bin/python bench/soak.py [--duration 600] [--hold 3] [--priority 0] [--swaps 6]
"""
import argparse
import os
import re
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from graph_timing import (Listener, _params, _windows, start_graph, states_lost,  # noqa: E402
                          steal_seconds)

from ifir_ros.supervisor import fresh_domain_id  # noqa: E402

TARGETS_MS = {'period_error': 0.5, 'command_jitter': 1.0, 'latency': 1.0}
MEMORY_GROWTH = 0.10


def rss_kib(pid):
    """Resident set size of a process [KiB] from /proc (nan when it is gone)."""
    try:
        text = Path(f'/proc/{pid}/status').read_text()
    except OSError:
        return float('nan')
    return float(re.search(r'VmRSS:\s+(\d+)', text).group(1))


class Driver:
    """The listener plus a reference publisher and an error-topic subscriber."""

    def __init__(self, domain, priority=0):
        from sensor_msgs.msg import JointState
        from std_msgs.msg import String
        from ifir_ros.nodes.common import LATCHED_QOS, REFERENCE_QOS
        self.lis = Listener(domain, priority=priority)
        self.JointState = JointState
        self.pub = self.lis.node.create_publisher(JointState, 'reference/joint_velocity',
                                                  REFERENCE_QOS)
        self.errors, self.error_t = [], []
        self.lis.node.create_subscription(String, 'franka/error', self._error, LATCHED_QOS)
        self.steal = []   # (monotonic time, hypervisor steal so far [cpu-s]) every turn of drive

    def _error(self, msg):
        self.errors.append(msg.data)
        self.error_t.append(time.monotonic())

    def steal_before(self, t, window=1.0):
        """CPU time the hypervisor stole in the ``window`` s before monotonic time ``t``."""
        inside = [s for ts, s in self.steal if t - window <= ts <= t]
        return inside[-1] - inside[0] if len(inside) > 1 else float('nan')

    def worst_steal(self, window=1.0):
        """(most stolen in any ``window`` s of the drive [cpu-s], its end time)."""
        best = (0.0, float('nan'))
        j = 0
        for ts, s in self.steal:
            while self.steal[j][0] < ts - window:
                j += 1
            best = max(best, (s - self.steal[j][1], ts))
        return best

    def drive(self, seconds, hold, rng, on_change=None):
        """Publish the reference for ``seconds``, a new value every ``hold`` s.

        Back and forth: a random speed in [0.1, 0.5] rad/s held ``hold`` s, then the same speed the
        other way, so joint 7 returns to where it started every two changes. Independent random
        values would random-walk the position into the joint limit (and rightly abort).
        """
        end = time.monotonic() + seconds
        value, next_change, k = 0.0, time.monotonic(), 0
        while time.monotonic() < end:
            if time.monotonic() >= next_change:
                value = float(rng.uniform(0.1, 0.5)) if k % 2 == 0 else -value
                next_change, k = next_change + hold, k + 1
                if on_change:
                    on_change()
            self.pub.publish(self.JointState(name=['fr3_joint7'], velocity=[value]))
            self.steal.append((time.monotonic(), steal_seconds()))
            self.lis.spin_for(0.05)


def _swap_texts(tmp):
    """The two controller files the soak swaps between (YAML text of controller/update)."""
    from ifir_ros.core.controllers.spec import ControllerSpec
    from ifir_ros.formats.controller_file import save_controller
    H = np.array([[[0.5]]] + [[[1e-6]]] * 1999)
    save_controller(tmp / 'big.yaml', ControllerSpec(
        kind='ifir', ts=0.005, nc=1, order=2000, H=H, Gamma=np.array([[5.0]]),
        passivity={'certified': True, 'grid': 2 ** 21}))
    return [(tmp / 'big.yaml').read_text(), (tmp / 'pi.yaml').read_text()]


def _with_probe(params, tmp, priority):
    import yaml
    doc = yaml.safe_load(Path(params).read_text())
    doc['probe'] = {'ros__parameters': {'duration': 5.0, 'out_dir': str(tmp / 'probe_out'),
                                        'realtime_priority': priority}}
    Path(params).write_text(yaml.safe_dump(doc))
    return params


def probe_roll(drv, graph, tmp):
    """Recover the robot, run a 5 s realtime probe; (aborts, samples, samples lost)."""
    from std_srvs.srv import Trigger
    from ifir_ros.formats.probe_file import load_probe_data
    lis = drv.lis
    client = lis.node.create_client(Trigger, 'bridge/recover')
    client.wait_for_service(timeout_sec=10)
    future = client.call_async(Trigger.Request())
    end = time.monotonic() + 10
    while not future.done() and time.monotonic() < end:
        lis.spin_for(0.05)
    lis.spin_for(0.5)
    n_errors = len(drv.errors)
    graph.start('probe')
    end = time.monotonic() + 90
    log = tmp / 'probe.log'
    while time.monotonic() < end and 'probe done' not in log.read_text():
        lis.spin_for(0.2)
    text = log.read_text()
    found = re.search(r'\((\d+) lost\)', text)
    npz = tmp / 'probe_out' / 'probe.npz'
    samples = load_probe_data(npz).n if 'probe done' in text else 0
    return [e for e in drv.errors[n_errors:] if e], samples, int(found.group(1)) if found else -1


def soak(duration, hold, priority, tmp, domain, swaps=6):
    params = _with_probe(_params(tmp, 'realtime', priority), tmp, priority)
    drv = Driver(domain, priority)
    lis = drv.lis
    graph = start_graph(params, domain, tmp)
    rng = np.random.default_rng(0)
    changes = [0]
    from std_msgs.msg import String
    from ifir_ros.nodes.common import LATCHED_QOS
    update = lis.node.create_publisher(String, 'controller/update', LATCHED_QOS)
    texts = _swap_texts(tmp)
    every = max(1, int(duration / hold) // max(swaps, 1))
    sent = [0]

    def on_change():
        changes[0] += 1
        if swaps and changes[0] % every == 0 and sent[0] < swaps:
            update.publish(String(data=texts[sent[0] % 2]))
            sent[0] += 1
    try:
        end = time.monotonic() + 60
        while len(lis.cmd_t) < 400 and time.monotonic() < end:
            lis.spin_for(0.1)
        drv.drive(5.0, hold, rng)  # warm-up with moving references: caches and buffers fill
        pids = {name: proc.pid for name, proc in graph.procs.items()}
        mem0 = {name: rss_kib(pid) for name, pid in pids.items()}
        first = len(lis.diag_hist['bridge'])
        steal0 = steal_seconds()
        drv.drive(duration, hold, rng, on_change=on_change)
        stolen = steal_seconds() - steal0
        worst = drv.worst_steal()
        mem1 = {name: rss_kib(pid) for name, pid in pids.items()}
        hist = lis.diag_hist['bridge'][first + 1:]
        ctrl_diag = dict(lis.diag.get('controller', {}))
        # Aborts of the run: those seen before the controller's stop, which is itself a
        # communication loss for the bridge.
        errors = [(e, drv.steal_before(t)) for e, t in zip(drv.errors, drv.error_t) if e]
        graph.stop_node('controller')
        lis.spin_for(2.5)  # the bridge reports its command count once more
        bridge_diag = dict(lis.diag.get('bridge', {}))
        states = states_lost(lis.state_ns, hist)
        probe = probe_roll(drv, graph, tmp)
    finally:
        graph.stop()
        lis.close()
    text = (tmp / 'controller.log').read_text()
    published = int(re.search(r'controller stopped: (\d+) commands published', text).group(1))
    swapped = text.count('hot-swapped to a new ifir controller')
    passed = report(duration, changes[0], hist, states, ctrl_diag, bridge_diag, errors, published, mem0,
                    mem1)
    aborts, samples, lost = probe
    cpus = os.cpu_count() or 1
    print(f'  hypervisor steal during the run: {stolen:.1f} cpu-s of {cpus * duration:.0f} '
          f'({100 * stolen / (cpus * duration):.1f} %; stalls no priority inside the VM prevents); '
          f'most in one second: {1e3 * worst[0]:.0f} ms')
    print(f'  hot swaps: {swapped} of {sent[0]} sent swapped in')
    print(f'  probe roll (5 s, five 1 s rolls): aborts {aborts or "none"}, {samples} samples, '
          f'{lost} lost')
    extra = {'hot swaps': swapped == sent[0], 'probe roll': not aborts and samples == 5000 and lost == 0}
    for name, ok in extra.items():
        print(f'  {"PASS" if ok else "FAIL"}: {name}')
    return passed and all(extra.values())


def report(duration, changes, hist, states, ctrl_diag, bridge_diag, aborts, published, mem0, mem1):
    """Print the figures; return True when every target is met."""
    ok = {}
    print(f'soak: {duration:g} s realtime, {changes} reference changes, {len(hist)} one-second '
          'windows')
    ok['no abort'] = not aborts
    print('  aborts during the run: ' + (', '.join(
        f'{e} ({1e3 * s:.0f} ms of CPU stolen by the hypervisor in the second before)'
        for e, s in aborts) or 'none'))
    gaps, sent = states
    received = int(bridge_diag.get('commands', 0))
    # The bridge reports one key per drop reason (``dropped.<reason>``).
    dropped = {k: v for k, v in bridge_diag.items() if k.startswith('dropped.')}
    ok['no lost messages'] = (gaps == 0 and published == received
                              and dropped.get('dropped.wrong_length') == '0'
                              and dropped.get('dropped.non_finite') == '0')
    print(f"  bridge's own pauses (woke later than half the command timeout or 0.1 s; ticks "
          f"skipped, not charged to the controller): {bridge_diag.get('overruns', '?')}, "
          f"{bridge_diag.get('skipped_ticks', '?')} ticks")
    print(f'  lost: {gaps} of {sent} joint states at a third subscriber; commands '
          f'published {published}, received by the bridge {received} (lost {published - received});'
          f' dropped {dropped}')
    growth = []
    for name in mem0:
        g = (mem1[name] - mem0[name]) / mem0[name]
        growth.append(g)
        print(f'  memory {name}: {mem0[name] / 1024:.1f} MiB -> {mem1[name] / 1024:.1f} MiB '
              f'({100 * g:+.2f} %, target < {100 * MEMORY_GROWTH:g} %)')
    ok['memory growth < 10 %'] = all(np.isfinite(growth)) and max(growth) < MEMORY_GROWTH
    for key, target in TARGETS_MS.items():
        p99 = 1e3 * _windows(hist, f'{key}_p99')
        mx = 1e3 * _windows(hist, f'{key}_max')
        med = float(np.median(p99)) if p99.size else float('nan')
        print(f'  {key} [ms]: p99 median over windows {med:.3f}, worst window {p99.max():.3f}, '
              f'max {mx.max():.3f} (target p99 <= {target}; {int(np.sum(p99 > target))} windows over)')
        ok[f'{key} p99'] = med <= target
    print(f"  controller's own: rate {float(ctrl_diag.get('rate_hz', 'nan')):.2f} Hz, tick jitter p99 "
          f"{1e3 * float(ctrl_diag.get('jitter_p99', 'nan')):.3f} ms, faults "
          f"{ctrl_diag.get('faults') or 'none'}")
    for name, passed in ok.items():
        print(f'  {"PASS" if passed else "FAIL"}: {name}')
    return all(ok.values())


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--duration', type=float, default=600.0, help='measured run [s]')
    parser.add_argument('--hold', type=float, default=3.0, help='seconds between reference changes')
    parser.add_argument('--priority', type=int, default=0,
                        help='realtime_priority (SCHED_FIFO) of bridge and controller; 0: normal')
    parser.add_argument('--swaps', type=int, default=6, help='hot swaps spread over the run')
    args = parser.parse_args()
    if args.duration <= 0 or args.hold <= 0:
        parser.error('--duration and --hold must be > 0')
    os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')
    with tempfile.TemporaryDirectory() as d:
        passed = soak(args.duration, args.hold, args.priority, Path(d), fresh_domain_id(),
                      args.swaps)
    sys.exit(0 if passed else 1)


if __name__ == '__main__':
    main()
