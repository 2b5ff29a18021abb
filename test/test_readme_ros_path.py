"""The README's ROS section as a newcomer follows it: the marked ``ifir_launch`` block run line by
line, in order, and the ``ros2`` block above it checked.

The marked block runs as a script in a working directory of its own that looks like the repository
root (``config/`` and ``results/`` point at the repository's), so the parameter file's relative
paths (``probe_data/``, ``controllers/``) land there. Each line gets the test's own overrides
appended so it finishes in CI on a loaded 2-core machine: lockstep time (no wall-clock deadline
to miss), a probe of a few seconds and a short FIR. The probe-and-train line is stopped with one
Ctrl-C once ``controllers/ifir.yaml`` is written; each controller line runs beside the block's
rclpy reference publisher (the "another terminal" line), joint 7 must follow the reference of the
``ros2 topic pub`` line, and Ctrl-C stops it. Every Ctrl-C must give exit 0 and leave no process
of the graph behind.

Each line also parses with the launcher's own argument parser, names nodes that have a section in
the file, and its ``-p`` overrides pass the nodes' schemas. The ``ros2 topic pub`` lines cannot
run here (no ros2 CLI): their topic must be one the controller node of ``ros_demo.yaml`` (or of
the Cartesian configuration the README names) subscribes, with that message type, and their YAML
payload must set existing fields of that message.
"""
import importlib
import json
import os
import re
import shlex
import signal
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
import yaml

from node_report import controller_node_report

REPO = Path(__file__).resolve().parents[1]
README = (REPO / 'README.md').read_text()
MARK = '<!-- readme-ros-path:'


def ros_section():
    start = README.index('## On a ROS 2 Jazzy machine')
    return README[start:README.index('\n## ', start + 1)]


def marked_block():
    """The lines of the fenced block after the marker."""
    text = README[README.index(MARK):]
    block = text[text.index('```') + 3:]
    return block[:block.index('```')].strip().splitlines()


def marked_commands():
    """The shell lines of the marked block, comments stripped."""
    return [shlex.split(line, comments=True) for line in marked_block()
            if line.strip() and not line.lstrip().startswith('#')]


def reference_command():
    """argv of the block's rclpy reference publisher (a comment: it runs in another terminal)."""
    found = [line[line.index('python -c'):] for line in marked_block()
             if line.lstrip().startswith('#') and 'python -c' in line]
    assert len(found) == 1, 'no (or more than one) python -c reference line in the marked block'
    return [sys.executable, *shlex.split(found[0])[1:]]


def pub_lines():
    return [shlex.split(m, comments=True) for m in re.findall(r'^ros2 topic pub .*$', ros_section(),
                                                              re.M)]


def test_the_marked_block_probes_and_trains_before_it_runs_the_controller():
    from ifir_ros.launcher import _parse, nodes_in_file, override_args, parse_overrides
    from ifir_ros.params.schema import load_parameter_file, node_section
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
    return controller_node_report(
        ['-p', 'mode:=hold', *params],
        'dict(node.get_subscriber_names_and_types_by_node(node.get_name(), node.get_namespace()))')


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


# ------------------------------------------------------------------ the marked block, run
# The test's own overrides, appended to each README line so it finishes in CI. Lockstep time: the
# simulator waits for each command, so a loaded machine slows the run but cannot break it. The
# probe ticks on every state, so its bridge advances one 1 ms tick per command; the controller
# runs at 200 Hz (5 ticks per command) and, with reference_lockstep, computes each tick only once
# a reference has arrived: the README's 50 Hz publisher then paces the simulator, and no
# reference can time out between two publications however fast or slow the machine is.
PROBE_S = 3.0   # [s] recorded; 3000 samples, 600 at the trainer's 200 Hz
ORDER = 20      # FIR taps: 580 of the 600 rows count (the default 500 would skip the first 2.5 s)
PROBE_OVERRIDES = ['-p', f'probe.duration:={PROBE_S}', '-p', f'trainer.order:={ORDER}',
                   '-p', 'bridge.time_mode:=lockstep', '-p', 'bridge.lockstep_period_ticks:=1']
CONTROLLER_OVERRIDES = ['-p', 'bridge.time_mode:=lockstep', '-p', 'bridge.lockstep_period_ticks:=5',
                        '-p', 'controller.time_mode:=lockstep',
                        '-p', 'controller.reference_lockstep:=true']
# Joint 7 follows the reference when its mean velocity over simulated [0.8, 1.0] s is within 10 %
# of it. The law sees the reference rate-limited (10 rad/s^2: 0.05 s to 0.5 rad/s) and is trained
# to M_r = 1/(0.05 s + 1), which is within e^-15 of the step by 0.8 s; the 10 % is for the
# trained loop's own error, the 1 m plate's sway and the velocity noise. Simulated time: in
# lockstep the bound holds whatever the machine's load.
TRACK_FROM, TRACK_TO, TRACK_TOL = 0.8, 1.0, 0.10
# Wall-clock bounds, generous for a loaded 2-core machine. Idle, line 1 takes about 15 s from
# start to Ctrl-C, a controller line about 10 s (the 200 references of 1 s simulated take 4 s).
# GONE_TIMEOUT: a node's helper process (the probe's writer) may outlive its node by its join.
TRAIN_TIMEOUT, TRACK_TIMEOUT, STOP_TIMEOUT, GONE_TIMEOUT = 240.0, 120.0, 30.0, 10.0


def _launcher():
    """argv of the ``ifir_launch`` console script beside this Python (its module without one)."""
    script = Path(sys.executable).with_name('ifir_launch')
    return [str(script)] if script.exists() else [sys.executable, '-m', 'ifir_ros.launcher']


def _group_members(pgids):
    """pids of the running processes whose process group is one of ``pgids``."""
    found = []
    for stat in Path('/proc').glob('[0-9]*/stat'):
        try:
            fields = stat.read_text().rsplit(')', 1)[1].split()
        except OSError:
            continue   # gone meanwhile
        if fields[0] != 'Z' and int(fields[2]) in pgids:
            found.append(int(stat.parent.name))
    return found


class Launch:
    """One README line run by ``ifir_launch`` in ``cwd`` (output in ``cwd/<name>.log``).

    Each node runs in a session of its own (the supervisor's), so killing the launcher's group
    would not reach them: `kill` also kills every process of the groups of the nodes it started.
    """

    def __init__(self, cwd, argv, env, name):
        self.log_path = cwd / f'{name}.log'
        self._out = open(self.log_path, 'w')
        self.proc = subprocess.Popen(_launcher() + argv[1:], cwd=cwd, env=env, stdout=self._out,
                                     stderr=subprocess.STDOUT, start_new_session=True)

    def text(self):
        return self.log_path.read_text(errors='replace')

    def node_groups(self):
        """The process groups of the nodes the launcher said it started (one per node)."""
        return {int(pid) for pid in re.findall(r'\[ifir_launch\] started \w+ \(pid (\d+)\)',
                                               self.text())}

    def running(self):
        return self.proc.poll() is None

    def ctrl_c(self):
        """What Ctrl-C at its terminal does: SIGINT to the launcher's group; its exit code."""
        os.killpg(self.proc.pid, signal.SIGINT)
        return self.proc.wait(STOP_TIMEOUT)

    def kill(self):
        """SIGKILL the launcher and every process of its nodes' groups that is still running."""
        if self.running():
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait()
        for pid in _group_members(self.node_groups()):
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        self._out.close()


@contextmanager
def launched(cwd, argv, env, name):
    """A `Launch` that is killed, with its nodes, however the block ends (also on SIGTERM, e.g.
    from ``timeout``, which otherwise ends pytest without running any ``finally``)."""
    def on_term(signum, frame):
        raise SystemExit(f'SIGTERM while {name} ran')
    previous = signal.signal(signal.SIGTERM, on_term)
    run = Launch(cwd, argv, env, name)
    try:
        yield run
    finally:
        run.kill()
        signal.signal(signal.SIGTERM, previous)


def _wait(predicate, timeout, run):
    """Poll ``predicate`` until true; False on timeout or when the launcher exits first."""
    end = time.monotonic() + timeout
    while time.monotonic() < end and run.running():
        if predicate():
            return True
        time.sleep(0.2)
    return predicate()


def _stop_cleanly(run):
    """Ctrl-C as the README says: exit 0, the shutdown said, no traceback, no process left."""
    assert run.running(), f'the launcher exited before Ctrl-C:\n{run.text()}'
    groups = run.node_groups()
    code = run.ctrl_c()
    text = run.text()
    assert code == 0, text
    assert '[ifir_launch] shutting down' in text and 'Traceback' not in text, text
    end = time.monotonic() + GONE_TIMEOUT
    while _group_members(groups) and time.monotonic() < end:
        time.sleep(0.1)
    assert _group_members(groups) == [], f'processes of the graph left running:\n{text}'


def _line_graph(cwd, argv):
    """(nodes, parameter file, overrides) of one README line, paths as seen from ``cwd``."""
    from ifir_ros.launcher import _parse, nodes_in_file, parse_overrides
    args = _parse(argv[1:])
    path = cwd / args.experiment
    nodes = args.nodes.split(',') if args.nodes else nodes_in_file(path)
    return set(nodes), path, parse_overrides(args.overrides)


def _probe_and_train(cwd, argv, env, name):
    """The probe-and-train line: Ctrl-C once the controller is written; what it leaves behind."""
    from ifir_ros.core.passivity.controller_certificate import certify_controller
    from ifir_ros.formats.controller_file import load_controller
    from ifir_ros.params.schema import load_parameter_file, node_section
    from ifir_ros.formats.probe_file import load_probe_data
    from ifir_ros.formats.probe_bag import read_probe_bag
    _, path, _ = _line_graph(cwd, argv)
    doc = load_parameter_file(path)
    trained = cwd / node_section(doc, 'trainer')['out_dir'] / 'ifir.yaml'
    probe_dir = cwd / node_section(doc, 'probe')['out_dir']
    with launched(cwd, argv + PROBE_OVERRIDES, env, name) as run:
        # The output set is replaced as one (a symlink swap), so a file that exists is complete.
        assert _wait(trained.exists, TRAIN_TIMEOUT, run), run.text()
        _stop_cleanly(run)
    data = load_probe_data(probe_dir / 'probe.npz')
    assert data.n == round(PROBE_S * 1000) and data.ts == 0.001
    bag = read_probe_bag(probe_dir)
    assert np.array_equal(bag.u, data.u) and np.array_equal(bag.y, data.y)
    spec = load_controller(trained)
    assert spec.kind == 'ifir' and spec.order == ORDER and spec.ts == 0.005
    assert spec.passivity['certified'] is True and certify_controller(spec).certified


def _joint_reference():
    """The README's ``ros2 topic pub`` joint velocity reference: (joint index, velocity [rad/s])."""
    from sensor_msgs.msg import JointState
    for argv in pub_lines():
        rest = [a for a in argv[argv.index('pub') + 1:] if not a.startswith('-')]
        topic, kind, payload = rest[-3:]
        if kind == 'sensor_msgs/msg/JointState' and topic.endswith('reference/joint_velocity'):
            msg = JointState()
            _fill(msg, yaml.safe_load(payload), kind)
            assert len(msg.name) == len(msg.velocity) == 1, payload
            return int(msg.name[0].rsplit('joint', 1)[1]) - 1, msg.velocity[0]
    raise AssertionError('no ros2 topic pub line with a JointState joint velocity reference')


@contextmanager
def background(argv, cwd, env, log_path):
    """A process in a session of its own (another terminal), SIGKILLed with its group at the end."""
    with open(log_path, 'w') as out:
        proc = subprocess.Popen(argv, cwd=cwd, env=env, stdout=out, stderr=subprocess.STDOUT,
                                start_new_session=True)
        try:
            yield proc
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def _controller_parameters(graph, names, timeout):
    """The controller node's ``names`` parameters over its get_parameters service."""
    from rcl_interfaces.srv import GetParameters
    client = graph.node.create_client(GetParameters, '/controller/get_parameters')
    assert graph.spin_until(client.service_is_ready, timeout), 'no /controller/get_parameters'
    future = client.call_async(GetParameters.Request(names=names))
    assert graph.spin_until(future.done, timeout), 'get_parameters unanswered'
    return [v.string_value for v in future.result().values]


def _run_controller(cwd, argv, env, name):
    """A controller line with the block's reference publisher beside it: the controller runs the
    file its line names, joint 7 follows the README's reference, Ctrl-C stops it."""
    import ros_support
    from ifir_ros.core.passivity.controller_certificate import certify_controller
    from ifir_ros.formats.controller_file import load_controller
    from ifir_ros.params.schema import load_parameter_file, node_section
    _, path, overrides = _line_graph(cwd, argv)
    section = dict(node_section(load_parameter_file(path), 'controller'),
                   **overrides.get('controller', {}))
    joint, target = _joint_reference()
    graph = ros_support.Graph(cwd, path)   # only its rclpy node: the launcher starts the graph
    env = dict(env, ROS_DOMAIN_ID=str(graph.domain))
    try:
        rec = ros_support.Recorder(graph, commands=False)
        with launched(cwd, argv + CONTROLLER_OVERRIDES, env, name) as run, \
                background(reference_command(), cwd, env, cwd / f'{name}_reference.log') as ref:
            end = round(TRACK_TO * 1000)
            graph.spin_until(lambda: rec.last_tick() >= end or not run.running()
                             or ref.poll() is not None, TRACK_TIMEOUT)
            assert ref.poll() is None, (cwd / f'{name}_reference.log').read_text()
            assert rec.last_tick() >= end, f'{rec.last_tick()} ms simulated:\n{run.text()}'
            file, mode = _controller_parameters(graph, ['controller_file', 'mode'], 30)
            _stop_cleanly(run)
    finally:
        graph.close()
    # The node runs the file its line names, resolved from the working directory.
    assert (file, mode) == (section['controller_file'], 'ifir')
    spec = load_controller(cwd / file)
    assert spec.passivity['certified'] is True and certify_controller(spec).certified
    window = [rec.states[k][1][joint] for k in rec.states
              if TRACK_FROM * 1000 <= k <= TRACK_TO * 1000]
    assert len(window) > 0.5 * (TRACK_TO - TRACK_FROM) * 1000, len(window)
    print(f'{name}: {file}: joint {joint + 1} mean {np.mean(window):.4f} rad/s over '
          f'[{TRACK_FROM}, {TRACK_TO}] s (reference {target}), {len(window)} states')
    assert abs(np.mean(window) - target) < TRACK_TOL * abs(target), (np.mean(window), target)


def test_the_marked_block_runs_in_order_as_a_script(tmp_path):
    """Every line of the marked block, in the README's order, in a directory like the repository
    root: what line 1 trains is what line 2 runs; line 3 finds the committed controller."""
    pytest.importorskip('rclpy')
    from ifir_ros.supervisor import fresh_domain_id, graph_env
    for name in ('config', 'results'):
        (tmp_path / name).symlink_to(REPO / name, target_is_directory=True)
    env = graph_env(fresh_domain_id())
    for i, argv in enumerate(marked_commands(), 1):
        nodes, _, _ = _line_graph(tmp_path, argv)
        if 'probe' in nodes:
            _probe_and_train(tmp_path, argv, env, f'line{i}')
        elif 'controller' in nodes:
            _run_controller(tmp_path, argv, env, f'line{i}')
        else:
            pytest.fail(f'line {i} runs neither the probe nor the controller: {argv}')
