"""Signals' peak/band properties and the probe multisine's derivative; NRMSE, improvement, torque
figures and DFT gain/phase against closed forms."""
import numpy as np
import pytest
from scipy import signal as sps

from ifir_ros.core.signals import profiles as signals
from ifir_ros.core.errors import InputError
from ifir_ros.core.signals.metrics import (TORQUE_FIGURE_TS, bode_points, dft_gain_phase, improvement_pct,
                                           nrmse, torque_figures)
from ifir_ros.core.signals.excitation import multisine_shape
from ifir_ros.runtime.probe import ProbeConfig


@pytest.mark.parametrize('design', ['paper', 'broadband'])
def test_probe_multisine_derivative_matches_central_differences(design):
    """The probe's multisine (the one implementation, core.signals.excitation.multisine_shape) returns the
    time derivative of its sum, for the paper's equal lines and the broadband design's weighted
    ones. Bound: the central difference's truncation error h^2 / 6 sum_i a_i w_i^3, doubled for
    the round-off of the phases at t up to 2 pi."""
    cfg = ProbeConfig(design=design)
    w, phases, weights = cfg.multisine.frequencies, cfg.multisine.phases, cfg.multisine.line_weights
    t = np.arange(0.0, 2 * np.pi, 1e-3)
    _, ds = multisine_shape(t, w, phases, weights)
    h = 1e-5
    fd = (multisine_shape(t + h, w, phases, weights)[0] - multisine_shape(t - h, w, phases, weights)[0]) / (2 * h)
    np.testing.assert_allclose(ds, fd, rtol=0, atol=2 * h ** 2 / 6 * np.sum(weights * w ** 3))


def test_step_sinusoid_vector_amplitude():
    t = np.arange(0, 1, 0.1)
    np.testing.assert_array_equal(signals.step(t, 2.0, t0=0.5), np.where(t >= 0.5, 2.0, 0.0))
    s = signals.sinusoid(t, [1.0, -2.0], 3.0)
    assert s.shape == (10, 2)
    np.testing.assert_allclose(s[:, 1], -2.0 * np.sin(3.0 * t))


def test_sum_of_cosines_peak_and_band():
    t = np.arange(0, 60, 0.005)
    x = signals.sum_of_cosines(t, 0.1, 1.0, 10.0, n=10, seed=0)
    assert abs(np.max(np.abs(x)) - 0.1) < 1e-15
    X = np.abs(np.fft.rfft(x))
    w = 2 * np.pi * np.fft.rfftfreq(t.size, 0.005)
    assert np.sum(X[(w < 0.8) | (w > 10.5)] ** 2) < 0.02 * np.sum(X ** 2)


def test_trapezoid_shape_and_repeat():
    t = np.arange(0, 5, 0.01)
    v = signals.trapezoid(t, 0.2, t_ramp=0.5, t_flat=1.0, t0=1.0)
    assert v[t < 1.0].max() == 0.0
    np.testing.assert_allclose(v[(t > 1.5 + 1e-9) & (t < 2.5 - 1e-9)], 0.2)
    np.testing.assert_allclose(v[t > 3.0 + 1e-9], 0.0, atol=1e-15)
    # Area = v_max (t_ramp + t_flat).
    assert abs(np.sum(v) * 0.01 - 0.2 * 1.5) < 1e-3
    rep = signals.trapezoid(np.arange(0, 6, 0.01), 1.0, 0.5, 1.0, t_rest=1.0)
    assert abs(np.sum(rep) * 0.01) < 1e-6            # back and forth: net displacement zero
    assert rep.min() == -1.0


def test_nrmse_closed_form_and_pooling():
    y_star = np.array([1.0, -1.0, 1.0, -1.0])
    assert nrmse(y_star + 0.5, y_star) == pytest.approx(0.5)
    Y = np.column_stack([y_star, 2 * y_star])
    # Pooled: sqrt(mean(err^2)) / sqrt(mean(y*^2)) over all entries.
    err = np.column_stack([np.full(4, 0.1), np.zeros(4)])
    assert nrmse(Y + err, Y) == pytest.approx(np.sqrt(0.01 / 2) / np.sqrt(5 / 2))
    with pytest.raises(InputError, match='y_star'):
        nrmse(y_star, np.zeros(4))
    with pytest.raises(InputError, match='y'):
        nrmse(y_star, np.ones(3))


def test_improvement():
    assert improvement_pct(0.156, 0.092) == pytest.approx(41.0256, abs=1e-3)
    assert improvement_pct(0.1, 0.2) == pytest.approx(-100.0)
    with pytest.raises(InputError, match='nrmse_pid'):
        improvement_pct(0.0, 0.1)


@pytest.mark.parametrize('w', [2.0, 7.3, 31.0])
def test_dft_gain_phase_first_order(w):
    ts, tau = 0.005, 0.05
    a = np.exp(-ts / tau)                      # ZOH of 1/(tau s + 1): (1-a) z^-1 / (1 - a z^-1)
    t = np.arange(0, 20, ts)
    r = np.sin(w * t)
    y = sps.lfilter([0.0, 1 - a], [1.0, -a], r)
    G = (1 - a) * np.exp(-1j * w * ts) / (1 - a * np.exp(-1j * w * ts))
    gain, phase = dft_gain_phase(r, y, ts, w, settle=1.0)
    assert gain == pytest.approx(abs(G), rel=2e-3)
    assert phase == pytest.approx(np.angle(G), abs=2e-3)


def test_dft_gain_phase_mimo_and_bode():
    ts, t = 0.01, np.arange(0, 30, 0.01)
    exps = []
    for w in (1.0, 3.0, 9.0):
        r = np.column_stack([np.sin(w * t), np.cos(w * t)])
        y = np.column_stack([0.5 * np.sin(w * t - 0.3), 2.0 * np.cos(w * t - 1.2)])
        exps.append((w, r, y))
    w, g, p = bode_points(exps, ts, settle=0.5)
    np.testing.assert_allclose(g, [[0.5, 2.0]] * 3, rtol=2e-3)
    np.testing.assert_allclose(p, [[-0.3, -1.2]] * 3, atol=2e-3)
    with pytest.raises(InputError, match='settle'):
        dft_gain_phase(t, t, ts, 0.1, settle=0.0)


# -- torque figures ---------------------------------------------------------------------------------
def test_torque_figures_of_a_sinusoid_are_its_closed_forms():
    """A sin(w t) over whole periods, logged at 1 kHz: RMS about the mean A/sqrt(2); the rate,
    a difference over T = 5 ms, RMS A (2 sin(w T / 2) / T) / sqrt(2). An offset changes neither."""
    a, w, ts = 0.7, 2 * np.pi * 4.0, 0.001
    t = np.arange(int(round(2.0 / ts))) * ts                 # eight periods
    tau = 3.0 + a * np.sin(w * t)
    rms, rate = torque_figures(tau[:, None], ts)
    T = TORQUE_FIGURE_TS
    assert rms == pytest.approx(a / np.sqrt(2), rel=1e-3)
    # The rate's N - 1 differences of N = 400 samples miss one of the eight whole periods' samples:
    # at most 2 / N off the closed form.
    assert rate == pytest.approx(a * 2 * np.sin(w * T / 2) / T / np.sqrt(2), rel=2 / 400)


def test_torque_figures_read_a_held_command_at_its_own_rate_and_pool_the_joints():
    """A 200 Hz command held over 1 kHz samples reads as the 200 Hz samples themselves; two joints
    pool as the vector norm (two equal columns: sqrt(2) times one)."""
    rng = np.random.default_rng(3)
    at_200 = rng.normal(size=400)
    held = np.repeat(at_200, 5)
    expected = (np.std(at_200), np.sqrt(np.mean((np.diff(at_200) / 0.005) ** 2)))
    assert torque_figures(held[:, None], 0.001) == pytest.approx(expected, rel=1e-12)
    assert torque_figures(at_200, 0.005) == pytest.approx(expected, rel=1e-12)
    both = torque_figures(np.stack([held, held], axis=1), 0.001)
    assert both == pytest.approx(tuple(np.sqrt(2) * np.array(expected)), rel=1e-12)
    with pytest.raises(InputError, match='ts'):
        torque_figures(held, 0.003)
