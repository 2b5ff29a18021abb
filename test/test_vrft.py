"""VRFT data path: resampling, virtual error, ideal-PI recovery, pyvrft agreement, IV, prefilter."""
import math

import numpy as np
import pytest
from scipy import signal

from ifir_ros.core.errors import InputError
from ifir_ros.core.vrft.gram import ifir_gram
from ifir_ros.core.vrft.reference_model import ReferenceModel
from ifir_ros.core.probe_data import ProbeData
from ifir_ros.core.training.options import VrftOptions
from ifir_ros.core.training.preparation import prepare_signals
from ifir_ros.core.vrft.virtual_error import (anti_alias_fir, apply_prefilter, default_prefilter, factor_for,
                                iv_gram, resample, resample_segments, virtual_error)

TS = 0.005


def _first_order_plant(u, a, b):
    """y(t+1) = a y(t) + b u(t) from rest."""
    return signal.lfilter([0.0, b], [1.0, -a], u)


def _rich_input(n, seed, lead=0):
    rng = np.random.default_rng(seed)
    u = rng.standard_normal(n)
    u[:lead] = 0.0
    return u


# ---------------------------------------------------------------------- resampling
def test_mean_resampling_alignment_on_ramp():
    d, n = 5, 53
    x = np.arange(n, dtype=float)
    u_s, y_s = resample(x, 10 * x, d)
    k = np.arange(n // d)
    # u: mean of u[kD .. kD+D-1]; y: mean of y[kD-D+1 .. kD], the first window padded with y[0]
    np.testing.assert_allclose(u_s[:, 0], k * d + (d - 1) / 2)
    np.testing.assert_allclose(y_s[1:, 0], 10 * (k[1:] * d - (d - 1) / 2))
    assert y_s[0, 0] == 0.0
    assert u_s.shape == (n // d, 1)


def test_mean_resampling_per_segment():
    d = 4
    x = np.arange(30, dtype=float)
    seg = [0, 13]
    u_s, y_s = resample(x, x, d, segments=seg)
    starts = resample_segments(seg, d)
    np.testing.assert_array_equal(starts, [0, 3])
    assert len(u_s) == 13 // d + 17 // d
    # the second segment's first y sample does not reach back into the first segment
    assert y_s[starts[1], 0] == 13.0
    np.testing.assert_allclose(u_s[starts[1]:, 0], 13 + np.arange(4) * d + 1.5)


def test_fir_resampling_uses_one_filter_on_u_and_y():
    d = 5
    rng = np.random.default_rng(3)
    u, y = rng.standard_normal(2000), np.cumsum(rng.standard_normal(2000))
    u_s, y_s = resample(u, y, d, method='fir')
    taps = anti_alias_fir(d)
    half = len(taps) // 2
    for x, x_s in ((u, u_s), (y, y_s)):
        ref = np.convolve(x, taps, mode='same')[::d]       # centred (zero-phase) filter
        inner = slice(half // d + 1, len(ref) - half // d - 1)
        np.testing.assert_allclose(x_s[inner, 0], ref[inner], atol=1e-10)
    # anti-alias: a tone above the new Nyquist is removed, a DC level passes
    t = np.arange(4000)
    tone = np.sin(2 * np.pi * 0.45 * t) + 1.0
    _, tone_s = resample(tone, tone, d, method='fir')
    np.testing.assert_allclose(tone_s[50:-50, 0], 1.0, atol=1e-2)


def test_factor_for():
    assert factor_for(0.001, 0.005) == 5
    with pytest.raises(InputError, match='ts'):
        factor_for(0.001, 0.0025)
    with pytest.raises(InputError, match='ts'):
        factor_for(0.001, -1.0)


# ---------------------------------------------------------------------- virtual error
def test_virtual_error_per_segment():
    model = ReferenceModel.second_order(30.0, 0.7)
    r1, r2 = _rich_input(400, 1, lead=2), _rich_input(300, 2, lead=2)
    y = np.concatenate([model.simulate(r1, TS), model.simulate(r2, TS)])
    e, valid = virtual_error(y, model, TS, segments=[0, 400])
    r = np.concatenate([r1, r2])
    assert not valid[399] and not valid[-1] and valid[400] and valid[:399].all()
    np.testing.assert_allclose(e[valid], (r - y)[valid], atol=1e-10)
    # across the boundary the single-record inverse is wrong: the segmentation matters
    e_joined, _ = virtual_error(y, model, TS)
    assert abs(e_joined[399] - (r - y)[399]) > 1e-3


# ---------------------------------------------------------------------- the key VRFT test
def test_vrft_recovers_the_ideal_pi():
    # Plant P = b/(z-a), M = (1-p)/(z-p).
    # C* = M/(P(1-M)) = (1-p)(z-a)/(b(z-1)) = kp + ki ts z/(z-1):
    # kp + ki ts = (1-p)/b and kp = a(1-p)/b.
    a, b, tau = 0.97, 0.02, 0.04
    p = math.exp(-TS / tau)
    kp = a * (1 - p) / b
    ki = (1 - p) * (1 - a) / (b * TS)
    u = _rich_input(4000, 7)
    y = _first_order_plant(u, a, b)
    model = ReferenceModel.first_order(tau)
    e, valid = virtual_error(y, model, TS)
    g = ifir_gram(e, u, 1, TS, valid=valid)
    theta = np.linalg.solve(g.R, g.b[0])
    np.testing.assert_allclose(theta, [kp, ki], rtol=1e-6)
    assert g.cost(theta[None]) < 1e-18
    # a longer FIR finds the same controller (extra taps zero)
    g4 = ifir_gram(e, u, 4, TS, valid=valid)
    theta4 = np.linalg.solve(g4.R, g4.b[0])
    np.testing.assert_allclose(theta4, [kp, 0, 0, 0, ki], atol=1e-6 * kp)


def test_matches_pyvrft_coefficients():
    vrft = pytest.importorskip('vrft')
    m, n, lead = 4, 3000, 10
    tau = 0.03
    u = _rich_input(n, 11, lead=lead)
    # a second-order plant: the PI is not ideal, so the fit is a genuine compromise
    y = signal.lfilter([0.0, 0.01, 0.008], [1.0, -1.6, 0.65], u)
    model = ReferenceModel.first_order(tau)
    bm, am = model.discretize(TS)
    td = signal.dlti(np.trim_zeros(bm, "f"), am, dt=TS)   # b1/(z - p): no leading zero
    basis = [[signal.dlti([1.0], [1.0] + [0.0] * k, dt=TS)] for k in range(m)]   # SISO: one per row
    basis.append([signal.dlti([TS, 0.0], [1.0, -1.0], dt=TS)])
    ident = signal.dlti([1.0], [1.0], dt=TS)
    p_ref = vrft.design(u[:, None], y[:, None], y[:, None], td, basis, ident).ravel()
    e, valid = virtual_error(y, model, TS)
    g = ifir_gram(e, u, m, TS, valid=valid)
    theta = np.linalg.solve(g.R, g.b[0])
    # leading zeros make pyvrft's zero-padded start rows vanish, so the problems coincide
    np.testing.assert_allclose(theta, p_ref, rtol=1e-8, atol=1e-10 * np.max(np.abs(p_ref)))
    assert np.min(np.abs(p_ref)) > 1e-6 * np.max(np.abs(p_ref))


# ---------------------------------------------------------------------- prefilter
def test_default_prefilter_is_m_times_one_minus_m():
    model = ReferenceModel.second_order(25.0, 0.8)
    b, a = default_prefilter(model, TS)
    bm, am = model.discretize(TS)
    w = np.linspace(0.01, 3.0, 40)
    _, h = signal.freqz(b, a, w)
    _, hm = signal.freqz(bm, am, w)
    np.testing.assert_allclose(h, hm * (1 - hm), rtol=1e-9)


def test_apply_prefilter_per_segment_and_commutes_with_fit():
    rng = np.random.default_rng(4)
    x = rng.standard_normal((500, 2))
    L = ([0.2, 0.1], [1.0, -0.7])
    out = apply_prefilter(x, L, segments=[0, 200])
    np.testing.assert_allclose(out[200:], signal.lfilter(*L, x[200:], axis=0))
    np.testing.assert_allclose(out[:200], signal.lfilter(*L, x[:200], axis=0))
    assert np.array_equal(apply_prefilter(x, None), x)
    with pytest.raises(InputError, match='prefilter'):
        apply_prefilter(x, ([1.0], [1.0, -1.5]))
    # the ideal PI still fits exactly after filtering u and e by the same L
    a, b, tau = 0.95, 0.05, 0.05
    u = _rich_input(3000, 8)
    y = _first_order_plant(u, a, b)
    model = ReferenceModel.first_order(tau)
    e, valid = virtual_error(y, model, TS)
    L = default_prefilter(model, TS)
    g = ifir_gram(apply_prefilter(e, L), apply_prefilter(u, L), 1, TS, valid=valid)
    p = math.exp(-TS / tau)
    np.testing.assert_allclose(np.linalg.solve(g.R, g.b[0]),
                               [a * (1 - p) / b, (1 - p) * (1 - a) / (b * TS)], rtol=1e-6)


# ---------------------------------------------------------------------- instrumental variables
def test_iv_removes_the_noise_bias():
    a, b, tau = 0.97, 0.02, 0.04
    p = math.exp(-TS / tau)
    truth = np.array([a * (1 - p) / b, (1 - p) * (1 - a) / (b * TS)])
    u = _rich_input(40000, 21)
    y0 = _first_order_plant(u, a, b)
    rng = np.random.default_rng(22)
    noise = 0.2 * np.std(y0)
    y1, y2 = y0 + noise * rng.standard_normal(len(u)), y0 + noise * rng.standard_normal(len(u))
    model = ReferenceModel.first_order(tau)
    e1, v1 = virtual_error(y1, model, TS)
    e2, v2 = virtual_error(y2, model, TS)
    ls = ifir_gram(e1, u, 1, TS, valid=v1 & v2)
    iv = iv_gram(e1, e2, u, 1, TS, valid=v1 & v2)
    th_ls = np.linalg.solve(ls.R, ls.b[0])
    th_iv = np.linalg.solve(iv.R, iv.b[0])
    err_ls = np.abs(th_ls - truth) / truth
    err_iv = np.abs(th_iv - truth) / truth
    assert err_ls[0] > 0.3                      # least squares shrinks the proportional gain
    assert err_iv[0] < 0.05 and err_iv[0] < 0.1 * err_ls[0]
    assert err_iv[1] < 0.15                     # the integral gain is variance-limited, not biased
    assert np.min(np.linalg.eigvalsh(iv.R)) >= -1e-9 * np.max(np.abs(iv.R))


def test_iv_gram_is_symmetrised_cross_product():
    rng = np.random.default_rng(5)
    e0 = rng.standard_normal((800, 2))
    e1, e2 = e0 + 0.1 * rng.standard_normal(e0.shape), e0 + 0.1 * rng.standard_normal(e0.shape)
    u = rng.standard_normal((800, 2))
    from ifir_ros.core.vrft.gram import regressor_rows
    phi1, t = regressor_rows(e1, 3, TS)
    phi2, _ = regressor_rows(e2, 3, TS)
    g = iv_gram(e1, e2, u, 3, TS)
    np.testing.assert_allclose(g.R, 0.5 * (phi1.T @ phi2 + phi2.T @ phi1), atol=1e-9)
    np.testing.assert_allclose(g.b, u[t].T @ phi2, atol=1e-9)


# ---------------------------------------------------------------------- the training's preparation
def test_prepare_from_1khz_data():
    # a 1 kHz first-order plant resampled to 200 Hz by means: prepare_signals == the steps by hand
    rng = np.random.default_rng(6)
    u_fast = np.repeat(rng.standard_normal(1200), 5)
    y_fast = _first_order_plant(u_fast, 0.995, 0.004)
    model = ReferenceModel.first_order(0.05)
    record = ProbeData(u=u_fast[:, None], y=y_fast[:, None], ts=0.001, segments=[0, 3000])
    data = prepare_signals(record, VrftOptions(prefilter='campi'), model, TS)
    u_s, y_s = resample(u_fast, y_fast, 5, segments=[0, 3000])
    e, valid = virtual_error(y_s, model, TS, segments=[0, 600])
    L = default_prefilter(model, TS)
    np.testing.assert_array_equal(data.segments, [0, 600])
    np.testing.assert_allclose(data.u, apply_prefilter(u_s, L, [0, 600]))
    np.testing.assert_allclose(data.e, apply_prefilter(e, L, [0, 600]))
    assert np.array_equal(data.valid, valid)
    g = ifir_gram(data.e, data.u, 3, TS, data.segments, data.valid)
    assert g.n == np.sum(valid) - 2 * 2 and g.R.shape == (4, 4)


def test_resample_by_one_is_identity_for_both_methods():
    """The 1 kHz PID is trained at the data rate: D = 1 must not filter (and must not fail)."""
    import numpy as np
    from ifir_ros.core.vrft.virtual_error import resample
    rng = np.random.default_rng(3)
    u, y = rng.normal(size=(50, 2)), rng.normal(size=(50, 2))
    for method in ('mean', 'fir'):
        us, ys = resample(u, y, 1, method=method, segments=[0, 20])
        np.testing.assert_array_equal(us, u)
        np.testing.assert_array_equal(ys, y)
