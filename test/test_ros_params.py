"""Refused configurations: a bad parameter file names the parameter and exits 2; an uncertified
controller file is refused at start (unless allow_non_passive) and as a hot swap."""
import subprocess

import pytest

pytest.importorskip('rclpy')

from std_msgs.msg import String  # noqa: E402

from ros_support import Graph, Recorder, ifir_spec, save_controller, write_params  # noqa: E402
from ifir_ros.launcher import nodes_in_file  # noqa: E402
from ifir_ros.supervisor import fresh_domain_id, graph_env, node_command  # noqa: E402
from ifir_ros.nodes.common import LATCHED_QOS


def run_to_exit(tmp_path, node, params, timeout=30):
    path = write_params(tmp_path / f'{node}.yaml', {node: params})
    out = subprocess.run(node_command(node, path), env=graph_env(fresh_domain_id()),
                         capture_output=True, text=True, timeout=timeout)
    return out.returncode, out.stdout + out.stderr


@pytest.mark.parametrize('node, params, name', [
    ('controller', {'rate_hz': -5.0}, 'rate_hz'),
    ('controller', {'rate_hzz': 200.0}, 'rate_hzz'),
    ('bridge', {'time_mode': 'fast'}, 'time_mode'),
    ('probe', {'n_sines': 'ten'}, 'n_sines'),
    ('trainer', {'order': 0}, 'order'),
], ids=['out_of_range', 'unknown_name', 'bad_choice', 'wrong_type', 'trainer_range'])
def test_bad_parameter_is_refused_with_its_name(tmp_path, node, params, name):
    code, text = run_to_exit(tmp_path, node, params)
    assert code == 2, text
    assert f'refusing parameter {name}' in text
    assert 'Traceback' not in text


def test_uncertified_controller_file_is_refused_unless_allowed(tmp_path):
    save_controller(tmp_path / 'bad.yaml', ifir_spec(-0.5, 5.0))
    code, text = run_to_exit(tmp_path, 'controller', {'controller_file': str(tmp_path / 'bad.yaml')})
    assert code == 2 and 'controller_file' in text and 'passivity certificate fails' in text
    # With allow_non_passive the same file is accepted (the node starts and waits for states).
    path = write_params(tmp_path / 'ok.yaml', {'controller': {
        'controller_file': str(tmp_path / 'bad.yaml'), 'allow_non_passive': True}})
    graph = Graph(tmp_path, path)
    try:
        graph.start('controller')
        assert graph.spin_until(lambda: 'controller ready' in graph.log('controller'), 20)
    finally:
        graph.close()


def test_uncertified_hot_swap_is_refused_and_the_old_controller_kept(tmp_path):
    save_controller(tmp_path / 'good.yaml', ifir_spec(0.5, 5.0))
    save_controller(tmp_path / 'bad.yaml', ifir_spec(-0.5, 5.0))
    path = write_params(tmp_path / 'p.yaml', {
        'bridge': {'time_mode': 'lockstep', 'pose': 'joint_space'},
        'controller': {'time_mode': 'lockstep', 'controller_file': str(tmp_path / 'good.yaml')}})
    graph = Graph(tmp_path, path)
    try:
        rec = Recorder(graph)
        pub = graph.node.create_publisher(String, 'controller/update', LATCHED_QOS)
        graph.start('bridge')
        graph.start('controller')
        assert graph.spin_until(lambda: rec.last_tick() > 200, 30)
        pub.publish(String(data=(tmp_path / 'bad.yaml').read_text()))
        assert graph.spin_until(lambda: 'update refused' in graph.log('controller'), 10)
        tick = rec.last_tick()
        assert graph.spin_until(lambda: rec.last_tick() > tick + 200, 10)  # still controlling
    finally:
        graph.close()
    log = graph.log('controller')
    assert 'passivity certificate fails' in log and 'hot-swapped' not in log


def test_demo_parameter_file_is_valid_for_every_node():
    from pathlib import Path
    import yaml
    from ifir_ros.params.schema import ROS_BUILTIN, node_section
    from ifir_ros.params.nodes import TRAINER_SCHEMA
    from ifir_ros.params.nodes import BRIDGE_SCHEMA, CONTROLLER_SCHEMA, PROBE_SCHEMA
    doc = yaml.safe_load((Path(__file__).parents[1] / 'config' / 'ros_demo.yaml').read_text())
    schemas = {'bridge': BRIDGE_SCHEMA, 'controller': CONTROLLER_SCHEMA, 'probe': PROBE_SCHEMA,
               'trainer': TRAINER_SCHEMA}
    assert nodes_in_file(Path(__file__).parents[1] / 'config' / 'ros_demo.yaml') == list(schemas)
    for node, schema in schemas.items():
        section = node_section(doc, node)
        values = schema.validate(section, allow_unknown=ROS_BUILTIN)
        # As given; a 'strings' parameter (the trainer's data) reads one path as a list of one.
        as_given = {name: [value] if schema.get(name).type == 'strings' and isinstance(value, str) else value
                    for name, value in section.items()}
        assert all(values[name] == value for name, value in as_given.items()), node


def test_controller_file_parameter_change_is_checked_before_the_swap(tmp_path):
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter
    save_controller(tmp_path / 'good.yaml', ifir_spec(0.5, 5.0))
    save_controller(tmp_path / 'better.yaml', ifir_spec(0.8, 8.0))
    save_controller(tmp_path / 'bad.yaml', ifir_spec(-0.5, 5.0))
    path = write_params(tmp_path / 'p.yaml', {
        'controller': {'time_mode': 'lockstep', 'controller_file': str(tmp_path / 'good.yaml')}})
    graph = Graph(tmp_path, path)
    results = {}
    try:
        client = graph.node.create_client(SetParameters, 'controller/set_parameters')
        graph.start('controller')
        assert graph.spin_until(client.service_is_ready, 30)
        for name in ('bad', 'better'):
            request = SetParameters.Request(parameters=[
                Parameter('controller_file', value=str(tmp_path / f'{name}.yaml')).to_parameter_msg()])
            future = client.call_async(request)
            assert graph.spin_until(future.done, 10)
            results[name] = future.result().results[0]
    finally:
        graph.close()
    assert not results['bad'].successful and 'passivity certificate fails' in results['bad'].reason
    assert results['better'].successful
    assert 'hot-swapped to ' + str(tmp_path / 'better.yaml') in graph.log('controller')
