"""Realtime safety of the robot side, through the real node processes.

Each case runs a realtime graph (bridge + controller, or bridge + probe) in a private domain. The
assertions are on events (aborts, refusals, swaps, the node still alive) and on bounds that hold on
a loaded 2-core machine: the CPU time the control thread spends in one callback (what a stall of
our own making costs, whatever else the machine runs), commands flowing while a load runs, the
torque while braked, and the peak velocity after recovery.
"""
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml

pytest.importorskip('rclpy')
pytestmark = pytest.mark.realtime   # graphs on the wall clock: run one at a time (conftest.py)

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rcl_interfaces.srv import SetParameters, GetParameters  # noqa: E402
from rclpy.parameter import Parameter, parameter_value_to_python  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray, String  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from ros_support import (Graph, Recorder, damps_a_recent_state, ifir_spec,  # noqa: E402
                         save_controller, wait_stopped, write_params)
from ifir_ros.nodes.common import COMMAND_QOS, DIAGNOSTICS_QOS, LATCHED_QOS, REFERENCE_QOS  # noqa: E402
from ifir_ros.runtime.bridge import COMM_LOSS  # noqa: E402
from ifir_ros.runtime.os_priority import steal_seconds  # noqa: E402
from ifir_ros.params.nodes import CONTROLLER_SCHEMA  # noqa: E402
from ifir_ros.supervisor import graph_env, node_command  # noqa: E402

# The suite's machine cannot hold libfranka's 20 ms between two commands for every tick of a long
# run (no SCHED_FIFO, other jobs on both cores); the graphs below use a longer command timeout so
# only the fault under test aborts the robot.
BRIDGE = {'time_mode': 'realtime', 'pose': 'joint_space', 'payload': 'none', 'command_timeout': 0.5}
# The probe's 1 kHz PD loses stability with a few ms of delay, which a loaded machine gives a
# normally scheduled process: the probe graphs run at SCHED_FIFO where the OS grants it (a
# warning and normal scheduling elsewhere), as a probe on the real robot would.
RT = {'realtime_priority': 20}
# Staleness limits above a loaded machine's scheduling stalls, for the cases that are about
# something else (a reset of the law at every stall would keep joint 7 from tracking).
LENIENT = {'state_timeout': 0.2, 'stall_timeout': 0.5}
# A stall of the control thread's own making: its longest callback, in CPU time [s]. A thread's
# CPU time inside a VM includes what the hypervisor stole while it ran (the guest cannot tell the
# two apart), so each check allows the steal /proc/stat counted over its run on top: a loaded CI
# host once charged one 0.9 ms callback 21.7 ms. An inline load (hundreds of ms in every loading
# window) still fails on a quiet host, and a stalled loop fails the rate checks whatever the steal.
CALLBACK_CPU_BOUND = 0.010


class Session:
    """A graph with the recorders, diagnostics, error topic and a reference publisher."""

    def __init__(self, tmp_path, params):
        self.graph = Graph(tmp_path, params)
        node = self.graph.node
        self.rec = Recorder(self.graph)
        self.errors = []
        self.diags = []
        self.q_home = None   # joint 7 at the first `track`
        node.create_subscription(String, 'franka/error', lambda m: self.errors.append(m.data),
                                 LATCHED_QOS)
        node.create_subscription(DiagnosticArray, 'diagnostics', self._diag, DIAGNOSTICS_QOS)
        self._ref = node.create_publisher(JointState, 'reference/joint_velocity', REFERENCE_QOS)

    def _diag(self, msg):
        stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        for s in msg.status:
            values = {kv.key: kv.value for kv in s.values}
            values['stamp'] = stamp
            self.diags.append((time.monotonic(), s.name, s.level, values))

    def drive(self, v, seconds, until=None):
        """Publish the joint-7 reference v at 20 Hz for ``seconds`` or until ``until()``."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self._ref.publish(JointState(name=['fr3_joint7'], velocity=[float(v)]))
            self.graph.spin_for(0.05)
            if until is not None and until():
                return True
        return until is None

    def patrol(self, v, seconds, until, reach=1.2):
        """`drive` at speed v until ``until()`` for as long as a loaded machine needs, turning
        back whenever joint 7 is ``reach`` [rad] from where it started (a long drive one way
        would end at its position limit)."""
        q0, sign = self.q7(), 1.0
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            if (self.q7() - q0) * sign > reach:
                sign = -sign
            if self.drive(sign * v, 0.1, until=until):
                return True
        return False

    def track(self, v, tol=0.1, seconds=30.0):
        """Drive v until joint 7 tracks it to ``tol``; an abort that the machine's load caused
        before the fault under test is recovered (it is not what the test is about)."""
        if self.q_home is None:
            self.q_home = self.q7()
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            if self.errors and self.errors[-1]:
                self.call(Trigger, 'bridge/recover', Trigger.Request())
            if self.drive(v, 1.0, until=lambda: abs(self.dq7() - v) < tol):
                return True
        return False

    def track_back(self, speed, tol=0.1):
        """`track` at ``speed`` towards where joint 7 was at the first `track`: after `patrol`
        (up to 1.2 rad out), onward could reach its position limit before a loaded machine has
        settled the loop."""
        return self.track(speed if self.q7() < self.q_home else -speed, tol)

    def dq7(self):
        return self.rec.states[self.rec.last_tick()][1][6] if self.rec.states else 0.0

    def q7(self):
        return self.rec.states[self.rec.last_tick()][0][6] if self.rec.states else 0.0

    def controller_diags(self, since=0.0):
        return [d for t, name, _, d in self.diags if name == 'controller' and t >= since]

    def call(self, srv_type, name, request, timeout=10.0):
        client = self.graph.node.create_client(srv_type, name)
        assert client.wait_for_service(timeout_sec=timeout), name
        future = client.call_async(request)
        assert self.graph.spin_until(future.done, timeout), name
        return future.result()

    def set_param(self, node, name, value):
        req = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
        return self.call(SetParameters, f'{node}/set_parameters', req).results[0]

    def get_param(self, node, name):
        res = self.call(GetParameters, f'{node}/get_parameters', GetParameters.Request(names=[name]))
        return parameter_value_to_python(res.values[0])

    def wait_log(self, node, text, timeout):
        return self.graph.spin_until(lambda: text in self.graph.log(node), timeout)

    def close(self):
        self.graph.close()


def _no_traceback(session, *nodes):
    for name in nodes:
        assert 'Traceback' not in session.graph.log(name), session.graph.log(name)


# -- 4. a finite but huge command cannot end the robot's process -------------------------------
def test_huge_finite_commands_are_dropped_and_the_bridge_keeps_running(tmp_path):
    save_controller(tmp_path / 'pi.yaml', ifir_spec(0.5, 5.0))
    params = write_params(tmp_path / 'p.yaml', {
        'bridge': BRIDGE, 'controller': dict(LENIENT, controller_file=str(tmp_path / 'pi.yaml'))})
    s = Session(tmp_path, params)
    try:
        bad = s.graph.node.create_publisher(Float64MultiArray, 'effort_controller/commands',
                                            COMMAND_QOS)
        s.graph.start('bridge')
        s.graph.start('controller')
        assert s.graph.spin_until(lambda: len(s.rec.commands) > 50, 40)
        assert s.track(0.3)
        burst = ([1e308, 1e308, 0, 0, 0, 0, 0], [-1e300] + [0.0] * 6, [0.0] * 6 + [1e6],
                 [float('nan')] * 7, [0.0] * 3)
        tick0, n_errors = s.rec.last_tick(), len(s.errors)
        for k in range(300):
            bad.publish(Float64MultiArray(data=[float(x) for x in burst[k % len(burst)]]))
            if k % 20 == 0:
                s.drive(0.3, 0.05)
        # The bridge still runs, the controller's commands still act: joint 7 still tracks.
        assert s.drive(0.3, 5.0, until=lambda: s.rec.last_tick() > tick0 + 1000)
        assert s.track(0.3)
        assert s.graph.procs.dead() is None
        log = s.graph.log('bridge')
        assert 'dropped command' in log and 'over_limit' in log  # logged at most once a second
        assert all(e == '' for e in s.errors[n_errors:]), s.errors
    finally:
        s.close()
    _no_traceback(s, 'bridge', 'controller')


# -- 5. a bad passivity.grid: refused on update, through SetParameters and at start -------------
def _bad_grid_file(path, good_path):
    doc = yaml.safe_load(good_path.read_text())
    doc['passivity']['grid'] = 'fine'
    path.write_text(yaml.safe_dump(doc))
    return path


def test_bad_passivity_grid_is_refused_and_the_old_controller_keeps_running(tmp_path):
    good = tmp_path / 'pi.yaml'
    save_controller(good, ifir_spec(0.5, 5.0))
    bad = _bad_grid_file(tmp_path / 'bad.yaml', good)
    params = write_params(tmp_path / 'p.yaml', {
        'bridge': BRIDGE, 'controller': dict(LENIENT, controller_file=str(good))})
    s = Session(tmp_path, params)
    try:
        update = s.graph.node.create_publisher(String, 'controller/update', LATCHED_QOS)
        s.graph.start('bridge')
        s.graph.start('controller')
        assert s.graph.spin_until(lambda: len(s.rec.commands) > 50, 40)
        update.publish(String(data=bad.read_text()))  # latched: every restart receives it again
        assert s.wait_log('controller', 'controller update refused', 20)
        result = s.set_param('controller', 'controller_file', str(bad))
        assert result.successful  # accepted for loading; the load itself is refused:
        assert s.wait_log('controller', 'controller param refused', 20)
        assert s.graph.spin_until(lambda: s.get_param('controller', 'controller_file') == str(good),
                                  10)
        assert 'passivity.grid' in s.graph.log('controller')
        # The old controller still runs: it tracks.
        assert s.track(0.3)
        # Restarted with the latched bad update waiting: refused again, the node stays up.
        s.graph.kill('controller')
        s.graph.start('controller')
        assert s.wait_log('controller', 'controller update refused', 40)
        n = len(s.rec.commands)
        assert s.graph.spin_until(lambda: len(s.rec.commands) > n + 100, 20)
        assert s.graph.procs.dead() is None
    finally:
        s.close()
    _no_traceback(s, 'bridge', 'controller')
    # Started on the bad file: exit 2 with one line naming the field, no traceback.
    bad_params = write_params(tmp_path / 'bad_p.yaml', {'controller': {'controller_file': str(bad)}})
    run = subprocess.run(node_command('controller', bad_params), env=graph_env(s.graph.domain),
                         capture_output=True, text=True, timeout=120)
    out = run.stdout + run.stderr
    assert run.returncode == 2 and 'passivity.grid' in out and 'Traceback' not in out, out


# -- 2. a hot swap of a large file: loaded off the control path, swapped at a tick --------------
def _large_file(path, tap):
    """An order-4000 passive iFIR that asks for a 2^21-point certificate (seconds to parse and
    certify: the stall it would cause inside the loop)."""
    spec = ifir_spec(0.5, 5.0, extra=[tap] * 3999)
    spec.passivity = {'certified': True, 'grid': 2 ** 21}
    save_controller(path, spec)
    return path


# Worst gap between commands allowed while a load is pending [s]. A load done inline stalls the
# loop for the whole load, so the bound is a fraction of the load's own duration: a loaded machine
# stretches a load and the scheduling delays of a normally scheduled loop alike (a CI run saw one
# 229 ms gap during a 3.7 s load, its callbacks at 1 ms of CPU). At least 20 ticks; quiet 2-core
# runs showed at most 14 ms.
LOAD_COMMAND_GAP_BOUND = 0.1
LOAD_GAP_FRACTION = 0.5


def load_gap_bound(load_seconds):
    """The worst command gap allowed while a load of ``load_seconds`` is pending [s]."""
    return max(LOAD_COMMAND_GAP_BOUND, LOAD_GAP_FRACTION * load_seconds)


def _loading_windows(diags):
    """The controller's diagnostics windows that end with a load pending, each with the one
    before it: (published rate [Hz], worst command gap [s], longest callback [s cpu])."""
    out = []
    for before, d in zip(diags, diags[1:]):
        if d['loads_pending'] == '1':
            rate = ((int(d['commands_published']) - int(before['commands_published']))
                    / (d['stamp'] - before['stamp']))
            out.append((rate, float(d['command_gap_max']), float(d['callback_cpu_max'])))
    return out


def test_hot_swap_of_a_large_file_keeps_the_loop_commanding(tmp_path):
    save_controller(tmp_path / 'pi.yaml', ifir_spec(0.5, 5.0))
    big_update = _large_file(tmp_path / 'big_update.yaml', 1e-6)
    big_param = _large_file(tmp_path / 'big_param.yaml', 2e-6)
    params = write_params(tmp_path / 'p.yaml', {
        # The shortest diagnostics window the node allows: a load of 0.25 s (what a fast machine
        # takes for this file) still spans several windows. At SCHED_FIFO where granted, as on the
        # robot: the command gaps are bounded below.
        'bridge': dict(BRIDGE, **RT), 'controller': dict(LENIENT, controller_file=str(tmp_path / 'pi.yaml'),
                                                         diagnostics_period=0.05, **RT)})
    s = Session(tmp_path, params)
    windows = []
    try:
        update = s.graph.node.create_publisher(String, 'controller/update', LATCHED_QOS)
        s.graph.start('bridge')
        s.graph.start('controller')
        assert s.graph.spin_until(lambda: len(s.rec.commands) > 50, 40)
        assert s.track(0.3)
        n_errors = len(s.errors)
        for source, start in (('update', lambda: update.publish(String(data=big_update.read_text()))),
                              ('param', lambda: s.set_param('controller', 'controller_file',
                                                            str(big_param)))):
            t0, steal0 = time.monotonic(), steal_seconds()
            start()
            assert s.patrol(0.3, 120.0, until=lambda: f'(order 4000) from {source}' in s.graph.log(
                'controller'))
            t1 = time.monotonic()
            s.patrol(0.3, 0.6, until=lambda: False)  # the diagnostics window that holds the swap
            windows.append((source, t0, t1, s.controller_diags(since=t0), steal_seconds() - steal0))
        assert all(e == '' for e in s.errors[n_errors:]), s.errors
        assert s.track_back(0.3)  # the new law tracks
    finally:
        s.close()
    _no_traceback(s, 'bridge', 'controller')
    for source, t0, t1, diags, stolen in windows:
        loading = _loading_windows(diags)
        rates, gaps, cpu = (np.array(x) for x in zip(*loading))
        print(f'{source}: load seen for {t1 - t0:.2f} s, {len(loading)} windows; while loading: '
              f'published {rates.min():.0f}-{rates.max():.0f} Hz, worst command gap {1e3 * gaps.max():.1f} ms, '
              f'longest callback {1e3 * cpu.max():.2f} ms cpu; {1e3 * stolen:.0f} ms stolen meanwhile')
        # A load that, done inline, would stall the loop for longer than the gap bound below.
        assert len(loading) >= 4
        # The loop went on commanding while the worker loaded: an inline load leaves a gap between
        # commands as long as itself. The gap bound allows the steal on top; a loaded machine may
        # slow one window, so the rate bound is on the median. No callback of its thread ran long.
        assert gaps.max() <= load_gap_bound(t1 - t0) + stolen, (gaps, t1 - t0, stolen)
        assert np.median(rates) >= 100.0, rates
        assert cpu.max() <= CALLBACK_CPU_BOUND + stolen, (cpu, stolen)


# -- 1. no wind-up through an abort; a fresh law after ~/recover ----------------------------------
def test_no_wind_up_through_an_abort_and_a_fresh_law_after_recover(tmp_path):
    v, kp, ki, ts = 0.3, 0.5, 5.0, 0.005
    save_controller(tmp_path / 'pi.yaml', ifir_spec(kp, ki, ts))
    params = write_params(tmp_path / 'p.yaml', {
        'bridge': dict(BRIDGE, command_timeout=0.2),
        # Staleness limits above this machine's scheduling noise: the only reset is the abort's.
        'controller': {'controller_file': str(tmp_path / 'pi.yaml'), 'state_timeout': 0.1,
                       'stall_timeout': 0.2}})
    s = Session(tmp_path, params)
    try:
        s.graph.start('bridge')
        controller = s.graph.start('controller')
        assert s.graph.spin_until(lambda: len(s.rec.commands) > 50, 40)
        tick_start = s.rec.last_tick()
        assert s.track(v, 0.05), (s.errors, s.dq7())
        peak_start = np.max(np.abs([s.rec.states[k][1][6] for k in s.rec.states if k >= tick_start]))
        # Abort: the controller paused past the bridge's command timeout (communication loss).
        n_errors = len(s.errors)
        controller.send_signal(signal.SIGSTOP)
        ok = s.drive(v, 5.0, until=lambda: COMM_LOSS in s.errors[n_errors:])
        controller.send_signal(signal.SIGCONT)
        assert ok
        # Braked for about 1 s with the reference still at v, from the controller's first report
        # of the abort on (a loaded machine may take it a while to work through what queued
        # while it was stopped).
        assert s.drive(v, 10.0, until=lambda: any(
            d['robot_error'] for d in s.controller_diags()))
        t_seen = min(d['stamp'] for d in s.controller_diags() if d['robot_error'])
        s.drive(v, 1.0)
        t_recover = time.time()
        assert s.call(Trigger, 'bridge/recover', Trigger.Request()).success
        braked = np.array([c[6] for c in s.rec.commands_sent(after=t_seen, before=t_recover)])
        tick_recover = round(t_recover * 1000)
        s.drive(v, 2.5)  # joint 7 has about 3 rad of room at 0.3 rad/s: keep the run short
        assert s.rec.wait_for_states(until=time.time())
    finally:
        s.close()
    _no_traceback(s, 'bridge', 'controller')
    assert braked.size > 50
    # The braked arm does not move, so the safe torque -D dq is zero: nothing was integrated.
    assert np.max(np.abs(braked)) < 0.01, np.max(np.abs(braked))
    # The law starts afresh at recovery: its first commands are what a start from rest gives
    # (kp e plus at most N ticks of ki ts e, e <= v), not the integral of the error held through
    # the brake (ki ts v per tick of it), which is what an overshoot after recovery would come from.
    # Judged on the commands, not on the arm's peak: a loaded machine's scheduling delays alone
    # give a normally scheduled 200 Hz loop some overshoot.
    n_first = 20
    law = [c[6] for c in s.rec.commands_sent(after=t_recover) if abs(c[6]) > 0.01][:n_first]
    fresh = kp * v + n_first * ki * ts * v
    wound = ki * ts * v * (t_recover - t_seen) / ts
    after = np.array([s.rec.states[k][1][6] for k in sorted(s.rec.states) if k > tick_recover])
    print(f'first |tau7| after recover up to {np.max(np.abs(law)):.3f} Nm (fresh law at most '
          f'{fresh:.3f}, wound up through the brake {wound:.3f}); peak |dq7| after recover '
          f'{np.max(np.abs(after)):.3f} rad/s for {v} (start-up peak {peak_start:.3f}); braked '
          f'|tau7| max {np.max(np.abs(braked)):.2e} Nm')
    assert len(law) == n_first
    assert np.max(np.abs(law)) <= fresh < 0.5 * wound, (law, fresh, wound)
    assert abs(np.mean(after[-300:]) - v) < 0.05, s.errors  # and it tracks again


# -- a stalled loop answers with the safe torque, not the last command -----------------
def test_a_stalled_controller_loop_resumes_with_the_safe_torque(tmp_path):
    save_controller(tmp_path / 'pi.yaml', ifir_spec(0.5, 5.0))
    params = write_params(tmp_path / 'p.yaml', {
        'bridge': dict(BRIDGE, command_timeout=1.0),
        'controller': {'controller_file': str(tmp_path / 'pi.yaml'), 'diagnostics_period': 0.2,
                       'state_timeout': 0.2, 'stall_timeout': 0.2}})
    s = Session(tmp_path, params)
    try:
        s.graph.start('bridge')
        controller = s.graph.start('controller')
        assert s.graph.spin_until(lambda: len(s.rec.commands) > 50, 40)
        assert s.track(0.4)
        controller.send_signal(signal.SIGSTOP)
        t_stopped = wait_stopped(controller)
        s.drive(0.4, 0.3)
        controller.send_signal(signal.SIGCONT)
        assert s.graph.spin_until(lambda: len(s.rec.commands_sent(after=t_stopped)) >= 2, 5)
        first = s.rec.commands_sent(after=t_stopped)[:2]
        t_cont, t_cont_wall = time.monotonic(), time.time()
        assert s.drive(0.4, 5.0, until=lambda: any(int(d['count_stalls']) >= 1
                                                   for d in s.controller_diags(since=t_cont)))
        assert s.rec.wait_for_states(until=t_cont_wall + 0.5)
    finally:
        s.close()
    _no_traceback(s, 'bridge', 'controller')
    kd = np.array(CONTROLLER_SCHEMA.get('posture_kd').default)
    # The safe torque of the newest state it had on resuming (one queued during the stop, or one
    # just after). The stop may land in the microseconds between the node's last freshness check
    # and the middleware's send: that one command in flight goes out first.
    assert any(damps_a_recent_state(s.rec, tau, kd, until=t_cont_wall + 0.5, window=1.5)
               for tau in first)


# -- a pause of the whole host is not the controller's communication loss -------------
def test_a_host_pause_skips_ticks_and_a_controller_pause_still_aborts(tmp_path):
    # Both paused for longer than the old catch-up race allowed (half the 50 ms timeout, under the
    # 0.1 s after which the bridge never raced): no abort, the bridge counts the skipped ticks.
    # Then the controller alone, as long: the robot runs on and aborts. SCHED_FIFO for both, so
    # that the machine's load does not stall either beside the pauses under test.
    pause = 0.07
    save_controller(tmp_path / 'pi.yaml', ifir_spec(0.5, 5.0))
    params = write_params(tmp_path / 'p.yaml', {
        'bridge': dict(BRIDGE, command_timeout=0.05, **RT),
        'controller': dict(LENIENT, controller_file=str(tmp_path / 'pi.yaml'), **RT)})
    s = Session(tmp_path, params)

    def bridge_diags():
        return [d for _, name, _, d in s.diags if name == 'bridge']
    try:
        bridge = s.graph.start('bridge')
        controller = s.graph.start('controller')
        assert s.graph.spin_until(lambda: len(s.rec.commands) > 50, 40)
        assert s.track(0.3)
        n_errors, n_diags = len(s.errors), len(bridge_diags())
        for proc in (controller, bridge):
            proc.send_signal(signal.SIGSTOP)
        for proc in (controller, bridge):
            wait_stopped(proc)
        # Both are stopped from here at the latest (a loaded machine may deliver the signal late,
        # so the time it was sent is no bound): the bridge's pause lasts at least until SIGCONT.
        t_stopped = time.monotonic()
        time.sleep(pause)
        paused = time.monotonic() - t_stopped
        for proc in (bridge, controller):
            proc.send_signal(signal.SIGCONT)
        assert s.drive(0.3, 10.0, until=lambda: any(
            int(d['overruns']) >= 1 for d in bridge_diags()[n_diags:]))
        s.drive(0.3, 1.0)
        host_pause_errors = [e for e in s.errors[n_errors:] if e]
        skipped = max(int(d['skipped_ticks']) for d in bridge_diags())
        n_errors = len(s.errors)
        controller.send_signal(signal.SIGSTOP)
        wait_stopped(controller)
        time.sleep(pause)
        controller.send_signal(signal.SIGCONT)
        assert s.drive(0.3, 10.0, until=lambda: COMM_LOSS in s.errors[n_errors:])
    finally:
        s.close()
    _no_traceback(s, 'bridge', 'controller')
    print(f'host paused at least {paused * 1e3:.1f} ms: bridge skipped {skipped} ticks; errors '
          f'{host_pause_errors}')
    assert host_pause_errors == []
    # The bridge wakes at least the pause late, less the part of a tick it was still asleep for.
    assert skipped >= int(paused * 1000) - 2


# -- 3. realtime probing: rolls off the control path; an abort makes the record invalid ----------
def _probe_reports(log):
    """(longest callback [s cpu], samples lost) of every progress line of the probe's log."""
    import re
    return [(float(cpu) * 1e-3, int(lost)) for cpu, lost in re.findall(
        r'longest callback ([0-9.]+) ms cpu; (\d+) samples lost', log)]


def test_realtime_probe_rolls_never_stall_the_loop(tmp_path):
    from ifir_ros.formats.probe_file import load_probe_data
    from ifir_ros.formats.probe_bag import read_probe_bag
    out = tmp_path / 'probe_out'
    params = write_params(tmp_path / 'p.yaml', {
        'bridge': dict(BRIDGE, **RT), 'probe': dict(RT, duration=5.0, out_dir=str(out))})
    s = Session(tmp_path, params)
    done = []
    try:
        s.graph.node.create_subscription(String, 'probe/done', lambda m: done.append(m.data),
                                         LATCHED_QOS)
        steal0 = steal_seconds()
        s.graph.start('bridge')
        s.graph.start('probe')
        assert s.graph.spin_until(lambda: bool(done), 90)
        stolen = steal_seconds() - steal0
        assert all(e == '' for e in s.errors), s.errors
    finally:
        s.close()
    _no_traceback(s, 'bridge', 'probe')
    reports = _probe_reports(s.graph.log('probe'))
    print('probe progress: longest callback per 10 % [ms cpu]',
          [round(1e3 * c, 2) for c, _ in reports], 'lost', reports[-1][1])
    assert len(reports) >= 9   # one per 10 %: five rolls of 1 s happened meanwhile
    assert max(c for c, _ in reports) <= CALLBACK_CPU_BOUND + stolen, stolen
    assert reports[-1][1] == 0
    data, bag = load_probe_data(done[0]), read_probe_bag(out)
    assert data.n == bag.n == 5000 and 'invalid' not in data.meta


def test_probe_abort_marks_the_record_invalid_and_the_trainer_refuses_it(tmp_path):
    from ifir_ros.formats.probe_file import load_probe_data
    out = tmp_path / 'probe_out'
    params = write_params(tmp_path / 'p.yaml', {
        'bridge': dict(BRIDGE, command_timeout=0.2, **RT),
        'probe': dict(RT, duration=30.0, out_dir=str(out)),
        'trainer': {'order': 40, 'baselines': [], 'out_dir': str(tmp_path / 'trained'),
                    'data': str(out / 'probe.npz')}})
    s = Session(tmp_path, params)
    done = []
    try:
        s.graph.node.create_subscription(String, 'probe/done', lambda m: done.append(m.data),
                                         LATCHED_QOS)
        s.graph.start('bridge')
        probe = s.graph.start('probe')
        # A loaded machine may abort the probe by itself before 3 s; that abort is as good as
        # the one this test makes (what is checked is what the probe and trainer do after it).
        assert s.graph.spin_until(lambda: '(3.0 s recorded)' in s.graph.log('probe')
                                  or COMM_LOSS in s.errors, 60)
        if COMM_LOSS not in s.errors:
            probe.send_signal(signal.SIGSTOP)   # the probe's commands stop: communication loss
            ok = s.graph.spin_until(lambda: COMM_LOSS in s.errors, 10)
            probe.send_signal(signal.SIGCONT)
            assert ok
        assert s.wait_log('probe', 'record marked invalid', 20)
        s.graph.spin_for(2.0)  # the writer finishes the record
        s.graph.start('trainer')
        answer = s.call(Trigger, 'trainer/train', Trigger.Request(), timeout=60)
        assert s.graph.procs.dead() is None
    finally:
        s.close()
    _no_traceback(s, 'bridge', 'probe', 'trainer')
    assert not done  # an aborted record is not announced
    data = load_probe_data(out / 'probe.npz')
    assert 'communication_constraints_violation' in data.meta['invalid']
    assert not answer.success and 'meta.invalid' in answer.message, answer.message


_HELPER_SCHEDULING = """
import os, sys, threading
from ifir_ros.runtime.os_priority import normal_scheduling
try:
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
except PermissionError:
    print('no SCHED_FIFO here'); sys.exit(0)
release = threading.Event()
thread = threading.Thread(target=release.wait)       # started under the inherited SCHED_FIFO
thread.start()
normal_scheduling(7)
for tid in map(int, os.listdir('/proc/self/task')):
    print(tid, os.sched_getscheduler(tid), os.getpriority(os.PRIO_PROCESS, tid))
release.set()
"""


def test_a_helper_process_leaves_sched_fifo_on_every_thread():
    """The loader and writer processes start under the node's SCHED_FIFO, some threads already
    running: each must drop to normal scheduling at the helper's niceness, not the main thread
    alone, or a thread of theirs competes with the control loops."""
    run = subprocess.run([sys.executable, '-c', _HELPER_SCHEDULING], capture_output=True,
                         text=True, timeout=30)
    assert run.returncode == 0, run.stderr
    if 'no SCHED_FIFO' in run.stdout:
        pytest.skip('the OS refuses SCHED_FIFO here')
    rows = [tuple(map(int, line.split())) for line in run.stdout.splitlines()]
    assert len(rows) >= 2, run.stdout
    for tid, policy, nice in rows:
        assert (policy, nice) == (os.SCHED_OTHER, 7), rows
