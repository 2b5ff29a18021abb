"""Bridge + controller processes in lockstep: tracking, bit-identical runs, equality with the
embedded runner, Cartesian Twist tracking and a bumpless hot swap mid-motion."""
import numpy as np
import pytest

pytest.importorskip('rclpy')

from std_msgs.msg import String  # noqa: E402

from ros_support import Graph, LockstepDriver, Recorder, ifir_spec, save_controller, write_params
from ifir_ros.formats.controller_file import load_controller
from ifir_ros.nodes.common import LATCHED_QOS
from ifir_ros.runtime.controller import VelocityControllerRuntime
from ifir_ros.runtime.lockstep import run_closed_loop
from ifir_ros.params.nodes import (BRIDGE_SCHEMA, CONTROLLER_SCHEMA, controller_config,
                                      sim_kwargs)

TICKS = 1500          # 1.5 s of simulated time
STEP_T, STEP_V = 0.2, 0.5


def step_reference(t):
    return [STEP_V if t >= STEP_T - 1e-9 else 0.0]


def joint_sections(tmp_path, kp=0.5, ki=5.0):
    save_controller(tmp_path / 'pi.yaml', ifir_spec(kp, ki))
    return {
        'bridge': {'time_mode': 'lockstep', 'lockstep_period_ticks': 5, 'pose': 'joint_space'},
        'controller': {'time_mode': 'lockstep', 'space': 'joint', 'joints': ['fr3_joint7'],
                       'controller_file': str(tmp_path / 'pi.yaml'), 'reference_lockstep': True},
    }


def run_graph(tmp_path, sections, reference, kind, ticks=TICKS, during=None):
    params = write_params(tmp_path / 'params.yaml', sections)
    graph = Graph(tmp_path, params)
    try:
        rec = Recorder(graph)
        LockstepDriver(graph, reference, kind)
        graph.start('bridge')
        graph.start('controller')
        if during is not None:
            assert graph.spin_until(lambda: rec.last_tick() >= ticks // 2, 30)
            during(graph, rec)
        assert graph.spin_until(lambda: rec.last_tick() >= ticks, 40), graph.log('controller')
        return rec, graph
    finally:
        graph.close()


def test_joint_step_tracks_is_bit_identical_and_matches_embedded(tmp_path):
    runs = []
    for i in range(2):
        d = tmp_path / f'run{i}'
        d.mkdir()
        rec, _ = run_graph(d, joint_sections(d), step_reference, 'joint')
        runs.append(rec.states)
    common = sorted(set(runs[0]) & set(runs[1]))
    assert len(common) > 0.9 * TICKS
    for k in common:
        for a, b in zip(runs[0][k][:3], runs[1][k][:3]):
            assert np.array_equal(a, b), f'tick {k} differs between two lockstep runs'
    # Tracking: joint 7 settles at the step value (first-order-like PI loop).
    late = [runs[0][k][1][6] for k in common if k > TICKS - 200]
    assert abs(np.mean(late) - STEP_V) < 0.05 * STEP_V
    # The same loop in-process (embedded runner, same parameters) gives the same numbers.
    sections = joint_sections(tmp_path)
    from sim_bridge import Fr3Sim
    bridge = BRIDGE_SCHEMA.validate(sections['bridge'])
    sim = Fr3Sim(**sim_kwargs(bridge), pose=bridge['pose'])
    runtime = VelocityControllerRuntime(controller_config(CONTROLLER_SCHEMA.validate(
        sections['controller'])))
    runtime.load(load_controller(tmp_path / 'pi.yaml'))
    # Embedded sample k is the state after step k+1; the bridge publishes that as tick k+1.
    log = run_closed_loop(sim, runtime, lambda t: step_reference(t - 0.001), TICKS / 1000)
    for k in common[:: 50]:
        if 1 <= k <= log.n:
            assert np.array_equal(runs[0][k][1], log.dq[k - 1]), f'tick {k} differs from embedded'


def test_cartesian_twist_reference_tracks(tmp_path):
    save_controller(tmp_path / 'pi3.yaml', ifir_spec(100.0, 1000.0, nc=3))
    sections = {
        'bridge': {'time_mode': 'lockstep', 'pose': 'cartesian_train', 'payload': 'none'},
        'controller': {'time_mode': 'lockstep', 'space': 'cartesian', 'reference_stamped': False,
                       'reference_lockstep': True, 'controller_file': str(tmp_path / 'pi3.yaml')},
    }
    v_ref = np.array([0.04, -0.02, 0.03])
    rec, _ = run_graph(tmp_path, sections, lambda t: v_ref if t >= 0.1 else np.zeros(3), 'twist')
    from ifir_ros.core.robot.kinematics import jacobian
    late = [k for k in rec.states if TICKS - 300 <= k <= TICKS]
    v = np.mean([jacobian(rec.states[k][0])[:3] @ rec.states[k][1] for k in late], axis=0)
    assert np.linalg.norm(v - v_ref) < 0.1 * np.linalg.norm(v_ref), v


def test_hot_swap_mid_motion_is_bumpless(tmp_path):
    new = ifir_spec(2.0, 20.0)
    save_controller(tmp_path / 'new.yaml', new)
    text = (tmp_path / 'new.yaml').read_text()
    marks = {}

    def swap(graph, rec):
        pub = graph.node.create_publisher(String, 'controller/update', LATCHED_QOS)
        marks['before'] = len(rec.commands)
        pub.publish(String(data=text))
        graph.spin_until(lambda: 'hot-swapped' in graph.log('controller'), 10)

    rec, graph = run_graph(tmp_path, joint_sections(tmp_path), step_reference, 'joint',
                           ticks=TICKS, during=swap)
    assert 'hot-swapped' in graph.log('controller')
    tau = np.array([c for _, c in rec.commands])
    jumps = np.abs(np.diff(tau[marks['before'] - 5:], axis=0)).max(axis=1)
    # FR3 torque-rate limit 1000 Nm/s is 1 Nm per 1 ms tick; the swap stays far below it.
    assert jumps.max() < 1.0
    # And the states kept coming after the swap: the bridge did not abort on a discontinuity.
    assert rec.last_tick() >= TICKS
