"""One law: the prediction's loops and the controller runtime, driven by the same plant, agree to round-off.

The runtime is driven here at the plant's 1 kHz by a small loop of its own: each period the plant
gives its output as the controlled joints' velocity, the runtime takes it as a state, ticks every
k-th period on the reference, and its torque goes back into the plant, held until its next tick.
"""
import numpy as np
import pytest

from ifir_ros.core.controllers.law import VelocityLaw
from ifir_ros.core.controllers.pid import PIDController
from ifir_ros.core.controllers.ifir import IFIRController
from ifir_ros.core.prediction.arm_model import (ArmModel, simulate_cartesian_loop, step_arm,
                                                step_inverse)
from ifir_ros.core.prediction.channel import ArxPlant, simulate_closed_loop
from ifir_ros.core.robot import kinematics as kin
from ifir_ros.runtime.controller import VelocityControllerRuntime
from ifir_ros.runtime.controller_config import ControllerConfig
from plant_doubles import ifir_spec, pid_spec

DT = 0.001
Q0 = np.array([0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.2])
JOINTS = ('fr3_joint5', 'fr3_joint7')
# Two coupled velocity channels, y(t) = A y(t-1) + B u(t-1) at 1 kHz.
PLANT = ArxPlant(A=np.array([[0.96, 0.01], [0.02, 0.93]]), B=np.array([[0.04, 0.003], [0.006, 0.05]]),
                 ts=DT)
# A coupled arm with Coulomb friction and three ticks of delay, its pose the FR3's home.
ARM = ArmModel(M=np.diag([2.0, 2.5, 1.5, 1.2, 0.3, 0.3, 0.1]) + 0.05, damping=np.linspace(0.5, 1.0, 7),
               friction=np.linspace(0.05, 0.2, 7), delay=3, ts=DT)

# (spec, its ticks per plant period): a PID and an iFIR every period, and iFIRs at 250 and 200 Hz.
JOINT_LAWS = {
    'pid_1khz': (pid_spec(1.5, 12.0, 0.002, ts=DT, nc=2), 1),
    'ifir_1khz': (ifir_spec([1.0, 0.3, 0.1], 8.0, ts=DT, nc=2), 1),
    'ifir_250hz': (ifir_spec([1.0, 0.3, 0.1], 8.0, ts=0.004, nc=2), 4),
    'ifir_200hz': (ifir_spec([1.2, -0.2, 0.1, 0.05], 6.0, ts=0.005, nc=2), 5),
}
CARTESIAN_LAWS = {
    'pid_1khz': (pid_spec(30.0, 200.0, ts=DT, nc=3), 1),
    'ifir_200hz': (ifir_spec([30.0, -5.0, 2.0], 200.0, ts=0.005, nc=3), 5),
}


def _reference(n, nc):
    """Steps and a sine on every channel, from rest."""
    t = np.arange(n) * DT
    scale = np.linspace(1.0, -0.6, nc)
    return ((t >= 0.05) * 1.0 + (t >= 0.8) * np.sin(8.0 * (t - 0.8)))[:, None] * scale


def _runtime(spec, every, **config):
    rt = VelocityControllerRuntime(ControllerConfig(rate_hz=1.0 / (every * DT),
                                                    reference_rate_limit=False, **config))
    rt.load(spec)
    return rt


def _runtime_on_arx(rt, plant, r, every):
    """The ARX plant's output (N, nc) with the runtime in the loop at the plant's period."""
    idx = rt.config.joint_indices
    n, nc = r.shape
    y = np.zeros((n, nc))
    y_prev, u = np.zeros(nc), np.zeros(nc)
    dq = np.zeros(7)
    for t in range(n):
        y[t] = plant.A @ y_prev + plant.B @ u
        dq[idx] = y[t]
        rt.on_state(t * DT, Q0, dq.copy())
        if t % every == 0:
            rt.on_joint_reference(t * DT, None, r[t])
            u = rt.tick(t * DT)[idx]
        y_prev = y[t]
    return y


def _runtime_on_arm(rt, model, r, every):
    """The arm's flange velocity (N, 3) with the runtime in the loop in Cartesian space."""
    inverse = step_inverse(model)
    q, dq = kin.HOME.copy(), np.zeros(7)
    pending = np.zeros((model.delay + 1, 7))
    tau = np.zeros(7)
    y = np.zeros((len(r), 3))
    for t in range(len(r)):
        y[t] = np.asarray(kin.jacobian(q))[:3] @ dq
        rt.on_state(t * DT, q, dq)
        if t % every == 0:
            rt.on_twist_reference(t * DT, r[t])
            tau = rt.tick(t * DT)
        pending[t % len(pending)] = tau
        dq = step_arm(model, dq, pending[(t + 1) % len(pending)], inverse)
        q = q + DT * dq
    return y


@pytest.mark.parametrize('name', JOINT_LAWS)
def test_the_channel_prediction_is_the_joint_runtime_on_the_same_plant(name):
    spec, every = JOINT_LAWS[name]
    r = 0.5 * _reference(1500, 2)
    predicted = simulate_closed_loop(PLANT, spec, r)
    rt = _runtime(spec, every, joints=JOINTS)
    ran = _runtime_on_arx(rt, PLANT, r, every)
    assert rt.faults == [] and rt.counts['saturated'] == 0 and rt.counts['ticks'] == -(-1500 // every)
    # The loop tracks: the comparison is of a loop that moves, not of two zeros.
    assert np.abs(predicted[1000:1050] - r[1000:1050]).max() < 0.5 * np.abs(r[1000:1050]).max()
    np.testing.assert_allclose(ran, predicted, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize('name', CARTESIAN_LAWS)
def test_the_arm_prediction_is_the_cartesian_runtime_on_the_same_arm(name):
    spec, every = CARTESIAN_LAWS[name]
    r = 0.05 * _reference(1200, 3)
    rt = _runtime(spec, every, space='cartesian')
    predicted = simulate_cartesian_loop(ARM, spec, r, kin.HOME, rt.config.task_gains)
    ran = _runtime_on_arm(rt, ARM, r, every)
    assert rt.faults == [] and rt.counts['saturated'] == 0
    assert np.abs(predicted).max() > 0.01
    np.testing.assert_allclose(ran, predicted, rtol=1e-12, atol=1e-12)


def test_the_law_averages_the_samples_since_its_last_tick_and_keeps_the_mean_without_any():
    law = VelocityLaw(2, 1)
    for x in ([1.0, 2.0], [2.0, 4.0], [6.0, 0.0]):
        law.sample(np.array(x))
    np.testing.assert_allclose(law.end_period(), [3.0, 2.0], rtol=1e-15)
    np.testing.assert_allclose(law.end_period(), [3.0, 2.0], rtol=1e-15)   # no sample since
    law.sample(np.array([-1.0, 0.5]))
    np.testing.assert_allclose(law.end_period(), [-1.0, 0.5], rtol=1e-15)


def test_a_change_of_kind_keeps_the_output_and_bleeds_the_offset_out_without_integral_action():
    law = VelocityLaw(1, 1, PIDController(1.0, 8.0, 0.0, DT), offset_decay=0.5)
    for e in (0.3, 0.2, 0.25):
        u_last, _ = law.step(np.array([e]), np.zeros(1))
    # A pure gain of 2 takes over: primed on the errors, it gives 0.5 where the PI gave u_last.
    law.change_kind(IFIRController([2.0], 0.0, DT), integrates=False)
    offset = u_last - 2.0 * 0.25
    u, e = law.step(np.array([0.25]), np.zeros(1))
    np.testing.assert_allclose(u, u_last, rtol=1e-12)                      # no bump
    u, e = law.step(np.array([0.1]), np.zeros(1))
    np.testing.assert_allclose(u, 2.0 * 0.1 + 0.5 * offset, rtol=1e-12)
    np.testing.assert_allclose(e, [0.1], rtol=1e-15)
    law.reset()
    np.testing.assert_allclose(law.step(np.array([0.1]), np.zeros(1))[0], [0.2], rtol=1e-12)
