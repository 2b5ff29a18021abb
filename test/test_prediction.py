"""Predicted closed-loop NRMSE: ARX plant from data, closed loop against an independent transfer function."""
from dataclasses import replace

import numpy as np
import pytest
from scipy import signal

from ifir_ros.core.prediction import channel as prediction
from ifir_ros.core.controllers.spec import ControllerSpec
from ifir_ros.core.errors import InputError
from ifir_ros.core.signals.metrics import nrmse
from ifir_ros.core.probe_data import ProbeData
from ifir_ros.core.vrft.reference_model import ReferenceModel

TS = 0.005
# y(t) = 1.6 y(t-1) - 0.68 y(t-2) + 0.05 u(t-1) + 0.02 u(t-2): a damped second-order velocity plant
A_P = np.array([1.0, -1.6, 0.68])
B_P = np.array([0.0, 0.05, 0.02])


def lti_output(u):
    return signal.lfilter(B_P, A_P, u)


def pid_spec(kp, ki, kd, ts=0.001):
    one = lambda v: np.array([[v]])   # noqa: E731
    return ControllerSpec(kind='pid', ts=ts, nc=1, kp=one(kp), ki=one(ki), kd=one(kd),
                          derivative_filter_tau=0.0, reference_model={'kind': 'first_order', 'tau': 0.05},
                          passivity={}, training={})


def test_fit_arx_recovers_an_arx_plant_from_noise_free_data():
    rng = np.random.default_rng(0)
    u = rng.standard_normal(4000)
    plant = prediction.fit_arx(u[:, None], lti_output(u)[:, None], TS, order=2)
    np.testing.assert_allclose(plant.A.ravel(), -A_P[1:], atol=1e-9)
    np.testing.assert_allclose(plant.B.ravel(), B_P[1:], atol=1e-9)


def test_predicted_pid_loop_equals_the_closed_loop_transfer_function():
    rng = np.random.default_rng(1)
    u = rng.standard_normal(6000)
    data = ProbeData(u=u[:, None], y=lti_output(u)[:, None], ts=TS, segments=None, meta={})
    plant = prediction.fit_arx(data.u, data.y, TS, order=2)
    kp, ki, kd = 2.0, 8.0, 0.004
    r = np.zeros((600, 1))
    r[20:] = 1.0
    model = ReferenceModel.first_order(0.05)
    got = prediction.predict_nrmse(plant, {'pid': pid_spec(kp, ki, kd)}, {'step': r}, model)['step']['pid']
    # C(q) = (kp (1-q) + ts ki + kd (1-q)^2 / ts) / (1-q), P(q) = q B'(q) / A(q), T = C P / (1 + C P)
    c_num = np.polyadd(np.polyadd(kp * np.array([-1.0, 1.0]), [TS * ki]),
                       kd / TS * np.polymul([-1.0, 1.0], [-1.0, 1.0]))[::-1]     # ascending powers of q
    c_den = np.array([1.0, -1.0])
    num = np.convolve(c_num, B_P)
    den = np.polyadd(np.convolve(c_den, A_P)[::-1], num[::-1])[::-1]
    y = signal.lfilter(num, den, r[:, 0])
    expected = nrmse(y[:, None], model.simulate(r, TS))
    assert got == pytest.approx(expected, rel=1e-6)


def test_noisy_data_prediction_is_close_to_the_true_loop():
    rng = np.random.default_rng(2)
    u = rng.standard_normal(40000)
    y = lti_output(u) + 1e-3 * rng.standard_normal(len(u))
    plant = prediction.fit_arx(u[:, None], y[:, None], TS, order=2)
    exact = prediction.ArxPlant(A=-A_P[None, 1:], B=B_P[None, 1:], ts=TS)
    spec = pid_spec(1.0, 5.0, 0.0)
    r = np.sin(2 * np.pi * np.arange(800) * TS)[:, None]
    model = ReferenceModel.first_order(0.05)
    a = prediction.predict_nrmse(plant, {'pid': spec}, {'sine': r}, model)['sine']['pid']
    b = prediction.predict_nrmse(exact, {'pid': spec}, {'sine': r}, model)['sine']['pid']
    assert a == pytest.approx(b, rel=0.05)


def test_ifir_loop_and_a_diverging_loop():
    exact = prediction.ArxPlant(A=-A_P[None, 1:], B=B_P[None, 1:], ts=TS)
    r = np.ones((400, 1))
    ifir = ControllerSpec(kind='ifir', ts=TS, nc=1, order=2, H=np.array([[[2.0]], [[0.0]]]),
                          Gamma=np.array([[8.0]]), reference_model={}, passivity={}, training={})
    pid = pid_spec(2.0, 8.0, 0.0)
    y_ifir = prediction.simulate_closed_loop(exact, ifir, r)
    y_pid = prediction.simulate_closed_loop(exact, pid, r)
    np.testing.assert_allclose(y_ifir, y_pid, atol=1e-12)       # the same PI in two forms
    unstable = ControllerSpec(kind='ifir', ts=TS, nc=1, order=1, H=np.array([[[-200.0]]]),
                              Gamma=np.array([[0.0]]), reference_model={}, passivity={}, training={})
    assert prediction.simulate_closed_loop(exact, unstable, r) is None
    wrong_rate = ControllerSpec(kind='ifir', ts=0.001, nc=1, order=1, H=np.array([[[1.0]]]),
                                Gamma=np.array([[0.0]]), reference_model={}, passivity={}, training={})
    with pytest.raises(InputError, match='spec.ts'):
        prediction.simulate_closed_loop(exact, wrong_rate, r)


# ---------------------------------------------------------------------- the lines and the runtime's timing
DT = 0.001
PERIOD = 6.28


def _multisine_record(b, a, n_periods=4, taper=0.5, segments=None):
    """Open-loop record of the plant lfilter(b, a) driven by 24 log-spaced harmonic lines."""
    k = np.unique(np.rint(np.geomspace(1, 100, 24) * PERIOD / (2 * np.pi) * 1.0005).astype(int))
    w = 2 * np.pi * k / PERIOD
    t = np.arange(int(round(n_periods * PERIOD / DT))) * DT
    phases = np.pi * np.arange(w.size) ** 2 / w.size
    u = np.sum(np.cos(np.outer(t, w) + phases) / w, axis=1)
    fade = np.clip(np.minimum(t, t[-1] - t) / taper, 0.0, 1.0)
    u *= fade * fade * (3 - 2 * fade)
    meta = {'excitation': {'frequencies_rad_s': w.tolist(), 'period_s': PERIOD, 'taper_s': taper,
                           'settle_s': 0.0}}
    y = signal.lfilter(b, a, u)
    return ProbeData(u=u[:, None], y=y[:, None], ts=DT, segments=segments, meta=meta), w


def _resonant_velocity_plant():
    """1 / (J s + d) times a 60 rad/s mode with 30 % damping, ZOH at 1 kHz: (b, a) in z^-1."""
    J, d, wn, zeta = 0.1, 2.0, 60.0, 0.3
    num = [wn ** 2]
    den = np.polymul([J, d], [1.0, 2 * zeta * wn, wn ** 2])
    b, a, _ = signal.cont2discrete((num, den), DT, method='zoh')
    return np.ravel(b), np.ravel(a)


def test_line_response_is_the_plants_frequency_response_at_the_lines():
    b, a = _resonant_velocity_plant()
    data, w = _multisine_record(b, a)
    got_w, P = prediction.line_response(data)
    np.testing.assert_array_equal(got_w, w)
    _, exact = signal.freqz(b, a, w * DT)
    np.testing.assert_allclose(P[:, 0, 0], exact, rtol=1e-3)
    # Nothing to fit: no periodic excitation named, or segments shorter than two periods.
    assert prediction.line_response(ProbeData(u=data.u, y=data.y, ts=DT, segments=None, meta={})) is None
    short = ProbeData(u=data.u, y=data.y, ts=DT, segments=np.array([0, len(data.u) // 2]), meta=data.meta)
    assert prediction.line_response(short) is None


def test_the_line_correction_recovers_a_mode_the_first_order_arx_misses():
    b, a = _resonant_velocity_plant()
    data, _ = _multisine_record(b, a)
    exact = prediction.ArxPlant(A=-a[None, 1:], B=b[None, 1:], ts=DT)
    corrected = prediction.line_corrected_plant(data)
    assert corrected.correction is not None and corrected.ts == DT
    alone = replace(corrected, correction=None)
    r = np.zeros((2500, 1))
    r[200:] = 1.0
    model = ReferenceModel.first_order(0.05)
    pi = {'pid': pid_spec(0.1 * 20, 2.0 * 20, 0.0)}    # M_r's 20 rad/s on the rigid body
    want = prediction.predict_nrmse(exact, pi, {'step': r}, model)['step']['pid']
    got = prediction.predict_nrmse(corrected, pi, {'step': r}, model)['step']['pid']
    without = prediction.predict_nrmse(alone, pi, {'step': r}, model)['step']['pid']
    print(f'step NRMSE of the PI: true plant {want:.4f}, line-corrected model {got:.4f}, ARX(1) '
          f'alone {without:.4f}')
    assert got == pytest.approx(want, rel=0.05)
    assert abs(without - want) > 4 * abs(got - want)


def test_an_ifir_slower_than_the_plant_runs_on_the_mean_since_its_last_tick_and_holds():
    # y(t) = 0.5 y(t-1) + u(t-1) at 1 ms; u = 0.5 e at 5 ms on the mean of the five outputs since
    # the controller's last tick. By hand: u = 0.5 at t = 0; y1..y5 = 0.5, 0.75, 0.875, 0.9375,
    # 0.96875; at t = 5 the mean is 0.80625, so u = 0.096875 and y6 = 0.484375 + 0.096875.
    plant = prediction.ArxPlant(A=np.array([[0.5]]), B=np.array([[1.0]]), ts=DT)
    gain = ControllerSpec(kind='ifir', ts=0.005, nc=1, order=1, H=np.array([[[0.5]]]),
                          Gamma=np.array([[0.0]]), reference_model={}, passivity={}, training={})
    y = prediction.simulate_closed_loop(plant, gain, np.ones((12, 1)))[:, 0]
    np.testing.assert_allclose(y[:6], [0.0, 0.5, 0.75, 0.875, 0.9375, 0.96875])
    assert y[6] == pytest.approx(0.5 * 0.96875 + 0.096875)


def test_fit_arx_with_friction_recovers_a_coulomb_term_and_the_loop_sees_it():
    # y(t) = 0.99 y(t-1) + 0.01 u(t-1) - 0.004 tanh(y(t-1) / 0.05): a damped inertia with friction.
    rng = np.random.default_rng(5)
    u = rng.standard_normal(20000)
    y = np.zeros_like(u)
    for t in range(1, len(u)):
        y[t] = 0.99 * y[t - 1] + 0.01 * u[t - 1] - 0.004 * np.tanh(y[t - 1] / 0.05)
    plant = prediction.fit_arx(u[:, None], y[:, None], DT, friction=True, friction_speed=0.05)
    np.testing.assert_allclose([plant.A[0, 0], plant.B[0, 0], plant.friction[0, 0]], [0.99, 0.01, -0.004],
                               atol=1e-9)
    # The default speed is the unit-free rule.
    default = prediction.fit_arx(u[:, None], y[:, None], DT, friction=True)
    assert default.friction_speed[0] == pytest.approx(prediction.FRICTION_SPEED * np.sqrt(np.mean(y ** 2)))
    # In closed loop the friction is there: a PI at rest against a small step lags the frictionless loop.
    r = np.full((800, 1), 0.02)
    pi = pid_spec(1.0, 5.0, 0.0)
    with_f = prediction.simulate_closed_loop(plant, pi, r)
    without = prediction.simulate_closed_loop(replace(plant, friction=None), pi, r)
    expected = np.zeros(800)
    integral, prev_u = 0.0, 0.0
    for t in range(800):
        expected[t] = 0.99 * (expected[t - 1] if t else 0.0) + 0.01 * prev_u - (
            0.004 * np.tanh(expected[t - 1] / 0.05) if t else 0.0)
        e = 0.02 - expected[t]
        integral += DT * e
        prev_u = 1.0 * e + 5.0 * integral
    np.testing.assert_allclose(with_f[:, 0], expected, atol=1e-9)
    assert np.all(with_f[50:, 0] < without[50:, 0])


def _impedance_response(M, D, T, w):
    """P(jw) = ((jw M + D) e^{jwT})^-1 at each w: (K, nc, nc)."""
    return np.stack([np.linalg.inv((1j * x * M + D) * np.exp(1j * x * T)) for x in w])


def test_fit_impedance_recovers_mass_damping_and_delay():
    M = np.array([[5.0, 0.8, -0.3], [0.8, 4.0, 0.2], [-0.3, 0.2, 11.0]])
    D = np.array([[30.0, -4.0, 2.0], [-4.0, 20.0, 1.0], [2.0, 1.0, 150.0]])
    w = np.geomspace(1.0, 100.0, 24)
    M_fit, D_fit, T_fit = prediction.fit_impedance(w, _impedance_response(M, D, 0.0035, w))
    assert T_fit == pytest.approx(0.0035)
    np.testing.assert_allclose(M_fit, M, atol=1e-9)
    np.testing.assert_allclose(D_fit, D, atol=1e-7)
    # A response no positive mass explains (a spring, -1/(w^2 K) on the imaginary part) is refused.
    assert prediction.fit_impedance(w, np.stack([np.eye(3) * 1j * x / 50.0 for x in w])) is None


def test_impedance_plant_is_the_zero_order_hold_model_with_the_delay_in_whole_ticks():
    M = np.array([[2.0, 0.5], [0.5, 1.0]])
    D = np.array([[6.0, 1.0], [1.0, 3.0]])
    plant = prediction.impedance_plant(M, D, 0.0036, DT)
    # Against scipy's discretisation of dv/dt = -M^-1 D v + M^-1 u.
    Ad, Bd, *_ = signal.cont2discrete((-np.linalg.solve(M, D), np.linalg.inv(M), np.eye(2),
                                       np.zeros((2, 2))), DT, method='zoh')
    np.testing.assert_allclose(plant.A, Ad, atol=1e-12)
    np.testing.assert_allclose(plant.B, Bd, atol=1e-12)
    # At rest under a constant force the velocity is D^-1 u; the delay is 4 whole ticks.
    np.testing.assert_allclose(np.linalg.solve(np.eye(2) - plant.A, plant.B), np.linalg.inv(D), rtol=1e-9)
    assert len(plant.correction) == 5
    np.testing.assert_array_equal(plant.correction[4], np.eye(2))
    assert not plant.correction[:4].any()


def test_a_record_of_one_period_gets_the_impedance_and_its_delay():
    # 1 / (J s + d), 4 ms of delay, zero-order hold at 1 kHz; 1.5 periods leave 1.26 steady ones.
    J, d, delay = 0.1, 2.0, 4
    bc, ac, _ = signal.cont2discrete(([1.0], [J, d]), DT, method='zoh')
    b, a = np.concatenate([np.zeros(delay), np.ravel(bc)]), np.ravel(ac)
    data, _ = _multisine_record(b, a, n_periods=1.5)
    assert prediction.line_response(data) is None
    model = prediction.line_corrected_plant(data)
    assert len(model.correction) == delay + 1
    assert model.A[0, 0] == pytest.approx(-a[1], abs=1e-4)
    # The predicted loop: a PI crossing over at 60 rad/s, where the delay costs 0.24 rad.
    held = np.zeros((delay + 1, 1, 1))
    held[delay] = 1.0
    exact = prediction.ArxPlant(A=-a[None, 1:], B=np.ravel(bc)[None, 1:], ts=DT, correction=held)
    without = prediction.fit_arx(data.u, data.y, DT, segments=data.segments, friction=True)
    r = np.zeros((2500, 1))
    r[200:] = 1.0
    pi = {'pid': pid_spec(J * 60, d * 60, 0.0)}
    ref = ReferenceModel.first_order(1 / 60)
    want, got, arx = (prediction.predict_nrmse(p, pi, {'step': r}, ref)['step']['pid']
                      for p in (exact, model, without))
    print(f'step NRMSE of the PI: true plant {want:.4f}, impedance model {got:.4f}, ARX(1) {arx:.4f}')
    assert got == pytest.approx(want, rel=0.05)
    assert abs(arx - want) > 4 * abs(got - want)


def test_the_impedance_is_fitted_without_the_coulomb_term_and_the_model_keeps_it():
    # J dv/dt = u - d v - Fc tanh(v / vs) at 1 kHz, on one period and a half of the multisine.
    J, d, Fc = 0.1, 2.0, 0.3
    a1, b1 = np.exp(-d / J * DT), (1 - np.exp(-d / J * DT)) / d
    linear, _ = _multisine_record([0.0, b1], [1.0, -a1], n_periods=1.5)
    u = linear.u[:, 0]
    vs = prediction.FRICTION_SPEED * np.sqrt(np.mean(linear.y ** 2))
    y = np.zeros_like(u)
    for _ in range(3):   # the ARX rule's smoothing speed is 0.2 of the rms output: iterate to it
        for t in range(1, len(u)):
            y[t] = a1 * y[t - 1] + b1 * (u[t - 1] - Fc * np.tanh(y[t - 1] / vs))
        vs = prediction.FRICTION_SPEED * np.sqrt(np.mean(y ** 2))
    data = replace(linear, y=y[:, None])
    model = prediction.line_corrected_plant(data)
    # The fit's damping is the plant's, not the describing function's larger one.
    M_fit, D_fit, _ = prediction.fit_impedance(*prediction.line_response(data, 1.0))
    damping = 1 / np.linalg.solve(np.eye(1) - model.A, model.B)[0, 0]
    print(f'damping {d}: {damping:.3f} fitted with the friction term out, {D_fit[0, 0]:.3f} from the '
          f'raw lines')
    assert damping == pytest.approx(d, rel=0.02)
    assert D_fit[0, 0] > 1.2 * d
    # The Coulomb force stays in the model, as the ARX fit found it.
    np.testing.assert_allclose(np.linalg.solve(model.B, model.friction), [[-Fc]], rtol=0.02)


def test_the_predicted_command_is_the_controllers_and_its_figures_are_the_torque_figures():
    """A P controller from rest on the ARX plant, the PID every plant period: the logged command
    is kp (r - y) sample by sample (an independent recomputation from the output), its figures
    are `torque_figures` of it, and the NRMSE is `predict_nrmse`'s."""
    from ifir_ros.core.signals.metrics import torque_figures
    rng = np.random.default_rng(1)
    u = rng.standard_normal(6000)
    plant = prediction.fit_arx(u[:, None], lti_output(u)[:, None], TS, order=2)
    kp = 2.0
    r = np.zeros((600, 1))
    r[20:] = 1.0
    spec = pid_spec(kp, 0.0, 0.0, ts=TS)
    command = np.zeros_like(r)
    y = prediction.simulate_closed_loop(plant, spec, r, command)
    np.testing.assert_allclose(command, kp * (r - y), rtol=0, atol=1e-12)
    model = ReferenceModel.first_order(0.05)
    got = prediction.predict_loops(plant, {'p': spec}, {'step': r}, model)['step']['p']
    assert (got['torque_rms'], got['torque_rate_rms']) == pytest.approx(torque_figures(command, TS), rel=1e-12)
    assert got['nrmse'] == prediction.predict_nrmse(plant, {'p': spec}, {'step': r}, model)['step']['p']
