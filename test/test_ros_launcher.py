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
