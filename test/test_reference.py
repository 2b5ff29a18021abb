"""Reference models: ZOH against closed forms, exact and approximate inverses, validation."""
import math
import warnings

import numpy as np
import pytest

from ifir_ros.core.errors import InputError
from ifir_ros.core.vrft.reference_model import ReferenceModel


TS = 0.005


def _rich(n, seed=0, nc=None):
    rng = np.random.default_rng(seed)
    r = rng.standard_normal(n if nc is None else (n, nc))
    r[:3] = 0.0
    return r


def test_first_order_zoh_closed_form():
    tau = 0.05
    b, a = ReferenceModel.first_order(tau).discretize(TS)
    p = math.exp(-TS / tau)
    np.testing.assert_allclose(b, [0.0, 1.0 - p], rtol=1e-13, atol=0)
    np.testing.assert_allclose(a, [1.0, -p], rtol=1e-13)
    assert ReferenceModel.first_order(tau).relative_degree(TS) == 1


def test_second_order_zoh_is_step_invariant():
    # ZOH is exact for a step input: the discrete step response equals the continuous one.
    wn, zeta = 30.0, 0.6
    model = ReferenceModel.second_order(wn, zeta)
    n = 200
    y = model.simulate(np.ones(n), TS)
    t = np.arange(n) * TS
    wd = wn * math.sqrt(1 - zeta ** 2)
    y_c = 1 - np.exp(-zeta * wn * t) * (np.cos(wd * t)
                                        + zeta / math.sqrt(1 - zeta ** 2) * np.sin(wd * t))
    np.testing.assert_allclose(y, y_c, atol=1e-12)


@pytest.mark.parametrize('model', [ReferenceModel.first_order(0.05),
                                   ReferenceModel.second_order(30.0, 0.7),
                                   ReferenceModel.from_tf([0.01, 1.0], [0.0004, 0.04, 1.0])],
                         ids=['first', 'second', 'zero_lhp'])
def test_exact_inverse_recovers_reference(model):
    r = _rich(3000)
    r_hat, valid = model.inverse(model.simulate(r, TS), TS)
    d = model.relative_degree(TS)
    assert not valid[-d:].any() and valid[:-d].all()
    np.testing.assert_allclose(r_hat[valid], r[valid], atol=1e-10)


def test_exact_inverse_non_minimum_phase_runs_backwards():
    model = ReferenceModel.from_tf([-0.05, 1.0], [0.0004, 0.04, 1.0])   # RHP zero at s = 20
    b, _ = model.discretize(TS)
    assert np.max(np.abs(np.roots(b[1:]))) > 1.0                       # causal inverse unstable
    r = _rich(3000, seed=1)
    r_hat, valid = model.inverse(model.simulate(r, TS), TS)
    assert valid[:2000].all() and not valid[-1]
    np.testing.assert_allclose(r_hat[valid], r[valid], atol=1e-10)


def test_exact_inverse_mimo_channels():
    model = ReferenceModel.second_order(40.0, 0.9, nc=3)
    r = _rich(1500, seed=2, nc=3)
    y = model.simulate(r, TS)
    siso = ReferenceModel.second_order(40.0, 0.9)
    np.testing.assert_allclose(y[:, 1], siso.simulate(r[:, 1], TS))
    r_hat, valid = model.inverse(y, TS)
    np.testing.assert_allclose(r_hat[valid], r[valid], atol=1e-10)


def test_inverse_without_rest_drops_the_start():
    model = ReferenceModel.second_order(30.0, 0.7)
    r = _rich(4000, seed=3)
    y = model.simulate(r, TS)
    r_hat, valid = model.inverse(y[500:], TS, initial_rest=False)
    assert not valid[:3].any() and valid[-500:-1].all()
    np.testing.assert_allclose(r_hat[valid], r[500:][valid], atol=1e-9)
    # the rest assumption is wrong here: its first samples are off
    r_rest, _ = model.inverse(y[500:], TS, initial_rest=True)
    assert abs(r_rest[0] - r[500]) > 1e-3


@pytest.mark.parametrize('model', [ReferenceModel.first_order(0.05),
                                   ReferenceModel.second_order(30.0, 0.7)], ids=['first', 'second'])
def test_fast_poles_inverse_close_at_low_frequency(model):
    ts = 0.001
    w = 2 * np.pi * 1.0
    r = np.sin(w * np.arange(5000) * ts)
    r_hat, valid = model.inverse(model.simulate(r, ts), ts, method='fast_poles')
    assert not valid[0] and valid[100:].all()
    # error of a lag of a few samples: well below 4 w ts
    assert np.max(np.abs(r_hat - r)[valid]) < 4 * w * ts
    r_slow, _ = model.inverse(model.simulate(r, ts), ts, method='fast_poles', fast_pole=10 * ts)
    assert np.max(np.abs(r_slow - r)[valid]) > np.max(np.abs(r_hat - r)[valid])


def test_fast_poles_refuses_non_minimum_phase():
    model = ReferenceModel.from_tf([-0.05, 1.0], [0.0004, 0.04, 1.0])
    with pytest.raises(InputError, match='fast_poles'):
        model.inverse(np.zeros(10), TS, method='fast_poles')


@pytest.mark.parametrize('num, den, field', [
    ([1.0], [0.05, -1.0], 'reference_model.den'),        # unstable pole
    ([1.0], [1.0, 0.0], 'reference_model.den'),          # pole at 0
    ([1.0, 1.0], [0.05, 1.0], 'reference_model.num'),    # biproper
    ([1.0, 0.0, 1.0], [0.05, 1.0], 'reference_model.num'),  # improper
    ([np.nan], [0.05, 1.0], 'reference_model.num'),
], ids=['unstable', 'integrator', 'biproper', 'improper', 'nan'])
def test_bad_models_rejected_by_name(num, den, field):
    with pytest.raises(InputError) as info:
        ReferenceModel.from_tf(num, den)
    assert info.value.field == field


def test_dc_gain_warning():
    with pytest.warns(UserWarning, match='DC gain'):
        ReferenceModel.from_tf([2.0], [0.05, 1.0])
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        ReferenceModel.from_tf([20.0], [1.0, 20.0])


def test_params_round_trip_and_errors():
    for params in ({'kind': 'first_order', 'tau': 0.05},
                   {'kind': 'second_order', 'wn': 30.0, 'zeta': 0.8},
                   {'kind': 'tf', 'num': [400.0], 'den': [1.0, 40.0, 400.0]}):
        model = ReferenceModel.from_params(params, nc=3)
        assert model.to_params() == params and model.nc == 3
    crit = {'kind': 'second_order', 'wn': 20.0, 'zeta': 1.0}
    np.testing.assert_allclose(ReferenceModel.from_params(crit).den,
                               [1.0, 40.0, 400.0])
    for params, field in (({'kind': 'first_order', 'tau': -1.0}, 'reference_model.tau'),
                          ({'kind': 'first_order'}, 'reference_model.tau'),
                          ({'kind': 'second_order', 'wn': 3.0, 'zeta': 0.0},
                           'reference_model.zeta'),
                          ({'kind': 'pid'}, 'reference_model.kind')):
        with pytest.raises(InputError) as info:
            ReferenceModel.from_params(params)
        assert info.value.field == field
    with pytest.raises(InputError, match='r'):
        ReferenceModel.first_order(0.05, nc=2).simulate(np.zeros((5, 3)), TS)
