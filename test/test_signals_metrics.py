"""Signals' peak/band properties; NRMSE, improvement and DFT gain/phase against closed forms."""
import numpy as np
import pytest
from scipy import signal as sps

from ifir_ros.core.signals import profiles as signals
from ifir_ros.core.errors import InputError
from ifir_ros.core.signals.metrics import bode_points, dft_gain_phase, improvement_pct, nrmse


def _dense_t(T=200.0, ts=1e-3):
    return np.arange(0.0, T, ts)


def test_multisine_peak_band_and_derivatives():
    t = _dense_t()
    ms = signals.Multisine.from_band(0.3)
    np.testing.assert_allclose(ms.frequencies, np.arange(1.0, 11.0))
    np.testing.assert_allclose(ms.phases, np.linspace(0, np.pi, 10))
    x = ms.position(t)
    assert np.max(np.abs(x)) <= 0.3
    assert np.max(np.abs(x)) >= 0.8 * 0.3          # the bound is not wildly conservative
    np.testing.assert_allclose(signals.multisine(t, 0.3), x)
    # Derivatives against central differences.
    h = 1e-5
    tt = t[:2000]
    np.testing.assert_allclose(ms.velocity(tt), (ms.position(tt + h) - ms.position(tt - h)) / (2 * h),
                               atol=1e-6)
    np.testing.assert_allclose(ms.acceleration(tt), (ms.velocity(tt + h) - ms.velocity(tt - h)) / (2 * h),
                               atol=1e-5)
    np.testing.assert_allclose(signals.multisine_velocity(tt, 0.3), ms.velocity(tt))


def test_multisine_spectrum_in_band():
    ts, T = 0.01, 2 * np.pi * 20           # 20 periods of the 1 rad/s fundamental
    t = np.arange(0, T, ts)
    x = signals.multisine(t, 1.0, n_sines=4, w_min=2.0, w_max=5.0, seed=3)
    X = np.abs(np.fft.rfft(x))
    w = 2 * np.pi * np.fft.rfftfreq(t.size, ts)
    top = np.sort(w[np.argsort(X)[-4:]])
    np.testing.assert_allclose(top, [2.0, 3.0, 4.0, 5.0], atol=0.06)
    assert np.max(np.abs(x)) <= 1.0


def test_multisine_seed_phases_random_in_range():
    ms = signals.Multisine.from_band(1.0, seed=1)
    assert np.all((ms.phases >= 0) & (ms.phases <= np.pi))
    assert not np.allclose(ms.phases, np.linspace(0, np.pi, 10))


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
