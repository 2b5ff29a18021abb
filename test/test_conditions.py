"""One controller across conditions: several probe records trained as one (core/training/records.py).

Against an independent computation: the joined record's Gram matrix is the records' Grams summed
with their weights, and the unconstrained fit of two records is the solution of those summed normal
equations. Against Theorem 1: the two-record passive iFIR is certified. And through ``ifir_train``.
"""
import json
import subprocess
import sys

import numpy as np
import pytest
import yaml

from ifir_ros.core.errors import InputError
from ifir_ros.core.passivity.controller_certificate import certify_controller
from ifir_ros.core.probe_data import ProbeData
from ifir_ros.core.training.pipeline import train
from ifir_ros.core.training.preparation import prepare_signals
from ifir_ros.core.training.records import condition_weights, join_records
from ifir_ros.core.vrft.gram import ifir_gram
from ifir_ros.formats.probe_file import save_probe_data

from test_training import config, plant_data

ORDER, TS = 20, 0.005


@pytest.fixture(scope='module')
def plates():
    """Two rigid plants (inertia 0.1 and 0.25), probed for 20 s and 12 s: unequal lengths."""
    return plant_data(seconds=20.0, seed=1), plant_data(seconds=12.0, seed=2, J=0.25, b=0.3)


def _gram(data, options):
    prepared = prepare_signals(data, options.vrft, options.reference_model.model(nc=1), TS)
    return ifir_gram(prepared.e, prepared.u, ORDER, TS, prepared.segments, prepared.valid)


@pytest.mark.parametrize('weights', [None, [3.0, 1.0]])
def test_the_joined_records_gram_is_the_weighted_sum_of_their_grams(plates, weights):
    """Record k scaled by sqrt(w_k n / n_k): the joined Gram is sum_k (w_k n / n_k) Gram_k, the
    cost sum_k w_k J_k (no regressor crosses the join)."""
    options = config(order=ORDER)
    joined = join_records(plates, weights)
    w = condition_weights(plates, weights)
    n = sum(p.n for p in plates)
    grams = [_gram(p, options) for p in plates]
    scale = w * n / np.array([p.n for p in plates])
    total = _gram(joined, options)
    np.testing.assert_allclose(total.R, sum(c * g.R for c, g in zip(scale, grams)), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(total.b, sum(c * g.b for c, g in zip(scale, grams)), rtol=1e-9, atol=1e-12)
    assert total.n == sum(g.n for g in grams)
    assert [c['weight'] for c in joined.meta['conditions']] == pytest.approx(list(w))


def test_the_unconstrained_two_record_fit_solves_the_summed_normal_equations(plates):
    """Independent of the pipeline's join: the records' own Grams, summed with equal weights and
    solved, give the two-record ifir_unconstrained's taps."""
    options = config(order=ORDER, baselines=['ifir_unconstrained'])
    spec = train(list(plates), options).specs['ifir_unconstrained']
    n = sum(p.n for p in plates)
    grams = [_gram(p, options) for p in plates]
    R = sum(0.5 * n / p.n * g.R for p, g in zip(plates, grams))
    b = sum(0.5 * n / p.n * g.b for p, g in zip(plates, grams))
    theta = np.linalg.solve(R, b[0])
    np.testing.assert_allclose(spec.H[:, 0, 0], theta[:ORDER], rtol=1e-5, atol=1e-8)
    assert spec.Gamma[0, 0] == pytest.approx(theta[ORDER], rel=1e-5)


def test_a_two_record_controller_is_certified_and_sits_between_the_plates(plates):
    """Theorem 1 does not see the data: the two-record passive iFIR passes an independent
    certificate. Its proportional part sits between the two plates' own (kp ~ J / tau: 2 and 5)."""
    options = config(order=ORDER, baselines=['pid'])
    both = train(list(plates), options)
    assert certify_controller(both.specs['ifir']).certified
    assert certify_controller(both.specs['pid']).certified
    own = [float(train(p, options).specs['pid'].kp[0, 0]) for p in plates]
    kp = float(both.specs['pid'].kp[0, 0])
    assert min(own) < kp < max(own), (own, kp)
    conditions = both.report['data']['conditions']
    assert [c['samples'] for c in conditions] == [p.n for p in plates]


def test_records_of_other_excitations_join_without_one(plates):
    """A record of another probe (here one that names no excitation) joins; the join names an
    excitation only where every record has the same one (the period instrument needs it)."""
    own = ProbeData(u=plates[1].u, y=plates[1].y, ts=plates[1].ts, meta={'robot': 'fr3'})
    joined = join_records([plates[0], own])
    assert 'excitation' not in joined.meta and joined.meta['conditions'][1]['meta'] == {'robot': 'fr3'}
    assert join_records(plates).meta['excitation'] == plates[0].meta['excitation']


def test_records_that_cannot_be_joined_are_refused_by_name(plates):
    one = plates[0]
    other_rate = ProbeData(u=one.u[::2], y=one.y[::2], ts=0.002, meta=one.meta)
    with pytest.raises(InputError, match='data: record 2 is sampled at 0.002 s'):
        join_records([one, other_rate])
    two_channels = ProbeData(u=np.hstack([one.u, one.u]), y=np.hstack([one.y, one.y]), ts=one.ts)
    with pytest.raises(InputError, match='data: record 2 has 2 channels'):
        join_records([one, two_channels])
    with pytest.raises(InputError, match='weights'):
        join_records(plates, [1.0, -1.0])


def test_ifir_train_takes_several_records(plates, tmp_path):
    paths = []
    for i, plate in enumerate(plates):
        paths += ['--data', str(tmp_path / f'plate{i}.npz')]
        save_probe_data(tmp_path / f'plate{i}.npz', plate)
    cfg = tmp_path / 'exp.yaml'
    cfg.write_text(yaml.safe_dump({'trainer': {'ros__parameters': {'order': ORDER, 'baselines': ['pid']}}}))
    out = tmp_path / 'out'
    run = subprocess.run([sys.executable, '-m', 'ifir_ros.train_cli', *paths, '--config', str(cfg),
                          '--out', str(out), '--quiet'], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    report = json.loads((out / 'training.json').read_text())
    assert len(report['data']['conditions']) == 2
    # A bad third record is named by its path, in one line.
    bad = tmp_path / 'aborted.npz'
    save_probe_data(bad, ProbeData(u=plates[0].u, y=plates[0].y, ts=plates[0].ts,
                                   meta={'invalid': 'the robot aborted'}))
    run = subprocess.run([sys.executable, '-m', 'ifir_ros.train_cli', paths[0], paths[1], '--data', str(bad),
                          '--config', str(cfg), '--out', str(out), '--quiet'],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 2 and f'meta.invalid: {bad}' in run.stderr, run.stderr
    assert run.stderr.strip().count('\n') == 0
