"""The iFIR's gain above the loop's band: its closed form, the price on it in the fit, and what
the trainer reports (core/vrft/smoothness.py, core/controllers/spec.py).

Against independent computations: the quadratic form against |C|^2 evaluated tap by tap, the closed
-form frequency responses against the streaming controllers' steady state on a sinusoid. Against the
optimisation: a higher price gives a lower band gain and a higher fit cost, every one certified.
"""
import numpy as np
import pytest

from ifir_ros.core.controllers.spec import ControllerSpec, band_gains, frequency_response, make_controller
from ifir_ros.core.errors import InputError
from ifir_ros.core.passivity.controller_certificate import certify_controller
from ifir_ros.core.training.pipeline import train
from ifir_ros.core.vrft import regularization, smoothness

from test_training import config, plant_data

TS = 0.005


def test_the_band_form_is_the_mean_squared_gain_over_the_band():
    """theta' W theta summed over output rows equals the squared RMS band gain that `band_gains`
    computes from the closed-form frequency response, on the same grid."""
    rng = np.random.default_rng(0)
    m, nc, w_lo = 7, 2, 100.0
    H, Gamma = rng.normal(size=(m, nc, nc)), rng.normal(size=(nc, nc))
    W = smoothness.band_form(m, nc, TS, w_lo)
    theta = regularization.pack_taps(H, Gamma)
    quad = sum(row @ W @ row for row in theta)
    spec = ControllerSpec(kind='ifir', ts=TS, nc=nc, order=m, H=H, Gamma=Gamma)
    assert quad == pytest.approx(band_gains(spec, w_lo)[0] ** 2, rel=1e-12)
    assert np.allclose(W, W.T) and np.linalg.eigvalsh(W).min() > -1e-12


@pytest.mark.parametrize('kind', ['ifir', 'pid'])
def test_the_closed_form_response_is_the_streaming_controllers_steady_state(kind):
    """C(e^{j w ts}) against the streaming controller driven by e = cos(w t): the steady state,
    past the integral's constant, is |C| cos(w t + arg C)."""
    if kind == 'ifir':
        spec = ControllerSpec(kind='ifir', ts=TS, nc=1, order=3, H=np.array([[[2.0]], [[-0.5]], [[0.25]]]),
                              Gamma=np.array([[4.0]]))
    else:
        spec = ControllerSpec(kind='pid', ts=TS, nc=1, kp=np.array([[2.0]]), ki=np.array([[4.0]]),
                              kd=np.array([[0.01]]), derivative_filter_tau=0.02)
    w = 150.0
    C = frequency_response(spec, [w])[0, 0, 0]
    controller = make_controller(spec)
    t = np.arange(4000) * TS
    u = np.array([controller.step(np.array([np.cos(w * tk)]))[0] for tk in t])
    # Drop the integral's constant (the mean of a whole number of periods) and fit |C|, arg C.
    tail = slice(2000, 2000 + int(round(20 * 2 * np.pi / w / TS)))
    basis = np.stack([np.cos(w * t[tail]), -np.sin(w * t[tail]), np.ones(tail.stop - tail.start)], axis=1)
    a, b, _ = np.linalg.lstsq(basis, u[tail], rcond=None)[0]
    assert a + 1j * b == pytest.approx(C, rel=1e-3)


@pytest.fixture(scope='module')
def wide():
    return plant_data(seconds=30.0, harmonics=(1, 2, 3, 5, 8, 13, 21, 34, 60), noise=1e-3)


def test_a_higher_price_gives_a_lower_band_gain_at_a_higher_fit_cost_and_stays_certified(wide):
    gains, costs = [], []
    for weight in (0.0, 0.1, 1.0, 10.0):
        res = train(wide, config(order=40, baselines=[], vrft={'hf_gain_rule': 'fixed', 'hf_gain_weight': weight},
                                 passivity={'eps': 1e-4, 'eps_rule': 'fixed'}))
        spec = res.specs['ifir']
        assert certify_controller(spec).certified
        gains.append(spec.training['band_gain']['rms'])
        costs.append(spec.training['objective'])
        assert ('smoothness' in res.report) == (weight > 0)
    assert all(a > b for a, b in zip(gains, gains[1:])), gains
    assert all(a < b for a, b in zip(costs, costs[1:])), costs


def test_the_pid_rule_prices_down_to_the_pids_band_gain_while_the_tracking_cost_is_small():
    """vrft.hf_gain_rule pid: the weights in order until the iFIR's band gain RMS is at most the
    VRFT PID's; a weight whose predicted NRMSE (the selection profile, on the record's model) is over
    (1 + HF_RULE_TRACKING_COST) the unpriced one's is refused and the one before kept. With the pid
    eps rule the iFIR written is the kept candidate, certified."""
    from ifir_ros.core.training.options import HF_RULE_TRACKING_COST, HF_RULE_WEIGHTS
    # Noisy dq: the PID fits no derivative (its band gain is about its kp) while the iFIR's taps
    # pick the noise up, so the rule climbs the weights until the tracking cost stops it.
    noisy = plant_data(seconds=30.0, harmonics=(1, 2, 3, 5, 8, 13, 21, 34, 60), noise=1e-2)
    res = train(noisy, config(order=40, baselines=['pid'], passivity={'eps': 1e-4, 'eps_rule': 'pid'},
                              vrft={'hf_gain_rule': 'pid'}))
    entry = res.report['smoothness']
    tried, target = entry['candidates'], entry['pid_band_gain_rms']
    assert target == pytest.approx(res.specs['pid'].training['band_gain']['rms'])
    assert [c['weight'] for c in tried] == list(HF_RULE_WEIGHTS[:len(tried)]) and len(tried) >= 3
    unpriced = tried[0]['predicted_nrmse']
    kept = [c for c in tried if 'refused' not in c]
    assert all(c['band_gain_rms'] > target for c in kept[:-1])
    assert all(c['predicted_nrmse'] <= (1 + HF_RULE_TRACKING_COST) * unpriced for c in kept)
    last = tried[-1]
    assert last['band_gain_rms'] <= target or last.get('refused') == 'tracking'
    if 'refused' in last:
        assert last['predicted_nrmse'] > (1 + HF_RULE_TRACKING_COST) * unpriced
    assert entry['hf_gain_weight'] == kept[-1]['weight'] > 0.0
    spec = res.specs['ifir']
    assert spec.training['band_gain']['rms'] == pytest.approx(kept[-1]['band_gain_rms'], rel=1e-9)
    assert certify_controller(spec).certified


def test_every_controller_reports_its_band_gain_on_the_ifirs_band(wide):
    res = train(wide, config(order=20, baselines=['pid']))
    tau = 0.05
    for name, spec in res.specs.items():
        entry = spec.training['band_gain']
        assert entry['band_rad_s'] == pytest.approx([5.0 / tau, np.pi / TS])
        assert (entry['rms'], entry['peak']) == pytest.approx(band_gains(spec, 5.0 / tau, np.pi / TS))
        assert entry['peak'] >= entry['rms'] > 0, name


def test_an_empty_band_is_refused_by_name(wide):
    with pytest.raises(InputError, match='vrft.hf_band_start'):
        train(wide, config(order=20, baselines=[], vrft={'hf_gain_rule': 'pid', 'hf_band_start': 400.0}))


def test_the_pid_rule_sets_no_price_where_the_record_cannot_judge_its_cost():
    """The ten-line record stops below twice M_r's pole: no prediction can price the tracking, so
    the rule leaves the fit unpriced and says why."""
    res = train(plant_data(seconds=30.0), config(order=20, baselines=['pid'], vrft={'hf_gain_rule': 'pid'}))
    entry = res.report['smoothness']
    assert entry['hf_gain_weight'] == 0.0 and 'cannot judge' in entry['note'] and 'candidates' not in entry
    unpriced = train(plant_data(seconds=30.0), config(order=20, baselines=['pid']))
    np.testing.assert_array_equal(res.specs['ifir'].H, unpriced.specs['ifir'].H)
