"""Bridge + controller processes in realtime: a Cartesian TwistStamped reference is tracked, and a
state timeout (the bridge process killed) gives the safe damping torque and an error diagnostic."""
import time

import numpy as np
import pytest

pytest.importorskip('rclpy')
pytestmark = pytest.mark.realtime   # graphs on the wall clock: run one at a time (conftest.py)

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from geometry_msgs.msg import TwistStamped  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

from ros_support import Graph, Recorder, damps_a_recent_state, ifir_spec, save_controller, write_params
from ifir_ros.core.robot.kinematics import jacobian
from ifir_ros.nodes.common import DIAGNOSTICS_QOS, REFERENCE_QOS
from ifir_ros.params.nodes import CONTROLLER_SCHEMA

# A loaded 2-core machine can stall a process for tens of ms; the test is about the nodes, not
# the robot's 20 ms watchdog.
BRIDGE = {'time_mode': 'realtime', 'command_timeout': 0.5}


def test_twist_stamped_reference_is_tracked_in_realtime(tmp_path):
    save_controller(tmp_path / 'pi3.yaml', ifir_spec(100.0, 1000.0, nc=3))
    params = write_params(tmp_path / 'p.yaml', {
        'bridge': dict(BRIDGE, pose='cartesian_train', payload='none'),
        # Generous staleness limits: this test is about the TwistStamped path, not the timeouts
        # (tested below); a scheduling stall on a loaded CI machine must not become a safe torque.
        'controller': {'space': 'cartesian', 'reference_stamped': True, 'state_timeout': 0.2,
                       'stall_timeout': 0.5,
                       'reference_timeout': 2.0, 'controller_file': str(tmp_path / 'pi3.yaml')}})
    graph = Graph(tmp_path, params)
    v_ref = np.array([0.0, 0.04, -0.03])
    try:
        rec = Recorder(graph)
        pub = graph.node.create_publisher(TwistStamped, 'reference/twist', REFERENCE_QOS)
        graph.start('bridge')
        graph.start('controller')
        assert graph.spin_until(lambda: len(rec.commands) > 50, 30)
        msg = TwistStamped()
        msg.twist.linear.y, msg.twist.linear.z = v_ref[1], v_ref[2]
        # 1500 bridge ticks (states), however long a loaded machine takes: the stamps are wall time.
        n0 = len(rec.states)
        while len(rec.states) < n0 + 1500:
            msg.header.stamp = graph.node.get_clock().now().to_msg()
            pub.publish(msg)
            graph.spin_for(0.05)
    finally:
        graph.close()
    late = sorted(rec.states)[n0 + 1200:]
    v = np.mean([jacobian(rec.states[k][0])[:3] @ rec.states[k][1] for k in late], axis=0)
    assert np.linalg.norm(v - v_ref) < 0.15 * np.linalg.norm(v_ref), v


def test_state_timeout_gives_safe_torque_and_a_diagnostic(tmp_path):
    save_controller(tmp_path / 'pi.yaml', ifir_spec(0.5, 5.0))
    params = write_params(tmp_path / 'p.yaml', {
        'bridge': dict(BRIDGE, pose='joint_space'),
        'controller': {'controller_file': str(tmp_path / 'pi.yaml'), 'diagnostics_period': 0.2}})
    graph = Graph(tmp_path, params)
    diags = []
    try:
        rec = Recorder(graph)
        graph.node.create_subscription(DiagnosticArray, 'diagnostics',
                                       lambda m: diags.extend(m.status), DIAGNOSTICS_QOS)
        pub = graph.node.create_publisher(JointState, 'reference/joint_velocity', REFERENCE_QOS)
        graph.start('bridge')
        graph.start('controller')
        assert graph.spin_until(lambda: len(rec.commands) > 20, 30)
        # Moving before the state stops, however slowly a loaded machine simulates the start; seen
        # in a state at most 0.2 s old (this test may lag the 1 kHz states, and joint 7 would run
        # into its limit if it went on for the seconds of a lag).
        def moving():
            return (rec.states and rec.last_tick() >= round((time.time() - 0.2) * 1000)
                    and rec.states[rec.last_tick()][1][6] > 0.2)
        end = time.monotonic() + 20
        while not moving() and time.monotonic() < end:
            pub.publish(JointState(name=['fr3_joint7'], velocity=[0.5]))
            graph.spin_for(0.05)
        graph.kill('bridge')
        t_kill = time.time()

        def settled():
            # Without new states the controller repeats one torque: the damping of its last state.
            # A controller that lagged still takes the states queued before the kill first.
            safe = rec.commands_sent(after=t_kill)[-20:]
            return len(safe) == 20 and all(np.array_equal(c, safe[-1]) for c in safe)
        # Event waits with bounds a loaded 2-core machine meets (what is checked is the safe
        # torque and the ERROR level, not how soon they come).
        assert graph.spin_until(settled, 30)
        assert graph.spin_until(lambda: any(s.name == 'controller' and s.level == DiagnosticStatus.ERROR
                                            for s in diags), 20)
        assert rec.wait_for_states(quiet=1.0)
    finally:
        graph.close()
    assert abs(rec.states[rec.last_tick()][1][6]) > 0.2  # it was moving when the state stopped
    kd = np.array(CONTROLLER_SCHEMA.get('posture_kd').default)
    assert damps_a_recent_state(rec, rec.commands_sent(after=t_kill)[-1], kd, until=t_kill)
