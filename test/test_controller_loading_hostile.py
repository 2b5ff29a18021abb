"""Controller loading that never hurts the loop: oversized updates, files that are not files,
loads that take too long, and the same at start-up.

The realtime cases run bridge + controller in a private domain, as test_realtime_safety.py does,
and assert on events (the refusal and its name, the parameter in force, the diagnostics counts,
no abort) and on the worst gap between the controller's commands, with the steal of the run on
top of the bound (see CALLBACK_CPU_BOUND there). The waits for the loader's worker are long: it
runs at niceness 10, and a machine busy with other jobs gives it a small share of a core (its
start alone costs 2.5 s of CPU in imports).
"""
import os
import subprocess
import time

import numpy as np
import pytest

pytest.importorskip('rclpy')

from std_msgs.msg import String  # noqa: E402

from ros_support import ifir_spec, save_controller, write_params  # noqa: E402
from test_realtime_safety import (BRIDGE, LENIENT, RT, Session, load_gap_bound,  # noqa: E402
                                  _no_traceback)
from ifir_ros.formats.controller_file import MAX_UPDATE_BYTES  # noqa: E402
from ifir_ros.nodes.common import LATCHED_QOS  # noqa: E402
from ifir_ros.runtime.loader import ControllerLoader  # noqa: E402
from ifir_ros.runtime.os_priority import steal_seconds  # noqa: E402
from ifir_ros.supervisor import fresh_domain_id, graph_env, node_command  # noqa: E402

COMMAND_TIMEOUT = 0.02   # [s] the bridge's default command_timeout


def _slow_file(path, megabytes=3):
    """A regular YAML file whose parse alone takes far longer than a 1 s load timeout: a flow
    list of scalars, which PyYAML reads at about 8 s of CPU per MB here."""
    with open(path, 'w') as f:
        f.write('kind: ifir\nts: 0.005\nnc: 1\norder: 1\nGamma: [[5.0]]\nH: [')
        f.write(', '.join(['1.0'] * (megabytes * 250_000)))
        f.write(']\n')
    return path


def _worst_gap(rec, after, before):
    """The longest wall time between two commands the controller sent in (after, before) [s]."""
    sent = np.array(sorted(t for t in rec.sent if after < t < before))
    assert sent.size > 10, sent.size
    return float(np.max(np.diff(sent)))


def _graph(tmp_path, bridge=BRIDGE, **controller):
    """Bridge and controller at SCHED_FIFO where the OS grants it, as on the robot: these cases
    bound the command gaps a load or a refusal may cost, which a normally scheduled loop on a
    loaded machine cannot hold whatever the code does (a suite run once saw 339 ms, 0 stolen)."""
    good = tmp_path / 'pi.yaml'
    save_controller(good, ifir_spec(0.5, 5.0))
    params = write_params(tmp_path / 'p.yaml', {
        'bridge': dict(bridge, **RT), 'controller': dict(LENIENT, controller_file=str(good),
                                                         diagnostics_period=0.1, **RT, **controller)})
    s = Session(tmp_path, params)
    s.graph.start('bridge')
    s.graph.start('controller')
    assert s.graph.spin_until(lambda: len(s.rec.commands) > 50, 40)
    assert s.track(0.3)
    return s, good


def _update_subscribers(s):
    return sorted(i.node_name for i in
                  s.graph.node.get_subscriptions_info_by_topic('/controller/update'))


def _latest_diag(s, since):
    assert s.drive(0.3, 10.0, until=lambda: bool(s.controller_diags(since=since)))
    return s.controller_diags(since=since)[-1]


# -- (a) an 8 MiB controller/update: refused by name, counted, and the loop keeps commanding -----
@pytest.mark.realtime
def test_an_oversized_update_is_refused_by_name_and_the_loop_keeps_commanding(tmp_path):
    """The bridge keeps its default 20 ms ``command_timeout`` (a real FR3's 20 lost packets): the
    message is received by the loader's worker process, so its size costs the loop nothing."""
    small = tmp_path / 'small.yaml'
    save_controller(small, ifir_spec(0.6, 5.0))
    bridge = {k: v for k, v in BRIDGE.items() if k != 'command_timeout'}
    s, _ = _graph(tmp_path, bridge=bridge)
    try:
        assert s.get_param('bridge', 'command_timeout') == pytest.approx(COMMAND_TIMEOUT)
        # Received by the worker's node, not by the control process.
        assert s.graph.spin_until(lambda: _update_subscribers(s) == ['controller_update'], 300), \
            _update_subscribers(s)
        update = s.graph.node.create_publisher(String, 'controller/update', LATCHED_QOS)
        n_errors = len(s.errors)
        steal0, t0 = steal_seconds(), time.time()
        update.publish(String(data='x' * (8 << 20)))
        assert s.patrol(0.3, 60.0, until=lambda: 'controller/update: message of' in s.graph.log(
            'controller'))
        s.drive(0.3, 0.5)
        t1, stolen = time.time(), steal_seconds() - steal0
        assert s.rec.wait_for_states(until=t1)
        gap = _worst_gap(s.rec, t0, t1)
        print(f'8 MiB update: worst command gap {1e3 * gap:.1f} ms ({1e3 * stolen:.0f} ms stolen)')
        d = _latest_diag(s, since=time.monotonic())
        # Refused before anything reached the worker: nothing is pending, and it is counted.
        assert d['updates_too_large'] == '1' and d['loads_pending'] == '0', d
        assert int(d['count_rejected_loads']) >= 1, d
        # An update under the bound still goes through the worker and swaps.
        update.publish(String(data=small.read_text()))
        assert s.patrol(0.3, 300.0, until=lambda: 'from update' in s.graph.log('controller'))
        assert s.track_back(0.3)
        assert all(e == '' for e in s.errors[n_errors:]), s.errors
        assert s.graph.procs.dead() is None
    finally:
        s.close()
    _no_traceback(s, 'bridge', 'controller')
    log = s.graph.log('controller')
    assert f'message of {(8 << 20) + 9} bytes refused (limit {MAX_UPDATE_BYTES} bytes)' in log, log
    assert gap <= COMMAND_TIMEOUT + stolen, (gap, stolen)


# -- (b) controller_file / pid_file set to a FIFO or /dev/zero: refused at the set --------------
@pytest.mark.realtime
def test_a_parameter_naming_a_non_regular_file_is_refused_at_the_set(tmp_path):
    fifo = tmp_path / 'fifo.yaml'
    os.mkfifo(fifo)
    s, good = _graph(tmp_path)
    try:
        n_errors = len(s.errors)
        for name in ('controller_file', 'pid_file'):
            for path in (str(fifo), '/dev/zero'):
                before = s.get_param('controller', name)
                result = s.set_param('controller', name, path)
                assert not result.successful, (name, path)
                assert name in result.reason, result.reason
                assert 'not a regular file' in result.reason, result.reason
                assert s.get_param('controller', name) == before   # still the file in force
        assert s.get_param('controller', 'controller_file') == str(good)
        d = _latest_diag(s, since=time.monotonic())
        assert d['loads_pending'] == '0', d
        assert s.track(0.3)   # the old controller runs on
        assert all(e == '' for e in s.errors[n_errors:]), s.errors
    finally:
        s.close()
    _no_traceback(s, 'bridge', 'controller')


# -- (c) a load that takes longer than load_timeout: refused, worker replaced, loop commanding ---
@pytest.mark.realtime
def test_a_load_past_the_timeout_is_refused_and_the_parameter_set_back(tmp_path):
    slow = _slow_file(tmp_path / 'slow.yaml')
    other = tmp_path / 'other.yaml'
    save_controller(other, ifir_spec(0.6, 5.0))
    load_timeout = 1.0
    s, good = _graph(tmp_path, load_timeout=load_timeout)
    try:
        n_errors = len(s.errors)
        steal0, t0 = steal_seconds(), time.time()
        result = s.set_param('controller', 'controller_file', str(slow))
        assert result.successful   # a regular file: accepted for loading
        assert s.patrol(0.3, 300.0, until=lambda: 'load timed out after 1 s' in s.graph.log(
            'controller'))
        assert s.graph.spin_until(
            lambda: s.get_param('controller', 'controller_file') == str(good), 10)
        s.drive(0.3, 0.5)
        t1, stolen = time.time(), steal_seconds() - steal0
        assert s.rec.wait_for_states(until=t1)
        gap = _worst_gap(s.rec, t0, t1)
        d = _latest_diag(s, since=time.monotonic())
        assert d['loads_pending'] == '0' and d['loads_timed_out'] == '1', d
        # The new worker loads the next file.
        assert s.set_param('controller', 'controller_file', str(other)).successful
        assert s.patrol(0.3, 300.0, until=lambda: 'from param' in s.graph.log('controller'))
        assert s.get_param('controller', 'controller_file') == str(other)
        assert all(e == '' for e in s.errors[n_errors:]), s.errors
        assert s.graph.procs.dead() is None
    finally:
        s.close()
    _no_traceback(s, 'bridge', 'controller')
    print(f'timed-out load: worst command gap {1e3 * gap:.1f} ms ({1e3 * stolen:.0f} ms stolen)')
    # Done inline, the parse alone (tens of seconds) would stall the loop far past load_timeout.
    assert gap <= load_gap_bound(load_timeout) + stolen, (gap, stolen)


# -- at start-up: a FIFO named by controller_file or pid_file is one line and exit 2 -------------
@pytest.mark.parametrize('name,mode', [('controller_file', 'ifir'), ('pid_file', 'pid')])
def test_a_fifo_at_start_up_is_refused_by_name(tmp_path, name, mode):
    fifo = tmp_path / 'fifo.yaml'
    os.mkfifo(fifo)
    good = tmp_path / 'pi.yaml'
    save_controller(good, ifir_spec(0.5, 5.0))
    files = {'controller_file': str(good), name: str(fifo)}
    params = write_params(tmp_path / 'p.yaml', {'controller': dict(files, mode=mode)})
    try:
        run = subprocess.run(node_command('controller', params), env=graph_env(fresh_domain_id()),
                             capture_output=True, text=True, timeout=60)
    except subprocess.TimeoutExpired:   # (subprocess.run has killed it by now)
        pytest.fail('the controller node still blocked on the FIFO after 60 s')
    out = (run.stdout + run.stderr).strip()
    refusals = [line for line in out.splitlines() if 'refusing' in line]
    assert run.returncode == 2 and 'Traceback' not in out, out
    assert len(refusals) == 1 and f'parameter {name}' in refusals[0], out
    assert 'not a regular file' in refusals[0], out


# -- the loader alone: a timed-out load, then the next one on the new worker ----------------------
def test_the_loader_times_out_a_load_and_its_new_worker_takes_the_next(tmp_path):
    slow = _slow_file(tmp_path / 'slow.yaml', megabytes=2)
    good = tmp_path / 'pi.yaml'
    save_controller(good, ifir_spec(0.5, 5.0))
    loader = ControllerLoader(timeout=1.0)
    try:
        loader.worker_pid.result(timeout=600)
        steal0 = steal_seconds()
        loader.submit(str(slow), 'slow')
        loader.submit(str(good), 'good')
        results, poll_cpu = [], []
        end = time.monotonic() + 600
        while loader.busy and time.monotonic() < end:
            time.sleep(0.01)
            cpu0 = time.thread_time()
            results += loader.poll()
            poll_cpu.append(time.thread_time() - cpu0)
        stolen = steal_seconds() - steal0
    finally:
        loader.close()
    assert [r.tag for r in results] == ['slow', 'good'], results
    slow_result, good_result = results
    assert slow_result.spec is None and 'load timed out after 1 s' in slow_result.why
    assert good_result.spec is not None and good_result.passive, good_result.why
    assert loader.timed_out == 1
    # The replacement worker starts in a thread: no poll spends the process start on its caller.
    assert max(poll_cpu) <= 0.010 + stolen, (max(poll_cpu), stolen)


# -- the loader's own update listener: a latched update published before the worker starts, the
#    size refusal, a replacement worker that skips the latched update already handled ---------
def _take(loader, n, timeout=600):
    results, end = [], time.monotonic() + timeout
    while len(results) < n and time.monotonic() < end:
        time.sleep(0.01)
        results += loader.poll()
    assert len(results) == n, results
    return results


def _gain(result):
    assert result.spec is not None and result.passive, result.why
    return float(result.spec.H[0, 0, 0])


def test_the_loader_worker_receives_updates_and_a_new_worker_skips_those_handled(tmp_path,
                                                                                  monkeypatch):
    monkeypatch.setenv('ROS_DOMAIN_ID', str(fresh_domain_id()))   # the worker inherits it
    from rclpy.context import Context
    from rclpy.node import Node
    from ifir_ros.nodes.update_listener import UpdateListener
    first, second = tmp_path / 'first.yaml', tmp_path / 'second.yaml'
    save_controller(first, ifir_spec(0.5, 5.0))
    save_controller(second, ifir_spec(0.7, 5.0))
    slow = _slow_file(tmp_path / 'slow.yaml', megabytes=3)   # about 24 s of CPU to parse
    context = Context()
    context.init([])
    node = Node('publisher', context=context, start_parameter_services=False)
    try:
        pub = node.create_publisher(String, '/ns/controller/update', LATCHED_QOS)
        pub.publish(String(data=first.read_text()))   # before the worker exists: latched
        loader = ControllerLoader(timeout=5.0, update_tag='update',
                                  listener=UpdateListener('/ns/controller/update',
                                                          'controller_update', '/ns'))
        try:
            (got,) = _take(loader, 1)
            assert got.tag == 'update' and _gain(got) == pytest.approx(0.5)
            pub.publish(String(data='x' * (8 << 20)))
            (big,) = _take(loader, 1)
            assert big.spec is None and big.too_large, big
            assert f'message of {(8 << 20) + 9} bytes refused' in big.why, big.why
            old_pid = loader.worker_pid.result(timeout=600)
            # A load past the timeout replaces the worker; the new one is latched the 8 MiB
            # update again and ignores it (no second refusal).
            loader.submit(str(slow), 'slow')
            (late,) = _take(loader, 1)
            assert late.tag == 'slow' and 'load timed out' in late.why, late
            end = time.monotonic() + 600
            while loader.replays_skipped < 1 and time.monotonic() < end:
                time.sleep(0.01)
                assert loader.poll() == []
            assert loader.replays_skipped == 1
            new_pid = loader.worker_pid.result(timeout=600)
            assert new_pid != old_pid
            pub.publish(String(data=second.read_text()))   # a new publication is loaded
            (got,) = _take(loader, 1)
            assert got.tag == 'update' and _gain(got) == pytest.approx(0.7)
            assert loader.replays_skipped == 1 and not loader.busy
        finally:
            loader.close()
    finally:
        node.destroy_node()
        context.try_shutdown()
    assert loader.listener_stopped   # its rclpy context shut down before the worker was stopped
    for pid in (old_pid, new_pid):
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)


def test_an_update_past_the_timeout_is_refused_once_and_not_loaded_again(tmp_path, monkeypatch):
    """A slow update kills its worker; the new worker is latched it again and must ignore it
    (else each worker would time out on it in turn)."""
    monkeypatch.setenv('ROS_DOMAIN_ID', str(fresh_domain_id()))
    from rclpy.context import Context
    from rclpy.node import Node
    from ifir_ros.nodes.update_listener import UpdateListener
    good = tmp_path / 'good.yaml'
    save_controller(good, ifir_spec(0.7, 5.0))
    slow_text = _slow_file(tmp_path / 'slow.yaml', megabytes=3).read_text()
    assert len(slow_text) < MAX_UPDATE_BYTES   # refused for its time, not its size
    context = Context()
    context.init([])
    node = Node('publisher', context=context, start_parameter_services=False)
    try:
        pub = node.create_publisher(String, '/controller/update', LATCHED_QOS)
        loader = ControllerLoader(timeout=1.0, update_tag='update',
                                  listener=UpdateListener('/controller/update',
                                                          'controller_update', '/'))
        try:
            loader.worker_pid.result(timeout=600)
            pub.publish(String(data=slow_text))
            (late,) = _take(loader, 1)
            assert late.tag == 'update' and 'load timed out after 1 s' in late.why, late
            end = time.monotonic() + 600
            while loader.replays_skipped < 1 and time.monotonic() < end:
                time.sleep(0.01)
                assert loader.poll() == []
            assert loader.replays_skipped == 1 and loader.timed_out == 1
            pub.publish(String(data=good.read_text()))
            (got,) = _take(loader, 1)
            assert _gain(got) == pytest.approx(0.7) and loader.timed_out == 1
        finally:
            loader.close()
    finally:
        node.destroy_node()
        context.try_shutdown()
    assert loader.listener_stopped
