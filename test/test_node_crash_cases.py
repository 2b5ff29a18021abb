"""Node crash cases: each bad parameter or request is a named error, never a traceback.

Start-up refusals exit 2 with the parameter's name (the nodes' contract for a refused
configuration); a bad ``~/train`` request is answered with the named error and the trainer stays up.
"""
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip('rclpy')

from std_srvs.srv import Trigger  # noqa: E402

from ros_support import Graph, write_params  # noqa: E402
from ifir_ros.core.probe_data import ProbeData  # noqa: E402
from ifir_ros.formats.probe_file import save_probe_data  # noqa: E402
from ifir_ros.supervisor import fresh_domain_id, graph_env, node_command  # noqa: E402
from test_training import plant_data  # noqa: E402


def _run(name, params, *ros_args, timeout=120):
    run = subprocess.run(node_command(name, params, ros_args), env=graph_env(fresh_domain_id()),
                         capture_output=True, text=True, timeout=timeout)
    return run.returncode, run.stdout + run.stderr


@pytest.mark.parametrize('node, section, ros_args, field', [
    ('controller', {'controller_file': 'c.yaml'}, ('-p', 'joints:=[]'), 'joints'),
    ('controller', {'controller_file': 'c.yaml'}, ('-p', 'rate_hz:=[]'), 'rate_hz'),
    ('probe', {'out_dir': '/proc/ifir_probe'}, (), 'out_dir'),
    ('probe', {'out_dir': '{tmp}/a_file'}, (), 'out_dir'),
], ids=['controller_joints_empty', 'controller_rate_empty_list', 'probe_out_dir_under_proc',
        'probe_out_dir_a_file'])
def test_bad_start_parameter_exits_2_naming_it(tmp_path, node, section, ros_args, field):
    (tmp_path / 'a_file').write_text('not a directory')
    section = {k: v.format(tmp=tmp_path) for k, v in section.items()}
    params = write_params(tmp_path / 'p.yaml', {node: section})
    code, out = _run(node, params, *ros_args)
    assert code == 2 and f'refusing parameter {field}' in out, out
    assert 'Traceback' not in out, out


def _call_train(graph):
    client = graph.node.create_client(Trigger, 'trainer/train')
    assert client.wait_for_service(timeout_sec=20)
    future = client.call_async(Trigger.Request())
    assert graph.spin_until(future.done, 120)
    return future.result()


def _set_data(graph, path):
    """Set the trainer's data: one path (a string parameter) or a list of them."""
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter
    client = graph.node.create_client(SetParameters, 'trainer/set_parameters')
    assert client.wait_for_service(timeout_sec=20)
    value = [str(p) for p in path] if isinstance(path, list) else str(path)
    future = client.call_async(SetParameters.Request(
        parameters=[Parameter('data', value=value).to_parameter_msg()]))
    assert graph.spin_until(future.done, 20) and future.result().results[0].successful


def test_the_trainer_trains_one_controller_on_a_list_of_records(tmp_path):
    """data: [a, b] in the file trains on both (training.json names two conditions); a list set at
    run time too, and a bad record in it is named by its path; the node stays up."""
    import json
    for name, J in (('long', 0.1), ('short', 0.25)):
        save_probe_data(tmp_path / f'{name}.npz', plant_data(seconds=6.0, J=J))
    good = plant_data(seconds=6.0)
    save_probe_data(tmp_path / 'aborted.npz', ProbeData(good.u, good.y, good.ts,
                                                        meta={'invalid': 'robot aborted'}))
    out = tmp_path / 'controllers'
    params = write_params(tmp_path / 'p.yaml', {'trainer': {
        'order': 20, 'baselines': ['pid'], 'out_dir': str(out),
        'data': [str(tmp_path / 'long.npz'), str(tmp_path / 'short.npz')]}})
    graph = Graph(tmp_path, params)
    try:
        graph.start('trainer')
        both = _call_train(graph)
        conditions = len(json.loads((out / 'training.json').read_text())['data']['conditions'])
        _set_data(graph, [tmp_path / 'short.npz', tmp_path / 'aborted.npz'])
        bad = _call_train(graph)
        assert graph.procs.dead() is None
    finally:
        graph.close()
    assert both.success and conditions == 2, both.message
    assert not bad.success and f'meta.invalid: {tmp_path / "aborted.npz"}' in bad.message, bad.message


def test_bad_train_requests_are_answered_and_the_trainer_stays_up(tmp_path):
    good = plant_data(seconds=6.0)
    save_probe_data(tmp_path / 'good.npz', good)
    np.savez(tmp_path / 'text.npz', u=np.array([['a']] * 6000), y=good.y, ts=0.001)
    save_probe_data(tmp_path / 'short_last.npz', ProbeData(
        good.u, good.y, good.ts, segments=np.array([0, len(good.u) - 2])))
    braked = ProbeData(good.u, 1e-4 * np.random.default_rng(0).normal(size=good.y.shape), good.ts)
    save_probe_data(tmp_path / 'braked.npz', braked)
    save_probe_data(tmp_path / 'aborted.npz', ProbeData(
        good.u, good.y, good.ts, meta={'invalid': 'robot aborted: communication_constraints_violation'}))
    (tmp_path / 'out_file').write_text('a file where the output directory should be')
    params = write_params(tmp_path / 'p.yaml', {'trainer': {
        'order': 40, 'baselines': [], 'out_dir': str(tmp_path / 'out_file'),
        'data': str(tmp_path / 'good.npz')}})
    graph = Graph(tmp_path, params)
    answers = {}
    try:
        graph.start('trainer')
        answers['out_dir_a_file'] = _call_train(graph)
        for name in ('text', 'short_last', 'braked', 'aborted'):
            _set_data(graph, tmp_path / f'{name}.npz')
            answers[name] = _call_train(graph)
        assert graph.procs.dead() is None
    finally:
        graph.close()
    log = graph.log('trainer')
    assert 'Traceback' not in log, log
    expected = {'out_dir_a_file': 'out', 'text': 'u: ', 'short_last': 'segments: ',
                'braked': 'y: ', 'aborted': 'meta.invalid: '}
    for name, field in expected.items():
        assert not answers[name].success and field in answers[name].message, (name, answers[name])


_SIGINT_RACE = """
import os, random, signal, sys, threading, time
from rclpy.node import Node
from std_msgs.msg import String
from ifir_ros.nodes.common import run_node, running

def spin(node, executor):
    pub = node.create_publisher(String, 'chatter', 10)
    node.create_subscription(String, 'chatter', lambda msg: None, 10)
    delay = random.Random(int(sys.argv[2])).uniform(0.0, 0.05)
    threading.Timer(delay, os.kill, (os.getpid(), signal.SIGINT)).start()
    while running():                  # publishes back to back, as the bridge's loop does
        pub.publish(String(data='x'))
        executor.spin_once(timeout_sec=0.0)
    if sys.argv[1] == 'fails':
        raise RuntimeError('the loop failed')
    print('loop ended', flush=True)

run_node(lambda: Node('race'), spin=spin)
"""


@pytest.mark.parametrize('seed', range(6))
def test_sigint_at_any_instant_of_a_publishing_loop_ends_the_node_cleanly(seed):
    """SIGINT lands while the loop publishes and takes callbacks: the loop sees the stop, the node
    is torn down in order (no publication on a dead context, no executor destroyed with the node
    still in it, which aborts the process), exit 0."""
    run = subprocess.run([sys.executable, '-c', _SIGINT_RACE, 'ok', str(seed)], capture_output=True,
                         text=True, timeout=60, env=graph_env(fresh_domain_id()))
    out = run.stdout + run.stderr
    assert run.returncode == 0 and 'loop ended' in out and 'Traceback' not in out, out


def test_a_loop_that_fails_is_still_reported_after_a_stop():
    run = subprocess.run([sys.executable, '-c', _SIGINT_RACE, 'fails', '0'], capture_output=True,
                         text=True, timeout=60, env=graph_env(fresh_domain_id()))
    out = run.stdout + run.stderr
    assert run.returncode != 0 and 'the loop failed' in out, out


_GC_PROBE = """
import gc
from rclpy.node import Node
from ifir_ros.nodes.common import request_stop, run_node

def spin(node, executor):
    print('frozen', gc.get_freeze_count(), 'enabled', gc.isenabled(), flush=True)
    request_stop()

run_node(lambda: Node('gc_probe'), spin=spin)
"""


def test_run_node_freezes_the_start_up_objects_before_the_loop():
    """A full collection walks every tracked object (~27 ms for a bridge's ~100,000 start-up
    ones, over the 20 ms communication timeout); run_node freezes what start-up left, and the
    collector stays on for what the loop allocates (disabling it would leak reference cycles)."""
    run = subprocess.run([sys.executable, '-c', _GC_PROBE], capture_output=True, text=True,
                         timeout=60, env=graph_env(fresh_domain_id()))
    out = run.stdout + run.stderr
    assert run.returncode == 0, out
    words = out.split()
    frozen, enabled = int(words[words.index('frozen') + 1]), words[words.index('enabled') + 1]
    assert frozen > 20000, out        # rclpy, its messages and the node: tens of thousands
    assert enabled == 'True', out
