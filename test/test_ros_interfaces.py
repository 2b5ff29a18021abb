"""The franka_ros2-like interfaces of the graph: tau_J effort the controller ignores, time as a driver
stamps it, the standard topics, and diagnostics levels that follow an abort in realtime."""
import time
import xml.etree.ElementTree as ET

import numpy as np
import pytest

pytest.importorskip('rclpy')

import rclpy  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from geometry_msgs.msg import PoseStamped  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray, String  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from ros_support import Graph, Recorder, ifir_spec, save_controller, write_params
from ifir_ros.nodes.common import (CLOCK_QOS, COMMAND_QOS, DIAGNOSTICS_QOS, JOINT_NAMES,
                                   LATCHED_QOS, STATE_QOS)
from sim_bridge import Fr3Sim
from sim_bridge import fr3_data as fr3


def _controller_commands(params, efforts):
    """Commands of an in-process lockstep controller fed the same states with ``efforts[k]``."""
    from ifir_ros.nodes.controller import ControllerNode
    context_args = ['--ros-args', '--params-file', str(params)]
    rclpy.init(args=context_args)
    try:
        node = ControllerNode()
        sent = []
        node.pub_cmd.publish = lambda msg: sent.append(np.array(msg.data))
        node._bridge_listens = True   # this test is the bridge: it feeds the states and takes the commands
        assert node.get_parameter('use_sim_time').value is True   # lockstep follows /clock
        q = np.array(fr3.CHECK_Q)
        for k, effort in enumerate(efforts):
            msg = JointState(name=list(JOINT_NAMES), position=(q + 1e-4 * k).tolist(),
                             velocity=[0.01 * np.sin(0.3 * k)] * 7, effort=effort)
            msg.header.stamp.sec, msg.header.stamp.nanosec = 0, k * 1_000_000
            node.on_state(msg)
        node.destroy_node()
    finally:
        rclpy.shutdown()
    return np.array(sent)


def test_controller_commands_do_not_depend_on_effort(tmp_path):
    save_controller(tmp_path / 'pi.yaml', ifir_spec(0.5, 5.0))
    params = write_params(tmp_path / 'p.yaml', {'controller': {
        'controller_file': str(tmp_path / 'pi.yaml'), 'time_mode': 'lockstep'}})
    n = 60
    gravity_like = [list(np.linspace(-30.0, 30.0, 7) + k) for k in range(n)]
    with_effort = _controller_commands(params, gravity_like)
    nan_effort = _controller_commands(params, [[float('nan')] * 7] * n)
    no_effort = _controller_commands(params, [[]] * n)
    assert len(with_effort) == n // 5 and np.abs(with_effort).max() > 0
    np.testing.assert_array_equal(with_effort, nan_effort)
    np.testing.assert_array_equal(with_effort, no_effort)


def test_realtime_controller_refuses_sim_time(tmp_path):
    from ifir_ros.nodes.common import ConfigRefused
    from ifir_ros.nodes.controller import ControllerNode
    save_controller(tmp_path / 'pi.yaml', ifir_spec(0.5, 5.0))
    params = write_params(tmp_path / 'p.yaml', {'controller': {
        'controller_file': str(tmp_path / 'pi.yaml'), 'use_sim_time': True}})
    rclpy.init(args=['--ros-args', '--params-file', str(params)])
    try:
        with pytest.raises(ConfigRefused) as err:
            ControllerNode()
    finally:
        rclpy.shutdown()
    assert err.value.field == 'use_sim_time'


def _gravity(q):
    """Gravity torque the simulated robot compensates at q (the payload-free arm)."""
    import mujoco
    sim = Fr3Sim(payload='none')
    sim.set_joint_state(q)
    mujoco.mj_forward(sim.model, sim.data)
    return sim.data.qfrc_gravcomp[:7].copy()


def test_lockstep_bridge_topics_clock_description_and_tau_j(tmp_path):
    params = write_params(tmp_path / 'p.yaml', {'bridge': {
        'time_mode': 'lockstep', 'lockstep_period_ticks': 1, 'pose': 'joint_space',
        'payload': 'none'}})
    graph = Graph(tmp_path, params)
    clocks, descriptions, slow, poses = [], [], [], []
    try:
        rec = Recorder(graph, commands=False)
        applied = Recorder(graph, commands=False,
                           topic='franka_robot_state_broadcaster/desired_joint_states')
        node = graph.node
        node.create_subscription(Clock, '/clock', lambda m: clocks.append(m.clock), CLOCK_QOS)
        node.create_subscription(String, 'robot_description',
                                 lambda m: descriptions.append(m.data), LATCHED_QOS)
        subs = [node.create_subscription(JointState, '/joint_states', slow.append, STATE_QOS),
                node.create_subscription(PoseStamped, 'franka_robot_state_broadcaster/current_pose',
                                         poses.append, STATE_QOS),
                applied.state_sub]
        pub = node.create_publisher(Float64MultiArray, 'effort_controller/commands', COMMAND_QOS)
        graph.start('bridge')
        # Every subscription matched before the first command: the ticks it sees are all there.
        assert graph.spin_until(lambda: 0 in rec.states and pub.get_subscription_count() > 0
                                and all(sub.get_publisher_count() > 0 for sub in subs), 30)
        # Lockstep ping-pong: one command per published state, as a controller does.
        for k in range(100):
            pub.publish(Float64MultiArray(data=[0.0] * 6 + [0.2]))
            assert graph.spin_until(lambda: rec.last_tick() > k, 10), k
        assert graph.spin_until(lambda: min(rec.last_tick(), applied.last_tick()) >= 100
                                and descriptions and len(slow) >= 3, 20)
    finally:
        graph.close()
    assert ET.fromstring(descriptions[-1]).get('name') == 'fr3'
    # Simulated time on /clock and in the stamps (tick k at k ms).
    assert clocks and clocks[-1].sec == 0 and clocks[-1].nanosec % 1_000_000 == 0
    for k in (10, 50, 100):
        q, _, effort, _ = rec.states[k]
        # effort is tau_J: the applied torque plus the compensated gravity, as franka_hardware's.
        np.testing.assert_allclose(effort - applied.states[k][2], _gravity(q), atol=1e-9)
    assert abs(applied.states[100][2][6]) > 0.1 and np.abs(_gravity(rec.states[100][0])).max() > 1
    # /joint_states is the 30 Hz copy: every 33rd tick.
    ticks = [round(m.header.stamp.nanosec / 1e6) + 1000 * m.header.stamp.sec for m in slow]
    assert len(ticks) >= 3 and all(k % 33 == 0 for k in ticks) and np.all(np.diff(ticks) == 33)
    sim = Fr3Sim(payload='none')
    pose = poses[-1]
    k = round(pose.header.stamp.nanosec / 1e6)
    sim.set_joint_state(rec.states[k][0])
    p = pose.pose.position
    np.testing.assert_allclose([p.x, p.y, p.z], sim.flange_position(), atol=1e-9)
    assert pose.header.frame_id == 'base'


def _bridge_status(diags):
    return [s for m in diags for s in m.status if s.name == 'bridge']


@pytest.mark.realtime
def test_realtime_diagnostics_follow_the_abort_and_stamps_are_wall_time(tmp_path):
    params = write_params(tmp_path / 'p.yaml', {'bridge': {
        'time_mode': 'realtime', 'pose': 'joint_space', 'payload': 'none',
        'command_timeout': 0.05}})
    graph = Graph(tmp_path, params)
    diags, errors = [], []
    try:
        rec = Recorder(graph, commands=False)
        node = graph.node
        node.create_subscription(DiagnosticArray, 'diagnostics', diags.append, DIAGNOSTICS_QOS)
        node.create_subscription(String, 'franka/error', lambda m: errors.append(m.data),
                                 LATCHED_QOS)
        pub = node.create_publisher(Float64MultiArray, 'effort_controller/commands', COMMAND_QOS)
        recover = node.create_client(Trigger, 'bridge/recover')
        graph.start('bridge')
        assert graph.spin_until(lambda: rec.states and pub.get_subscription_count() > 0
                                and recover.service_is_ready(), 30)
        # Realtime: no simulated clock, and the stamps are the node's wall clock.
        assert node.count_publishers('/clock') == 0
        stamp = max(rec.states) * 1e-3
        assert abs(stamp - time.time()) < 5.0
        assert graph.spin_until(lambda: _bridge_status(diags), 10)
        before = _bridge_status(diags)[-1]
        assert before.level in (DiagnosticStatus.OK, DiagnosticStatus.WARN), before.message
        # Commands for a while, then silence: the robot's communication check aborts.
        end = time.monotonic() + 0.5
        while time.monotonic() < end:
            pub.publish(Float64MultiArray(data=[0.0] * 7))
            graph.spin_for(0.002)
        assert graph.spin_until(lambda: errors and errors[-1], 10)
        assert errors[-1] == 'communication_constraints_violation'
        n = len(diags)
        assert graph.spin_until(lambda: len(_bridge_status(diags[n:])) >= 1, 10)
        aborted = _bridge_status(diags[n:])[0]
        answer = recover.call_async(Trigger.Request())
        assert graph.spin_until(answer.done, 10) and answer.result().success
        n = len(diags)
        assert graph.spin_until(lambda: len(_bridge_status(diags[n:])) >= 2, 10)
        recovered = _bridge_status(diags[n:])[-1]
    finally:
        graph.close()
    assert aborted.level == DiagnosticStatus.ERROR
    assert 'communication_constraints_violation' in aborted.message
    values = {kv.key: kv.value for kv in aborted.values}
    assert values['error'] == 'communication_constraints_violation'
    assert values['dropped.wrong_length'] == '0' and values['dropped.non_finite'] == '0'
    for kv in aborted.values:
        assert '{' not in kv.value and kv.value != 'None', kv
    float(values['real_time_factor'])
    assert recovered.level != DiagnosticStatus.ERROR, recovered.message
    assert {kv.key: kv.value for kv in recovered.values}['error'] == ''


def _config_files():
    import glob
    import os
    here = os.path.dirname(os.path.abspath(__file__))
    return sorted(glob.glob(os.path.join(here, '..', 'config', '*.yaml')))


@pytest.mark.parametrize('path', _config_files())
def test_rclpy_and_the_cli_reader_agree_on_every_shipped_parameter_file(path):
    from ifir_ros.params.schema import load_parameter_file, node_section
    from ifir_ros.nodes.common import node_parameters_from_file
    document = load_parameter_file(path)
    # The node sections: rclpy's Python reader re-parses string values as YAML, so a quoted title
    # "a: b" in the experiment section comes back as a map; the nodes' own parameters (rcl's C
    # reader) have no such strings.
    nodes = {key.strip('/').split('/')[-1] for key in document} & {'bridge', 'controller',
                                                                    'probe', 'trainer'}
    assert nodes
    for node in nodes:
        ours = node_section(document, node)
        theirs = node_parameters_from_file(path, node)
        assert set(ours) == set(theirs), node
        for name, value in ours.items():
            expected = list(value) if isinstance(value, (list, tuple)) else value
            assert theirs[name] == expected and type(theirs[name]) is type(expected), (node, name)


def test_rclpy_reader_reparses_a_quoted_string_that_ours_keeps(tmp_path):
    from ifir_ros.params.schema import load_parameter_file, node_section
    from ifir_ros.nodes.common import node_parameters_from_file
    path = tmp_path / 'p.yaml'
    path.write_text('experiment:\n  ros__parameters:\n    title: "a: b"\n')
    assert node_section(load_parameter_file(path), 'experiment') == {'title': 'a: b'}
    assert node_parameters_from_file(path, 'experiment') == {'title': {'a': 'b'}}


def test_diagnostic_values_one_key_per_value():
    from ifir_ros.nodes.common import diagnostic_values
    values = {'ticks': 3, 'dropped': {'wrong_length': 0, 'non_finite': 2}, 'error': None,
              'ok': True, 'rtf': 0.5, 'limits': [1.5, 2]}
    assert diagnostic_values(values) == [
        ('ticks', '3'), ('dropped.wrong_length', '0'), ('dropped.non_finite', '2'),
        ('error', ''), ('ok', 'true'), ('rtf', '0.5'), ('limits.0', '1.5'), ('limits.1', '2')]


def test_levels_error_on_abort_warn_on_degraded_timing_or_drops():
    from ifir_ros.nodes.bridge_status import diagnostic_level
    good = {'period_error_p99': 1e-4, 'command_jitter_p99': 1e-3, 'window_real_time_factor': 1.0}
    assert diagnostic_level(good, None, 0, 0.005, True) == (DiagnosticStatus.OK, 'ok')
    level, message = diagnostic_level(good, 'joint_velocity_violation', 0, 0.005, True)
    assert level == DiagnosticStatus.ERROR and 'joint_velocity_violation' in message
    late = dict(good, period_error_p99=8e-4)
    level, message = diagnostic_level(late, None, 0, 0.005, True)
    assert level == DiagnosticStatus.WARN and 'tick period error p99 0.80 ms' in message
    slow = dict(good, window_real_time_factor=0.8)
    assert 'real-time factor 0.80' in diagnostic_level(slow, None, 0, 0.005, True)[1]
    jitter = dict(good, command_jitter_p99=3e-3)
    assert diagnostic_level(jitter, None, 0, 0.005, True)[0] == DiagnosticStatus.WARN
    assert diagnostic_level(good, None, 4, 0.005, True) == (
        DiagnosticStatus.WARN, '4 invalid commands dropped')
    assert diagnostic_level(good, None, 0, 0.005, True, overruns_in_window=2) == (
        DiagnosticStatus.WARN, 'the bridge paused 2 time(s) and skipped the ticks it missed')
    # Lockstep has no timing to degrade: a slow real-time factor there is no warning.
    assert diagnostic_level(slow, None, 0, 0.005, False) == (DiagnosticStatus.OK, 'ok')
    # An abort outranks everything else.
    assert diagnostic_level(late, 'x', 3, 0.005, True)[0] == DiagnosticStatus.ERROR


def test_rotation_to_quaternion_round_trip():
    from ifir_ros.nodes.bridge import rotation_to_quaternion
    sim = Fr3Sim(payload='none')
    for q in (fr3.HOME, fr3.CHECK_Q, np.array([2.0, -1.0, 2.5, -1.0, -2.5, 3.0, 2.9])):
        sim.set_joint_state(q)
        R = sim.flange_pose()[:3, :3]
        x, y, z, w = rotation_to_quaternion(R)
        back = np.array([
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
        np.testing.assert_allclose(back, R, atol=1e-9)


def test_lockstep_controller_takes_no_state_before_the_bridge_listens_to_its_commands(tmp_path):
    """A command sent before the bridge's command reader is matched is lost, and the bridge waits
    for it while re-sending a state the controller counts once: a deadlock. So states count only
    once a node that publishes them also subscribes the commands."""
    from rclpy.executors import SingleThreadedExecutor
    from ifir_ros.nodes.controller import ControllerNode
    save_controller(tmp_path / 'pi.yaml', ifir_spec(0.5, 5.0))
    params = write_params(tmp_path / 'p.yaml', {'controller': {
        'controller_file': str(tmp_path / 'pi.yaml'), 'time_mode': 'lockstep'}})
    rclpy.init(args=['--ros-args', '--params-file', str(params)])
    try:
        node = ControllerNode()
        sent = []
        node.pub_cmd.publish = lambda msg: sent.append(np.array(msg.data))
        states = rclpy.create_node('state_source').create_publisher(JointState,
                                                                    'franka/joint_states', STATE_QOS)
        executor = SingleThreadedExecutor()
        executor.add_node(node)

        tick = [0]

        def feed():   # ten states, later than every one before
            for _ in range(10):
                msg = JointState(name=list(JOINT_NAMES), position=list(fr3.CHECK_Q),
                                 velocity=[0.01] * 7)
                msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(tick[0] * 1_000_000,
                                                                        1_000_000_000)
                node.on_state(msg)
                tick[0] += 1

        end = time.monotonic() + 10
        while not node.get_publishers_info_by_topic('/franka/joint_states') and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        feed()
        assert sent == []   # a state source that does not listen to the commands
        bridge = rclpy.create_node('bridge_like')
        bridge.create_publisher(JointState, 'franka/joint_states', STATE_QOS)
        bridge.create_subscription(Float64MultiArray, 'effort_controller/commands', lambda m: None,
                                   COMMAND_QOS)
        end = time.monotonic() + 10
        while not sent and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
            feed()
        assert sent   # once the bridge listens, the controller ticks
        node.destroy_node()
    finally:
        rclpy.shutdown()
