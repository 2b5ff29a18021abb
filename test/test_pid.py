"""PIDController against closed-form sequences and the batch reference."""
import numpy as np
import pytest

from ifir_ros.core.errors import InputError
from ifir_ros.core.controllers.pid import PIDController, pid_filter

TS = 0.01


def _stream(ctrl, e):
    return np.array([ctrl.step(ek) for ek in e])


def test_unit_step_closed_form_no_kick():
    kp, ki, kd = 2.0, 5.0, 0.3
    u = _stream(PIDController(kp, ki, kd, TS), np.ones(5))[:, 0]
    # e = 1 from t = 0: no derivative kick, integral includes e(t).
    np.testing.assert_allclose(u, kp + TS * ki * np.arange(1, 6), atol=1e-14)


def test_ramp_derivative_and_filtered_derivative():
    kd, tf = 0.5, 0.04
    e = 0.1 * np.arange(6)
    u = _stream(PIDController(0.0, 0.0, kd, TS), e)[:, 0]
    np.testing.assert_allclose(u, np.r_[0.0, np.full(5, kd * 0.1 / TS)], atol=1e-12)
    uf = _stream(PIDController(0.0, 0.0, kd, TS, derivative_filter_tau=tf), e)[:, 0]
    # Constant increment 0.1 from t=1: d(t) = c (1 - a^t) / (1 - a) with a = tf/(tf+ts).
    a = tf / (tf + TS)
    c = kd * 0.1 / (tf + TS)
    t = np.arange(6)
    np.testing.assert_allclose(uf, c * (1 - a ** t) / (1 - a), atol=1e-12)
    # Steady state of the filtered derivative equals the raw derivative.
    assert abs(c / (1 - a) - kd * 0.1 / TS) < 1e-12


@pytest.mark.parametrize('tau', [0.0, 0.03], ids=['raw', 'filtered'])
def test_streaming_matches_batch_mimo(tau):
    rng = np.random.default_rng(1)
    kp, ki, kd = (rng.normal(size=(3, 3)) for _ in range(3))
    e = rng.normal(size=(300, 3))
    u = _stream(PIDController(kp, ki, kd, TS, derivative_filter_tau=tau), e)
    np.testing.assert_allclose(u, pid_filter(kp, ki, kd, TS, e, tau), atol=1e-11)


def test_clamp_and_antiwindup():
    e = np.r_[np.ones(20), -np.ones(5)]
    with_aw = _stream(PIDController(0.0, 1.0 / TS * 0.1, 0.0, TS, u_clamp=[-1.0, 1.0]), e)[:, 0]
    # ts*ki = 0.1 per step: reaches 1.0 at step 10, then holds; reversal acts at once.
    np.testing.assert_allclose(with_aw[:10], 0.1 * np.arange(1, 11), atol=1e-12)
    np.testing.assert_allclose(with_aw[10:20], 1.0, atol=1e-12)
    np.testing.assert_allclose(with_aw[20:], 1.0 - 0.1 * np.arange(1, 6), atol=1e-9)
    no_aw = _stream(PIDController(0.0, 10.0, 0.0, TS, u_clamp=[-1.0, 1.0], antiwindup=False), e)[:, 0]
    # Without anti-windup the integral reached 2.0 and stays saturated after the reversal.
    np.testing.assert_allclose(no_aw[20:], 1.0, atol=1e-12)
    assert np.all(np.abs(with_aw) <= 1.0 + 1e-12)


def test_antiwindup_integrates_out_of_saturation():
    # P term alone saturates at +1 while the integral increment is negative: it must integrate.
    ctrl = PIDController(10.0, -10.0, 0.0, TS, u_clamp=[-1.0, 1.0])
    for _ in range(3):
        ctrl.step(1.0)
    np.testing.assert_allclose(ctrl.get_state().z, [-0.3], atol=1e-12)


def test_bumpless_swap():
    rng = np.random.default_rng(2)
    e = rng.normal(size=(60, 2))
    ctrl = PIDController(np.eye(2), np.eye(2), 0.1 * np.eye(2), TS, derivative_filter_tau=0.02)
    u = _stream(ctrl, e[:40])
    kp2, ki2, kd2 = 3 * np.eye(2), 2 * np.eye(2), 0.05 * np.eye(2)
    ctrl.swap(kp2, ki2, kd2)
    z, d = ctrl.get_state().z, ctrl.get_state().d
    np.testing.assert_allclose(kp2 @ e[39] + z + d, u[-1], atol=1e-12)
    # Next output follows the new law from the kept states.
    d_next = (0.02 * d + kd2 @ (e[40] - e[39])) / (0.02 + TS)
    np.testing.assert_allclose(ctrl.step(e[40]), kp2 @ e[40] + z + TS * ki2 @ e[40] + d_next,
                               atol=1e-12)


def test_state_round_trip():
    rng = np.random.default_rng(4)
    e = rng.normal(size=(50, 2))
    a = PIDController(np.eye(2), 3.0, 0.2, TS, derivative_filter_tau=0.01)
    _stream(a, e[:20])
    b = PIDController(np.eye(2), 3.0, 0.2, TS, derivative_filter_tau=0.01)
    b.set_state(a.get_state())
    np.testing.assert_allclose(_stream(b, e[20:]), _stream(a, e[20:]), atol=1e-14)
    a.reset()
    np.testing.assert_allclose(_stream(a, e), pid_filter(np.eye(2), 3.0, 0.2, TS, e, 0.01), atol=1e-11)


@pytest.mark.parametrize('kwargs,field', [
    (dict(kp=np.ones((2, 3)), ki=0, kd=0, ts=TS), 'kp'),
    (dict(kp=np.eye(2), ki=np.eye(3), kd=0, ts=TS), 'kd'),
    (dict(kp=1, ki=np.nan, kd=0, ts=TS), 'ki'),
    (dict(kp=1, ki=1, kd=0, ts=0), 'ts'),
    (dict(kp=1, ki=1, kd=0, ts=TS, derivative_filter_tau=-1), 'derivative_filter_tau'),
    (dict(kp=1, ki=1, kd=0, ts=TS, u_clamp=[1, -1]), 'u_clamp'),
    (dict(kp=1, ki=1, kd=0, ts=TS, u_clamp=[1]), 'u_clamp'),
], ids=['kp_shape', 'size_mismatch', 'ki_nan', 'ts', 'tau', 'clamp_order', 'clamp_len'])
def test_validation(kwargs, field):
    with pytest.raises(InputError) as exc:
        PIDController(**kwargs)
    assert exc.value.field == field
