"""The realtime bridge process alone: its brakes hold the arm until a command arrives, and a second
publisher on the command topic is reported (WARN) in its diagnostics."""
import time

import numpy as np
import pytest

pytest.importorskip('rclpy')
pytestmark = pytest.mark.realtime   # graphs on the wall clock: run one at a time (conftest.py)

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from std_msgs.msg import Float64MultiArray, String  # noqa: E402

from ros_support import Graph, Recorder, write_params  # noqa: E402
from ifir_ros.experiment.config import find_experiment  # noqa: E402
from ifir_ros.params.schema import load_parameter_file, node_section  # noqa: E402
from ifir_ros.nodes.common import COMMAND_QOS, DIAGNOSTICS_QOS, LATCHED_QOS  # noqa: E402
from sim_bridge.state import named_poses  # noqa: E402


def _bridge_status(diags):
    """(level, message, {key: value}) of each ``bridge`` status received, oldest first."""
    return [(s.level, s.message, {kv.key: kv.value for kv in s.values})
            for s in diags if s.name == 'bridge']


def _watch(graph):
    diags, errors = [], []
    graph.node.create_subscription(DiagnosticArray, 'diagnostics', lambda m: diags.extend(m.status),
                                   DIAGNOSTICS_QOS)
    graph.node.create_subscription(String, 'franka/error', lambda m: errors.append(m.data),
                                   LATCHED_QOS)
    return diags, errors


def test_realtime_bridge_holds_the_calibrated_arm_at_rest_until_a_command_then_releases(tmp_path):
    # The experiment's own bridge section (plant: calibrated, the heavy plate), run in realtime. A
    # command timeout longer than libfranka's keeps this test's Python publisher, which a loaded
    # machine may pause, from aborting the robot once it commands (not what is tested here).
    section = node_section(load_parameter_file(find_experiment('joint_nominal')), 'bridge')
    params = write_params(tmp_path / 'p.yaml', {'bridge': dict(section, time_mode='realtime',
                                                               command_timeout=0.5)})
    q0 = np.asarray(named_poses()[section['pose']])
    graph = Graph(tmp_path, params)
    try:
        rec = Recorder(graph, commands=False)
        diags, errors = _watch(graph)
        pub = graph.node.create_publisher(Float64MultiArray, 'effort_controller/commands', COMMAND_QOS)
        graph.start('bridge')
        assert graph.spin_until(lambda: len(rec.states) > 0, 60)
        first = min(rec.states)
        # 3 s of the robot's own time with no controller (unbraked, the plate pulls fr3_joint6 into
        # its limit within 0.74 s), and at least two diagnostics saying why it stays.
        assert graph.spin_until(lambda: rec.last_tick() - first >= 3000 and sum(
            d[2].get('brakes') == 'engaged' for d in _bridge_status(diags)) >= 2, 60)
        braked = dict(rec.states)
        assert not any(errors), errors
        assert 'brakes engaged until the first valid command' in graph.log('bridge')
        # Then a plain torque publisher commands zero torque: the brakes open and the arm moves.
        moved = lambda: any(np.max(np.abs(q - q0)) > 0.05 for q, *_ in rec.states.values())  # noqa
        end = time.monotonic() + 30
        while not moved() and time.monotonic() < end:
            pub.publish(Float64MultiArray(data=[0.0] * 7))
            graph.spin_for(0.01)
        assert moved()
        # (Unheld, the plate then pulls the arm into a limit: an abort, which is the point.)
        assert 'brakes released: a valid command arrived' in graph.log('bridge')
    finally:
        graph.close()
    q = np.array([s[0] for s in braked.values()])
    dq = np.array([s[1] for s in braked.values()])
    assert len(braked) > 1000
    np.testing.assert_allclose(q, np.broadcast_to(q0, q.shape), atol=1e-3)   # at the start pose
    assert np.max(np.abs(dq)) < 0.01                                         # at rest (dq noise only)


def test_a_second_command_publisher_gives_a_warn_within_seconds(tmp_path):
    params = write_params(tmp_path / 'p.yaml', {'bridge': {
        'time_mode': 'realtime', 'pose': 'joint_space', 'payload': 'none', 'command_timeout': 0.5}})
    graph = Graph(tmp_path, params)
    try:
        diags, _ = _watch(graph)
        first = graph.node.create_publisher(Float64MultiArray, 'effort_controller/commands',
                                            COMMAND_QOS)
        graph.start('bridge')
        assert graph.spin_until(lambda: any(d[2].get('command_publishers') == '1'
                                            for d in _bridge_status(diags)), 60)
        assert not any('publishers on the command topic' in d[1] for d in _bridge_status(diags))
        second = graph.node.create_publisher(Float64MultiArray, 'effort_controller/commands',
                                             COMMAND_QOS)
        t_second = time.monotonic()

        def warned():
            return [d for d in _bridge_status(diags) if d[2].get('command_publishers') == '2'
                    and d[0] == DiagnosticStatus.WARN
                    and '2 publishers on the command topic' in d[1]]
        # Diagnostics come about once a second; discovery of the new endpoint takes a moment more.
        assert graph.spin_until(warned, 15)
        assert time.monotonic() - t_second < 15
        assert graph.spin_until(lambda: '2 publisher(s) on /effort_controller/commands' in
                                graph.log('bridge'), 10)
        graph.node.destroy_publisher(second)
        assert graph.spin_until(lambda: _bridge_status(diags)[-1][2].get('command_publishers') == '1',
                                15)
        assert _bridge_status(diags)[-1][2]['brakes'] == 'engaged'   # no command yet
        # Commands (zero torque: the arm alone is gravity compensated) open the brakes.
        n = len(diags)

        def released():
            first.publish(Float64MultiArray(data=[0.0] * 7))
            return any(d[2].get('brakes') == 'released' for d in _bridge_status(diags[n:]))
        assert graph.spin_until(released, 20)
    finally:
        graph.close()
