"""Trainer rules: eps from the VRFT PID's margin, the kernel prior stage, and the prediction on a rigid plant."""
import numpy as np
import pytest

from ifir_ros.core.prediction import channel as prediction
from ifir_ros.core.vrft import virtual_error as vrft
from ifir_ros.core.probe_data import ProbeData
from ifir_ros.core.vrft.reference_model import ReferenceModel
from ifir_ros.core.training.pipeline import train
from ifir_ros.core.passivity.controller_certificate import certify_controller

from test_training import config, plant_data


@pytest.fixture(scope='module')
def data():
    return plant_data(seconds=30.0)


def test_eps_rule_pid_sets_eps_to_the_fraction_of_the_pid_margin(data):
    res = train(data, config(passivity={'eps': 1e-4, 'eps_rule': 'pid', 'eps_fraction': 0.5}))
    margin = res.specs['pid'].passivity['bound']
    assert margin > 1.0                                  # kp ~ 2 on this plant: 2 kp ~ 4
    assert res.report['eps'] == {'rule': 'pid', 'value': pytest.approx(0.5 * margin)}
    cert = certify_controller(res.specs['ifir'])
    assert cert.certified and cert.bound >= 0.5 * margin * (1 - 1e-3)


def test_eps_rule_fixed_keeps_the_configured_eps(data):
    res = train(data, config(passivity={'eps': 0.3, 'eps_rule': 'fixed'}))
    assert res.report['eps'] == {'rule': 'fixed', 'value': 0.3}


@pytest.fixture(scope='module')
def wide_data():
    """The same probe with lines up to 60 rad/s, past twice M_r's 20 rad/s pole."""
    return plant_data(seconds=30.0, harmonics=(1, 2, 3, 5, 8, 13, 21, 34, 60))


@pytest.mark.parametrize('profile', ['random_steps', 'step'])
def test_eps_rule_predicted_keeps_the_candidate_with_the_lowest_predicted_nrmse(wide_data, profile):
    data = wide_data
    fractions = [0.25, 1.0, 3.0]
    res = train(data, config(passivity={'eps': 1e-4, 'eps_rule': 'predicted', 'eps_fractions': fractions,
                                        'eps_selection_profile': profile}))
    margin = res.specs['pid'].passivity['bound']
    report = res.report['eps']
    assert report['rule'] == 'predicted' and report['profile'] == profile
    tried = report['candidates']
    assert [c['eps'] for c in tried] == pytest.approx([f * margin for f in fractions])
    # Each candidate's figure is what the prediction gives its controller on the declared profile,
    # recomputed here for the chosen one; the chosen one is the lowest, and it is certified with
    # its own eps.
    scores = [c['predicted_nrmse'] for c in tried]
    assert report['value'] == pytest.approx(tried[int(np.argmin(scores))]['eps'])
    plant = prediction.line_corrected_plant(data)
    amplitude = np.sqrt(np.mean(data.y ** 2, axis=0))
    model = ReferenceModel.first_order(0.05)
    assert prediction.predicted_selection_nrmse(plant, res.specs['ifir'], model, amplitude,
                                                profile) == pytest.approx(min(scores))
    assert len(set(np.round(scores, 9))) == len(scores)      # the candidates differ
    cert = certify_controller(res.specs['ifir'])
    assert cert.certified and cert.bound >= report['value'] * (1 - 1e-3)
    # What a user waits for: the iFIR's seconds hold the whole training up to it (the PID, every
    # candidate), more than its own synthesis; the report's the whole run.
    training = res.specs['ifir'].training
    assert training['synthesis_seconds'] == pytest.approx(sum(training['timings'].values()), abs=1e-3)
    assert training['seconds'] >= report['seconds'] + res.specs['pid'].training['seconds'] - 1e-3
    assert res.report['seconds'] >= training['seconds']


def test_the_random_steps_profile_is_in_the_band_of_m_r_from_rest_and_within_the_amplitude():
    """random_steps: from rest, levels within +-amplitude per channel, holds 4-12 of M_r's slowest
    time constants (so a slower M_r gets slower steps), the same every call."""
    amplitude = np.array([0.5, 2.0])
    for tau in (0.02, 0.2):
        model = ReferenceModel.first_order(tau)
        r = prediction.selection_reference('random_steps', model, amplitude, 0.001, 2)
        assert r.shape[1] == 2 and np.all(r[0] == 0.0)
        assert np.all(np.abs(r) <= amplitude)
        change = np.flatnonzero(np.any(np.diff(r, axis=0) != 0, axis=1)) + 1
        holds = np.diff(np.concatenate([[0], change, [len(r)]])) * 0.001
        assert len(holds) == prediction.SELECTION_HOLDS + 1
        assert np.all((holds >= 4 * tau - 1e-3) & (holds <= 12 * tau + 1e-3)), holds
        np.testing.assert_array_equal(
            r, prediction.selection_reference('random_steps', model, amplitude, 0.001, 2))
    # A second-order M_r: an underdamped pair decays with the time constant 1 / (zeta wn).
    wn, zeta = 30.0, 0.5
    r = prediction.selection_reference('random_steps', ReferenceModel.second_order(wn, zeta),
                                       1.0, 0.001, 1)
    change = np.flatnonzero(np.diff(r[:, 0]) != 0) + 1
    holds = np.diff(np.concatenate([[0], change, [len(r)]])) * 0.001
    assert holds.min() >= 4 / (zeta * wn) - 1e-3 and holds.max() <= 12 / (zeta * wn) + 1e-3


def test_eps_rule_predicted_falls_back_to_the_pid_rule_when_the_lines_stop_below_the_loop_band(data):
    # The fixture's lines end at 10 rad/s; M_r's pole is at 20 rad/s.
    res = train(data, config(passivity={'eps': 1e-4, 'eps_rule': 'predicted', 'eps_fraction': 0.5}))
    report = res.report['eps']
    assert 'below twice' in report['fallback'] and 'candidates' not in report
    assert report['value'] == pytest.approx(0.5 * res.specs['pid'].passivity['bound'])


def _without_lines(data):
    """The same record as a user's own: u, y, ts and a meta that names no excitation."""
    return ProbeData(u=data.u, y=data.y, ts=data.ts, segments=data.segments, meta={'robot': 'fr3'})


def test_eps_rule_predicted_falls_back_on_a_record_without_lines_whose_spectrum_stops_below(data):
    """Without its metadata the ten-line record's band comes from its input's spectrum: the top
    line (10 rad/s, to the 0.31 rad/s bin), the same fallback and the same eps."""
    cfg = config(passivity={'eps': 1e-4, 'eps_rule': 'predicted', 'eps_fraction': 0.5})
    named, bare = train(data, cfg).report['eps'], train(_without_lines(data), cfg).report['eps']
    top = max(data.meta['excitation']['frequencies_rad_s'])
    assert named['band'] == {'source': 'metadata', 'edge_rad_s': pytest.approx(top),
                             'loop_band_rad_s': pytest.approx(40.0), 'extrapolated': True}
    assert bare['band']['source'] == 'spectrum' and bare['band']['extrapolated'] is True
    assert bare['band']['edge_rad_s'] == pytest.approx(top, abs=bare['band']['resolution_rad_s'])
    assert "the input's spectrum stops at" in bare['fallback'] and 'below twice' in bare['fallback']
    assert 'candidates' not in bare and bare['value'] == pytest.approx(named['value'])


def test_eps_rule_predicted_trusts_a_record_without_lines_whose_spectrum_covers_the_loop_band(wide_data):
    """Lines to 60 rad/s, past twice M_r's pole, read off the spectrum: the candidates are tried as
    with the metadata, and the same one is kept."""
    cfg = config(passivity={'eps': 1e-4, 'eps_rule': 'predicted', 'eps_fractions': [0.25, 1.0, 3.0]})
    named, bare = train(wide_data, cfg).report['eps'], train(_without_lines(wide_data), cfg).report['eps']
    assert 'fallback' not in bare and len(bare['candidates']) == 3
    assert bare['band']['source'] == 'spectrum' and bare['band']['extrapolated'] is False
    assert bare['band']['edge_rad_s'] == pytest.approx(max(wide_data.meta['excitation']['frequencies_rad_s']),
                                                       abs=bare['band']['resolution_rad_s'])
    assert bare['value'] == pytest.approx(named['value'])


def test_eps_rule_predicted_falls_back_when_the_spectrum_shows_no_excited_band():
    """A record of the noise floor alone: nothing to judge eps on, so the pid rule, saying why."""
    from ifir_ros.core.training.pipeline import _band_below_the_loop
    rng = np.random.default_rng(7)
    u = rng.standard_normal((30000, 1))
    noise = ProbeData(u=u, y=0.1 * rng.standard_normal(u.shape), ts=0.001, meta={})
    band, why = _band_below_the_loop(noise, ReferenceModel.first_order(0.05))
    assert band['edge_rad_s'] is None and band['extrapolated'] is True
    assert 'no excited band' in why


@pytest.mark.parametrize('fractions', [[], [0.5] * 17])
def test_eps_rule_predicted_refuses_an_empty_or_long_candidate_list(wide_data, fractions):
    from ifir_ros.core.errors import InputError
    with pytest.raises(InputError, match='passivity.eps_fractions'):
        train(wide_data, config(passivity={'eps_rule': 'predicted', 'eps_fractions': fractions}))


def test_tc_prior_is_reported_and_trades_data_fit_for_the_prior(data):
    plain = train(data, config(order=40, baselines=['ifir_unconstrained']))
    res = train(data, config(order=40, baselines=['ifir_unconstrained'], vrft={'regularization': 'tc'}))
    prior = res.report['prior']
    assert prior['kind'] == 'tc' and 0.0 < prior['decay'] < 1.0 and prior['gamma'] > 0.0
    fit = res.specs['ifir_unconstrained'].training
    assert fit['objective'] <= fit['objective_with_prior']
    assert fit['objective'] >= plain.specs['ifir_unconstrained'].training['objective'] * (1 - 1e-9)
    assert not np.allclose(res.specs['ifir_unconstrained'].H, plain.specs['ifir_unconstrained'].H)
    assert certify_controller(res.specs['ifir']).certified


def test_prediction_on_the_rigid_plant_equals_its_true_closed_loop(data):
    """ARX(1) on the mean-resampled probe against the ZOH model of the same inertia (both near-perfect loops)."""
    res = train(data, config())
    u, y = vrft.resample(data.u, data.y, 5, method='mean', segments=data.segments)
    plant = prediction.fit_arx(u, y, 0.005, segments=vrft.resample_segments(data.segments, 5))
    J, b, ts = 0.1, 0.2, 0.005
    exact = prediction.ArxPlant(A=np.array([[np.exp(-b / J * ts)]]),
                                B=np.array([[(1 - np.exp(-b / J * ts)) / b]]), ts=ts)
    r = np.zeros((500, 1))
    r[20:] = 1.0
    model = ReferenceModel.first_order(0.05)
    specs = {n: res.specs[n] for n in ('ifir', 'pid')}
    got = prediction.predict_nrmse(plant, specs, {'step': r}, model)['step']
    want = prediction.predict_nrmse(exact, specs, {'step': r}, model)['step']
    for name in specs:
        assert got[name] == pytest.approx(want[name], abs=1.5e-3)


def test_the_report_names_the_band_source_and_marks_an_extrapolated_prediction(data):
    """training.json's eps entry and the experiment report say where the band came from and its
    edge; a prediction whose loop band lies beyond it is marked extrapolated, one that lies
    inside it is not."""
    from types import SimpleNamespace
    from ifir_ros.experiment.report import EXTRAPOLATED_MARK, margin_line, prediction_lines
    cfg = config(passivity={'eps': 1e-4, 'eps_rule': 'predicted', 'eps_fraction': 0.5})
    report = train(_without_lines(data), cfg).report
    edge = report['eps']['band']['edge_rad_s']
    assert f'excited band edge {edge:.3g} rad/s, from the spectrum' in margin_line(report)
    model = ReferenceModel.first_order(0.05)
    setup = SimpleNamespace(phase=lambda which: {'payload': 'none', 'strip_length': 1.0, 'pose': 'home'})
    for record, extrapolated in ((data, True), (_without_lines(data), True)):
        band = prediction.prediction_band(record, model)
        res = {'prediction_model': 'channels',
               'rows': [{'profile': 'step', 'predicted': {'pid': 0.1, 'ifir': 0.2, 'ifir_unconstrained': None},
                         'nrmse': {'pid': 0.1, 'ifir': 0.1, 'ifir_unconstrained': None},
                         'prediction_band': band}]}
        text = '\n'.join(prediction_lines(res, setup))
        assert band['extrapolated'] is extrapolated
        assert f'0.200{EXTRAPOLATED_MARK}' in text and 'the model extrapolates there' in text
        assert ("metadata's lines" if record is data else "input's spectrum") in text
    inside = prediction.prediction_band(data, ReferenceModel.first_order(0.5))     # pole 2 rad/s
    assert inside['extrapolated'] is False and inside['loop_band_rad_s'] == pytest.approx(4.0)
    res['rows'][0]['prediction_band'] = inside
    text = '\n'.join(prediction_lines(res, setup))
    assert EXTRAPOLATED_MARK not in text and 'inside it' in text


def test_results_rows_carry_the_band_beside_the_contract_s_predicted(data):
    """results.json keeps ``predicted`` as docs/interfaces.md fixes it (pid / ifir / ifir_unconstrained,
    numbers or null) and adds the band it was identified on beside it."""
    from ifir_ros.experiment.results import summary_rows
    from ifir_ros.experiment.run import Outcome
    from ifir_ros.experiment.setup_config import load_setup
    setup = load_setup('joint_nominal')
    band = prediction.prediction_band(_without_lines(data), setup.model)
    training = {'predicted': {'step': {'pid': 0.1, 'ifir': 0.2}}, 'prediction_band': band}
    (row,) = summary_rows(Outcome(setup, None, {}, training, [], {}))
    assert row['predicted'] == {'pid': 0.1, 'ifir': 0.2, 'ifir_unconstrained': None}
    assert row['prediction_band'] == band and band['extrapolated'] is True
