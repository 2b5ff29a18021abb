"""Short versions of experiments 1, 4 and 6 through the whole pipeline (probe, train, evaluate, report).

Seconds of probing and small orders: these check structure and sanity, not the paper's numbers.
"""
import json
import os

import numpy as np
import pytest
import yaml

from ifir_ros.experiment.config import find_experiment
from ifir_ros.experiment_cli import main


def shortened(name, tmp_path, probe=None, trainer=None, exp=None):
    """A copy of config/NAME.yaml with shorter probing, lower order and fewer tests."""
    with open(find_experiment(name)) as f:
        doc = yaml.safe_load(f)
    for section, values in (('probe', probe), ('trainer', trainer), ('experiment', exp)):
        doc[section]['ros__parameters'].update(values or {})
    path = tmp_path / f'{name}.yaml'
    path.write_text(yaml.safe_dump(doc))
    return path


def run(path, out):
    assert main([str(path), '--out', str(out), '--quiet']) == 0
    res = json.loads((out / 'results.json').read_text())
    report = (out / 'report.md').read_text()
    for png in ('passivity.png', 'open_loop.png'):
        assert os.path.getsize(out / png) > 5000
    return res, report


def test_joint_nominal_short(tmp_path):
    path = shortened('joint_nominal', tmp_path, probe={'duration': 20.0}, trainer={'order': 40},
                     exp={'bode': {'frequencies': [4.0, 12.0], 'amplitude': 0.5, 'periods': 2, 'settle': 0.5}})
    res, report = run(path, tmp_path / 'out')
    assert res['experiment'] == 'joint_nominal'
    (row,) = res['rows']
    assert row['profile'] == 'step' and row['case'] == 'nominal'
    for c in ('pid', 'ifir'):
        assert row['stable'][c] is True
        assert np.isfinite(row['nrmse'][c]) and 0 < row['nrmse'][c] < 1.0
    assert row['improvement_pct'] == pytest.approx(
        100 * (row['nrmse']['pid'] - row['nrmse']['ifir']) / row['nrmse']['pid'])
    assert row['paper'] == {'pid': 0.156, 'ifir': 0.092, 'improvement_pct': 41.0}
    assert res['passivity']['ifir']['certified'] and res['passivity']['pid']['certified']
    assert set(res['bode']) == {'pid', 'ifir'} and len(res['bode']['ifir']['w']) == 2
    assert (tmp_path / 'out' / 'time_step.png').exists() and (tmp_path / 'out' / 'bode.png').exists()
    assert '0.156' in report and ('Differs from the paper' in report or 'agree' in report)


def test_joint_second_order_short_reports_the_unconstrained_controller(tmp_path):
    path = shortened('joint_second_order', tmp_path, probe={'duration': 20.0}, trainer={'order': 40},
                     exp={'profiles': ['step']})
    res, _ = run(path, tmp_path / 'out')
    (row,) = res['rows']
    assert row['stable']['pid'] is True and row['stable']['ifir'] is True
    assert row['stable']['ifir_unconstrained'] in (True, False)
    assert res['passivity']['ifir']['certified'] is True
    unc = res['passivity']['ifir_unconstrained']
    assert unc['certified'] is (unc['bound'] >= 0)   # reported by the certificate, whatever it is


def test_cartesian_mimo_short(tmp_path):
    path = shortened('cartesian_mimo_mr1', tmp_path, probe={'duration': 12.0, 'settle_time': 0.5},
                     trainer={'order': 20}, exp={'profiles': ['trapezoid'], 'trapezoid': {'duration': 2.0}})
    res, _ = run(path, tmp_path / 'out')
    (row,) = res['rows']
    for c in ('pid', 'ifir'):
        assert row['stable'][c] is True and 0 < row['nrmse'][c] < 1.0
    assert res['passivity']['ifir']['certified'] is True
    assert res['passivity']['pid']['certified'] is True


def test_set_overrides_reach_the_setup_and_bad_ones_are_named():
    from ifir_ros.core.errors import InputError
    from ifir_ros.experiment.run import load_setup
    from ifir_ros.experiment_cli import parse_overrides
    setup = load_setup('joint_nominal', parse_overrides(['trainer.passivity.eps=3.0', 'bridge.strip_length=0.8',
                                                         'experiment.step.amplitude=0.5']))
    assert setup.trainer['passivity.eps'] == 3.0 and setup.bridge['strip_length'] == 0.8
    assert setup.exp['step.amplitude'] == 0.5 and setup.trainer['order'] == 500
    with pytest.raises(InputError) as info:
        load_setup('joint_nominal', parse_overrides(['trainer.passivity.rho=2']))
    assert info.value.field == 'passivity.rho'
    with pytest.raises(InputError) as info:
        load_setup('joint_nominal', parse_overrides(['trainr.order=3']))
    assert info.value.field == '--set'
    assert main(['joint_nominal', '--set', 'nodot=3', '--quiet']) == 2
