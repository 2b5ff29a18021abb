"""ifir_launch: starts the graph of an experiment file, waits for readiness, stops cleanly on
Ctrl-C, and stops everything (exit 1, naming the node) when one node dies."""
import os
import signal
import subprocess
import sys
import time

import pytest

pytest.importorskip('rclpy')

from ros_support import write_params  # noqa: E402
from ifir_ros.launcher import nodes_in_file  # noqa: E402
from ifir_ros.supervisor import fresh_domain_id, graph_env  # noqa: E402


def launch(path, *extra):
    return subprocess.Popen([sys.executable, '-m', 'ifir_ros.launcher', str(path), *extra],
                            env=graph_env(fresh_domain_id()), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True)


def wait_for_lines(proc, texts, timeout):
    """Read the launcher's output until every text has been seen; returns the output so far."""
    end = time.monotonic() + timeout
    seen, missing = [], set(texts)
    while missing and time.monotonic() < end:
        line = proc.stdout.readline()
        if not line and proc.poll() is not None:
            break
        seen.append(line)
        missing = {t for t in missing if t not in line}
    assert not missing, f'{missing} not seen:\n' + ''.join(seen)
    return ''.join(seen)


def test_launcher_waits_for_readiness_and_stops_on_ctrl_c(tmp_path):
    path = write_params(tmp_path / 'exp.yaml', {
        'bridge': {'time_mode': 'lockstep', 'pose': 'joint_space'},
        'controller': {'mode': 'hold', 'time_mode': 'lockstep'},
        'experiment': {'title': 'ignored by the launcher'}})
    assert nodes_in_file(path) == ['bridge', 'controller']
    proc = launch(path)
    try:
        head = wait_for_lines(proc, ['[ifir_launch] bridge ready', '[ifir_launch] controller ready'],
                              40)
        pids = [int(line.split('pid ')[1].rstrip(')\n')) for line in head.splitlines()
                if 'started' in line]
        assert len(pids) == 2
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, out
    assert 'shutting down' in out
    for pid in pids:  # the nodes are gone, not orphaned
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)


def test_launcher_stops_the_graph_when_a_node_dies(tmp_path):
    path = write_params(tmp_path / 'exp.yaml', {
        'bridge': {'time_mode': 'lockstep'},
        'controller': {'mode': 'hold', 'rate_hz': 5000.0}})
    proc = launch(path)
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 1
    assert 'controller died with exit code 2' in out
    assert 'refusing parameter rate_hz' in out


_FIFO_SUPERVISOR = """
import os, sys
import ifir_ros.supervisor as sup
try:
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
except PermissionError:
    print('no SCHED_FIFO here'); sys.exit(0)
sup.node_command = lambda name, params, extra=(): [
    sys.executable, '-c', 'import os; print("node policy", os.sched_getscheduler(0))']
graph = sup.Supervisor('unused.yaml', ('bridge',), log=lambda line: None)
graph.start()
print('node exit', graph.procs['bridge'].wait(timeout=30), flush=True)
"""


def test_nodes_start_under_normal_scheduling_whatever_the_supervisor_runs_under():
    """A supervisor under SCHED_FIFO (a benchmark's listener) must not hand it to the nodes: their
    start-up and the helpers they spawn would run as realtime work and trip the kernel's RT
    throttling. A node raises itself to its own realtime_priority."""
    run = subprocess.run([sys.executable, '-c', _FIFO_SUPERVISOR], capture_output=True,
                         text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    if 'no SCHED_FIFO' in run.stdout:
        pytest.skip('the OS refuses SCHED_FIFO here')
    assert f'node policy {os.SCHED_OTHER}' in run.stdout and 'node exit 0' in run.stdout, run.stdout


# ------------------------------------------------------------------ -p NODE.NAME:=VALUE
def test_override_reaches_the_node_over_the_file(tmp_path):
    """A ``-p`` override wins over the file: the controller is refused for the overridden rate
    (in the schema's range, but 1 kHz / 300 Hz is no whole number of lockstep ticks), which the
    file alone would have accepted."""
    path = write_params(tmp_path / 'exp.yaml', {
        'bridge': {'time_mode': 'lockstep'},
        'controller': {'mode': 'hold', 'rate_hz': 200.0, 'time_mode': 'lockstep'}})
    proc = launch(path, '--nodes', 'bridge,controller', '-p', 'controller.rate_hz:=300.0')
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 1, out
    assert 'refusing parameter rate_hz' in out


@pytest.mark.parametrize('item, field', [
    ('controller.rate_hz:=abc', 'controller.rate_hz'),        # wrong type
    ('controller.rate_hz:=0.5', 'controller.rate_hz'),        # below the schema's range
    ('controller.no_such:=1', 'controller.no_such'),          # unknown name
    ('probe.duration:=3.0', 'probe.duration'),                # node not in the graph
    ('controller.rate_hz=200', '-p'),                         # not NODE.NAME:=VALUE
    ('controller.mode:=[unclosed', '-p'),                     # not YAML
])
def test_override_is_refused_before_any_node_starts(tmp_path, item, field):
    path = write_params(tmp_path / 'exp.yaml', {'bridge': {'time_mode': 'lockstep'},
                                                'controller': {'mode': 'hold'}})
    proc = launch(path, '--nodes', 'bridge,controller', '-p', item)
    out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 2, out
    assert out.strip().splitlines() == [out.strip()] and out.startswith(f'ifir_launch: {field}:'), out
    assert 'started' not in out and 'Traceback' not in out


def test_override_arguments_are_what_rcl_reads_back(tmp_path):
    """The ``-p`` arguments handed to a node parse, with rcl's own reader, to the YAML values."""
    import rclpy
    from ifir_ros.launcher import override_args, parse_overrides
    path = write_params(tmp_path / 'exp.yaml', {'controller': {'mode': 'hold'},
                                                'trainer': {'ts': 0.005}})
    given = parse_overrides(['controller.controller_file:=results/x y/ifir.yaml',
                             'controller.joints:=[fr3_joint6, fr3_joint7]',
                             'controller.rate_hz:=100', 'trainer.passivity.eps:=3.0'])
    args = override_args(path, ['controller', 'trainer'], given)
    for node, expected in (('controller', {'controller_file': 'results/x y/ifir.yaml',
                                           'joints': ['fr3_joint6', 'fr3_joint7'], 'rate_hz': 100}),
                           ('trainer', {'passivity.eps': 3.0})):
        context = rclpy.Context()
        rclpy.init(args=['--ros-args', *args[node]], context=context)
        try:
            n = rclpy.create_node('probe_overrides', context=context,
                                  automatically_declare_parameters_from_overrides=True)
            assert {k: n.get_parameter(k).value for k in expected} == expected
            n.destroy_node()
        finally:
            rclpy.shutdown(context=context)
