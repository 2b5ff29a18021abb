"""The bridge process alone, driven by the test as its controller: invalid commands are dropped and
the last valid one is held (lockstep makes every tick observable)."""
import numpy as np
import pytest

pytest.importorskip('rclpy')

from std_msgs.msg import Float64MultiArray  # noqa: E402

from ros_support import Graph, Recorder, write_params
from ifir_ros.nodes.common import COMMAND_QOS
from sim_bridge.pipeline import lowpass_gain


def test_nan_and_wrong_length_commands_are_dropped_and_last_valid_held(tmp_path):
    params = write_params(tmp_path / 'p.yaml', {'bridge': {
        'time_mode': 'lockstep', 'lockstep_period_ticks': 5, 'pose': 'joint_space', 'payload': 'none'}})
    graph = Graph(tmp_path, params)
    try:
        rec = Recorder(graph, commands=False)
        applied = Recorder(graph, commands=False,
                           topic='franka_robot_state_broadcaster/desired_joint_states')
        pub = graph.node.create_publisher(Float64MultiArray, 'effort_controller/commands', COMMAND_QOS)
        graph.start('bridge')
        assert graph.spin_until(lambda: 0 in rec.states and pub.get_subscription_count() > 0, 30)
        tau = [0.0] * 6 + [0.3]
        pub.publish(Float64MultiArray(data=tau))
        assert graph.spin_until(lambda: rec.last_tick() >= 5, 10)
        for bad in ([0.0] * 6 + [float('nan')], [0.3] * 6, [0.0] * 6 + [float('inf')], [1.0] * 8):
            pub.publish(Float64MultiArray(data=bad))
        graph.spin_for(1.0)
        # Dropped commands do not count as the command of the next period: no tick advanced.
        assert rec.last_tick() == 5
        pub.publish(Float64MultiArray(data=tau))
        assert graph.spin_until(lambda: min(rec.last_tick(), applied.last_tick()) >= 10, 10)
        log = graph.log('bridge')
        assert 'non_finite' in log and 'wrong_length' in log
    finally:
        graph.close()
    # The applied torque is the libfranka low-pass of the one held valid command, tick after tick.
    a = lowpass_gain(0.001, 100.0)
    for k in range(1, 11):
        effort = applied.states[k][2]
        assert np.isclose(effort[6], 0.3 * (1.0 - (1.0 - a) ** k), rtol=1e-9, atol=1e-12), k
        assert np.allclose(effort[:6], 0.0, atol=1e-12)


def test_reset_service_restores_the_pose_and_time_keeps_increasing(tmp_path):
    from std_msgs.msg import String
    from std_srvs.srv import Trigger
    from ifir_ros.nodes.common import LATCHED_QOS
    from ifir_ros.runtime.lockstep import initial_state
    from sim_bridge import Fr3Sim
    params = write_params(tmp_path / 'p.yaml', {'bridge': {
        'time_mode': 'lockstep', 'lockstep_period_ticks': 5, 'pose': 'joint_space', 'payload': 'none'}})
    graph = Graph(tmp_path, params)
    errors = []
    try:
        rec = Recorder(graph, commands=False)
        graph.node.create_subscription(String, 'franka/error', lambda m: errors.append(m.data),
                                       LATCHED_QOS)
        pub = graph.node.create_publisher(Float64MultiArray, 'effort_controller/commands', COMMAND_QOS)
        reset = graph.node.create_client(Trigger, 'bridge/reset')
        recover = graph.node.create_client(Trigger, 'bridge/recover')
        graph.start('bridge')
        assert graph.spin_until(lambda: 0 in rec.states and pub.get_subscription_count() > 0
                                and reset.service_is_ready(), 30)
        for period in range(1, 5):
            pub.publish(Float64MultiArray(data=[0.0] * 6 + [1.0]))
            assert graph.spin_until(lambda: rec.last_tick() >= 5 * period, 10)
        moved = rec.states[20][0][6]
        future = reset.call_async(Trigger.Request())
        assert graph.spin_until(lambda: future.done() and rec.last_tick() > 20, 10)
        assert future.result().success
        answer = recover.call_async(Trigger.Request())
        assert graph.spin_until(answer.done, 10)
        assert answer.result().message == 'no error'
        # The bridge's latched '' reaches this subscriber when discovery matches it, which on a
        # loaded machine can come after the calls above: wait for it, not for luck.
        assert graph.spin_until(lambda: errors, 10)
    finally:
        graph.close()
    assert errors[-1] == ''
    after = rec.last_tick()
    assert after == 25  # the next period boundary after tick 20: published time never goes back
    fresh = initial_state(Fr3Sim(payload='none', pose='joint_space'))
    assert abs(moved - fresh.q[6]) > 1e-4  # the command had moved joint 7 ...
    assert np.array_equal(rec.states[after][0], fresh.q)  # ... and the reset put it back exactly
