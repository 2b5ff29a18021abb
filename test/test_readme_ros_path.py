"""The README's ROS section as a newcomer follows it: the marked ``ifir_launch`` block and the
``ros2`` block above it, checked in order without running the realtime graph.

Each ``ifir_launch`` line parses with the launcher's own argument parser, names nodes that have a
section in the file, and its ``-p`` overrides pass the nodes' schemas; the probe-and-train step
comes before the controller step, and the trainer writes what the controller loads. The ``ros2
topic pub`` lines cannot run here (no ros2 CLI): their topic must be one the controller node of
``ros_demo.yaml`` (or of the Cartesian configuration the README names) subscribes, with that
message type, and their YAML payload must set existing fields of that message.
"""
import importlib
import json
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
README = (REPO / 'README.md').read_text()
MARK = '<!-- readme-ros-path:'


def ros_section():
    start = README.index('## On a ROS 2 Jazzy machine')
    return README[start:README.index('\n## ', start + 1)]


def marked_commands():
    """The shell lines of the fenced block after the marker, comments stripped."""
    text = README[README.index(MARK):]
    block = text[text.index('```') + 3:]
    block = block[:block.index('```')]
    return [shlex.split(line, comments=True) for line in block.strip().splitlines()
            if line.strip() and not line.lstrip().startswith('#')]


def pub_lines():
    return [shlex.split(m, comments=True) for m in re.findall(r'^ros2 topic pub .*$', ros_section(),
                                                              re.M)]


def test_the_marked_block_probes_and_trains_before_it_runs_the_controller():
    from ifir_ros.launcher import _parse, nodes_in_file, override_args, parse_overrides
    from ifir_ros.interface.params import load_parameter_file, node_section
    commands = marked_commands()
    assert len(commands) >= 2 and all(c[0] == 'ifir_launch' for c in commands)
    graphs = []
    for argv in commands:
        args = _parse(argv[1:])
        path = REPO / args.experiment
        nodes = args.nodes.split(',') if args.nodes else nodes_in_file(path)
        assert set(nodes) <= set(nodes_in_file(path)), argv
        override_args(path, nodes, parse_overrides(args.overrides))   # raises on a bad one
        graphs.append((set(nodes), path, parse_overrides(args.overrides)))
    assert graphs[0][0] == {'bridge', 'probe', 'trainer'}
    assert all('controller' in g and 'probe' not in g for g, _, _ in graphs[1:])
    # The controller step loads what the training step wrote.
    doc = load_parameter_file(graphs[0][1])
    trained = Path(node_section(doc, 'trainer')['out_dir']) / 'ifir.yaml'
    _, path, overrides = graphs[1]
    assert Path(node_section(load_parameter_file(path), 'controller')['controller_file']) == trained
    # The make-demo line points at what `make demo` writes (ifir_experiment --out results/NAME).
    demo = [o['controller']['controller_file'] for _, _, o in graphs if 'controller' in o]
    make = (REPO / 'Makefile').read_text()
    out = re.search(r'ifir_experiment (\S+) --out (\S+)', make)
    assert demo == [f'{out.group(2)}/{trained}']


def test_the_ros2_launch_order_matches():
    text = ros_section()
    probe = text.index('ros2 launch ifir_ros sim_probe_train.launch.py')
    assert probe < text.index('ros2 launch ifir_ros sim_controller.launch.py')
    assert 'source install/setup.bash' in text and 'install/ifir_ros/lib/ifir_ros' in text
    assert '.venv/bin/ifir_launch' in text


def _subscriptions(params):
    """{topic: [types]} the controller node subscribes with ``params`` (mode hold)."""
    code = ('import json, rclpy\n'
            'from ifir_ros.nodes.controller import ControllerNode\n'
            f'rclpy.init(args={["--ros-args", "-p", "mode:=hold", *params]!r})\n'
            'node = ControllerNode()\n'
            'subs = node.get_subscriber_names_and_types_by_node(node.get_name(), node.get_namespace())\n'
            'print(json.dumps(dict(subs)))\n'
            'node.destroy_node()\n'
            'rclpy.try_shutdown()\n')
    env = dict(os.environ, PYTHONPATH=str(REPO), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    out = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def _fill(msg, values, where):
    """Set ``values`` (a YAML mapping) on ``msg`` field by field; a field it lacks fails."""
    for key, value in values.items():
        assert key in msg.get_fields_and_field_types(), f'{where}: no field {key!r}'
        if isinstance(value, dict):
            _fill(getattr(msg, key), value, f'{where}.{key}')
        else:
            setattr(msg, key, value)


@pytest.mark.parametrize('space', ['joint', 'cartesian', 'cartesian_unstamped'])
def test_topic_pub_lines_match_the_controller_interface(space):
    params = {'joint': ['-p', 'space:=joint'],
              'cartesian': ['-p', 'space:=cartesian'],
              'cartesian_unstamped': ['-p', 'space:=cartesian', '-p', 'reference_stamped:=false']}
    subs = _subscriptions(params[space])
    lines = pub_lines()
    assert lines, 'no ros2 topic pub line in the ROS section'
    taken = 0
    for argv in lines:
        rest = argv[argv.index('pub') + 1:]
        if '-r' in rest:   # the rate option and its value
            i = rest.index('-r')
            rest = rest[:i] + rest[i + 2:]
        topic, kind, payload = rest[:3]
        if subs.get(topic) != [kind]:
            continue
        taken += 1
        package, _, name = kind.split('/')
        msg = getattr(importlib.import_module(f'{package}.msg'), name)()
        _fill(msg, yaml.safe_load(payload), kind)
    assert taken >= 1, (space, subs)
