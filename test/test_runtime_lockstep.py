"""Embedded lockstep runner: ZOH timing, early stop on abort, probe + recorder, and the real Fr3Sim."""
import numpy as np
import pytest

from ifir_ros.runtime.controller import VelocityControllerRuntime
from ifir_ros.runtime.controller_config import ControllerConfig
from ifir_ros.runtime.lockstep import run_closed_loop, run_probe
from ifir_ros.runtime.probe import ProbeConfig, ProbeRuntime
from ifir_ros.formats.probe_bag import read_probe_bag
from ifir_ros.runtime.probe_recorder import ProbeRecorder
from plant_doubles import DecoupledPlant, pid_spec

Q0 = np.array([0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.2])


class CountingPlant(DecoupledPlant):
    """Records which steps got a new command, and aborts at a chosen step."""

    def __init__(self, q0, abort_at=None):
        super().__init__(q0)
        self.new_command = []
        self.abort_at = abort_at

    def step(self, tau):
        self.new_command.append(tau is not None)
        state = super().step(tau)
        if self.steps == self.abort_at:
            self.error = 'joint_velocity_violation'
        return state


def runtime(**kw):
    rt = VelocityControllerRuntime(ControllerConfig(**kw))
    rt.load(pid_spec(1.0, 8.0, ts=1.0 / kw.get('rate_hz', 200.0)))
    return rt


def test_command_every_control_period_held_in_between():
    plant = CountingPlant(Q0)
    log = run_closed_loop(plant, runtime(), np.full(100, 0.3), 0.5)
    assert plant.new_command == [k % 5 == 0 for k in range(500)]
    # The held command is what acted: tau_cmd is constant over each period.
    np.testing.assert_array_equal(log.tau_cmd[0:5], np.repeat(log.tau_cmd[:1], 5, axis=0))
    np.testing.assert_allclose(log.r[:, 0], 0.3)


def test_stops_early_on_abort():
    plant = CountingPlant(Q0, abort_at=123)
    log = run_closed_loop(plant, runtime(), lambda t: [0.3], 1.0)
    assert log.error == 'joint_velocity_violation' and log.n == 123 and plant.steps == 123
    assert log.trimmed().t.shape == (123,)


def test_probe_with_recorder_matches_probe_data(tmp_path):
    probe = ProbeRuntime(ProbeConfig(duration=2.5, design='paper'))
    rec = ProbeRecorder(tmp_path / 'bag')
    result = run_probe(DecoupledPlant(Q0), probe, recorder=rec)
    data = read_probe_bag(tmp_path / 'bag')
    np.testing.assert_array_equal(data.u, probe.u)
    np.testing.assert_array_equal(data.y, probe.y)
    assert result.error is None and data.meta['excitation']['n_sines'] == 10


def test_real_fr3sim_joint7_tracks_velocity_step():
    sim_mod = pytest.importorskip('sim_bridge')
    sim = sim_mod.Fr3Sim(payload='none')
    sim.reset('joint_space')
    rt = runtime()
    log = run_closed_loop(sim, rt, lambda t: [0.5], 1.5)
    assert log.error is None
    # Steady state within 3 % despite Coulomb friction (the integrator removes it).
    assert log.y[-20:, 0].mean() == pytest.approx(0.5, rel=0.03)
    # The posture task keeps joints 1-6 near the start pose.
    assert np.abs(log.q[-1, :6] - log.q[0, :6]).max() < 0.02
    assert rt.energy > 0


def test_real_fr3sim_probe_runs_inside_limits():
    sim_mod = pytest.importorskip('sim_bridge')
    sim = sim_mod.Fr3Sim(payload='none')
    sim.reset('joint_space')
    probe = ProbeRuntime(ProbeConfig(duration=2.0))
    result = run_probe(sim, probe)
    assert result.error is None and probe.done
    assert np.abs(probe.y[:, 0]).max() < 5.26
    assert np.std(probe.y[:, 0]) > 0.05                 # the joint is really excited


def test_real_fr3sim_cartesian_control_and_probe():
    sim_mod = pytest.importorskip('sim_bridge')
    from ifir_ros.core.robot import kinematics as kin
    from ifir_ros.core.robot.pose_task import orientation_error
    sim = sim_mod.Fr3Sim(payload='none')
    sim.reset('cartesian_train')
    rt = VelocityControllerRuntime(ControllerConfig(space='cartesian'))
    rt.load(pid_spec(10.0, 100.0, nc=3))
    log = run_closed_loop(sim, rt, lambda t: [0.1, 0.0, -0.05] if t < 1.0 else [0.0, 0.0, 0.0], 2.0)
    assert log.error is None
    # y is the flange's linear velocity: it agrees with the finite difference of the FK position.
    p = np.array([kin.flange_position(q) for q in log.q[:log.n]])
    v_fd = (p[999] - p[499]) / 0.5
    np.testing.assert_allclose(log.y[100:200].mean(axis=0), v_fd, atol=2e-3)
    assert v_fd @ np.array([0.1, 0.0, -0.05]) > 0.0               # moving the commanded way
    assert np.linalg.norm(log.y[-1]) < 0.01                   # back at rest after the reference
    R = [kin.forward_kinematics(q)[:3, :3] for q in (log.q[0], log.q[log.n - 1])]
    assert np.linalg.norm(orientation_error(R[0], R[1])) < 0.05  # orientation task holds
    sim.reset('cartesian_train')
    probe = ProbeRuntime(ProbeConfig(space='cartesian', duration=6.0, settle_time=0.5))
    assert run_probe(sim, probe).error is None and probe.done
    p = np.array([kin.flange_position(q) for q in probe.q[::10]])
    assert np.linalg.norm(p - probe.p_c, axis=1).max() <= 0.05   # inside the 0.1 m diameter
