"""Short versions of experiments 1, 4 and 6 through the whole pipeline (probe, train, evaluate, report).

Seconds of probing and small orders: these check structure and sanity, not the paper's numbers.
"""
import json

import numpy as np
import pytest
import yaml
from PIL import Image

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


# Pixel size of each report figure: its figsize in inches at the reports' 150 dpi.
DPI = 150
FIGURE_PIXELS = {'passivity.png': (975, 525), 'open_loop.png': (975, 825), 'bode.png': (975, 825),
                 'time_step.png': (1050, 450)}
# Line colours of the paper's convention (plots.COLOURS): PID blue, passive iFIR red.
CURVE_RGB = {'pid': (31, 119, 180), 'ifir': (214, 39, 40)}


def run(path, out):
    assert main([str(path), '--out', str(out), '--quiet']) == 0
    res = json.loads((out / 'results.json').read_text())
    report = (out / 'report.md').read_text()
    for png in ('passivity.png', 'open_loop.png'):
        check_figure(out / png)
    return res, report


def check_figure(path, controllers=()):
    """The PNG decodes, has its figure's pixel size and dpi, and draws each controller's colour."""
    with Image.open(path) as img:
        assert img.format == 'PNG'
        assert img.size == FIGURE_PIXELS[path.name]
        # PNG stores whole pixels per metre: 150 dpi reads back as 150.012.
        assert img.info['dpi'] == pytest.approx((DPI, DPI), abs=0.02)
        rgb = np.asarray(img.convert('RGB'), dtype=int)
    assert len(np.unique(rgb.reshape(-1, 3), axis=0)) > 50      # more than a blank canvas and text
    for name in controllers:
        near = np.abs(rgb - CURVE_RGB[name]).sum(axis=2) < 30
        assert near.sum() > 200, f'{path.name}: no {name} curve'


def report_cells(report, case, profile):
    """The cells of the results-table line of ``case`` / ``profile`` in report.md."""
    for line in report.splitlines():
        cells = [c.strip() for c in line.strip().strip('|').split('|')]
        if cells[:2] == [case, profile]:
            return cells
    raise AssertionError(f'report.md has no row for {case} / {profile}')


def assert_report_shows(report, row):
    """report.md's row carries results.json's numbers, as the report formats them."""
    cells = report_cells(report, row['case'], row['profile'])
    n = row['nrmse']
    assert cells[2] == f"{n['pid']:.3f}" and cells[3] == f"{n['ifir']:.3f}"
    assert cells[5] == f"{row['improvement_pct']:.1f}"
    stable = ['—' if row['stable'][c] is None else ('yes' if row['stable'][c] else 'NO')
              for c in ('pid', 'ifir', 'ifir_unconstrained')]
    assert cells[6] == ' / '.join(stable)
    paper = row['paper']
    assert cells[7:10] == [f"{paper['pid']:.3f}", f"{paper['ifir']:.3f}", f"{paper['improvement_pct']:.1f}"]
    return cells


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
    check_figure(tmp_path / 'out' / 'time_step.png', controllers=('pid', 'ifir'))
    check_figure(tmp_path / 'out' / 'bode.png', controllers=('pid', 'ifir'))
    cells = assert_report_shows(report, row)
    assert cells[4] == '—'                                  # no unconstrained iFIR in this experiment
    differs = np.sign(row['improvement_pct']) != np.sign(row['paper']['improvement_pct'])
    assert ('**Differs from the paper** (nominal, step)' in report) is bool(differs)
    smaller = not differs and abs(row['improvement_pct']) < 0.5 * 41.0
    assert ("**Smaller gain than the paper's** (nominal, step)" in report) is bool(smaller)


def test_joint_second_order_short_reports_the_unconstrained_controller(tmp_path):
    path = shortened('joint_second_order', tmp_path, probe={'duration': 20.0}, trainer={'order': 40},
                     exp={'profiles': ['step']})
    res, report = run(path, tmp_path / 'out')
    (row,) = res['rows']
    assert row['stable']['pid'] is True and row['stable']['ifir'] is True
    assert res['passivity']['ifir']['certified'] is True
    # Without Theorem 1's constraints the fit is not passive, and the certificate says so.
    unc = res['passivity']['ifir_unconstrained']
    assert unc['certified'] is False and unc['bound'] < 0 and unc['min_eig_F'] < 0
    assert row['paper']['ifir_unconstrained'] == 'Instability'
    # The report shows the unconstrained controller as it ran: its NRMSE if it stayed stable,
    # 'unstable' otherwise, and says where that differs from the paper's instability.
    cells = assert_report_shows(report, row)
    stayed_stable = row['stable']['ifir_unconstrained']
    assert isinstance(stayed_stable, bool)
    if stayed_stable:
        assert np.isfinite(row['nrmse']['ifir_unconstrained'])
        assert cells[4] == f"{row['nrmse']['ifir_unconstrained']:.3f}"
    else:
        assert cells[4] == 'unstable'
    assert ('the unconstrained iFIR stayed stable here' in report) is stayed_stable
    controllers = {c[0]: c for c in (line.strip('| ').split(' | ') for line in report.splitlines())
                   if c[0] in ('ifir', 'ifir_unconstrained', 'pid') and len(c) == 6}
    assert controllers['ifir_unconstrained'][3] == 'NO'
    assert controllers['ifir'][3] == 'yes' and controllers['pid'][3] == 'yes'
    assert controllers['ifir_unconstrained'][5] == f"{unc['bound']:.6f}"
    check_figure(tmp_path / 'out' / 'time_step.png', controllers=('pid', 'ifir'))


def test_cartesian_mimo_short(tmp_path):
    path = shortened('cartesian_mimo_mr1', tmp_path, probe={'duration': 12.0, 'settle_time': 0.5},
                     trainer={'order': 20}, exp={'profiles': ['trapezoid'], 'trapezoid': {'duration': 2.0}})
    res, report = run(path, tmp_path / 'out')
    (row,) = res['rows']
    for c in ('pid', 'ifir'):
        assert row['stable'][c] is True and 0 < row['nrmse'][c] < 1.0
    assert_report_shows(report, row)
    assert res['passivity']['ifir']['certified'] is True
    assert res['passivity']['pid']['certified'] is True


def test_set_overrides_reach_the_setup_and_bad_ones_are_named():
    from ifir_ros.core.errors import InputError
    from ifir_ros.experiment.setup_config import load_setup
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


def test_the_prediction_plant_is_fitted_once_per_record(tmp_path, monkeypatch):
    """Training's eps rule and the report's prediction share one plant model per probe record, and
    an experiment reusing a cached training refits nothing; the prediction is the one a fresh fit
    gives."""
    from ifir_ros.core.prediction import channel as prediction
    from ifir_ros.experiment.prediction import predict
    from ifir_ros.experiment.run import prepare_controllers
    from ifir_ros.experiment.setup_config import load_setup
    setup = load_setup(str(shortened('joint_nominal', tmp_path, probe={'duration': 20.0},
                                     trainer={'order': 40})))
    fits = []
    fit = prediction.line_corrected_plant
    monkeypatch.setattr(prediction, 'line_corrected_plant', lambda data: fits.append(1) or fit(data))
    cache = {}
    data, specs, training, _ = prepare_controllers(setup, str(tmp_path / 'a'), say=lambda line: None,
                                                   cache=cache)
    assert len(fits) == 1
    first = {profile: dict(values) for profile, values in training['predicted'].items()}
    _, _, again, _ = prepare_controllers(setup, str(tmp_path / 'b'), say=lambda line: None, cache=cache)
    assert len(fits) == 1
    monkeypatch.setattr(prediction, 'line_corrected_plant', fit)
    fresh, model = predict(setup, data, specs)
    assert model == training['prediction_model'] == 'channels'
    # A fresh fit is the shared one to round-off only: inside train() BLAS is pinned to one thread,
    # and BLAS and numpy's SIMD sums may add in another order for other threads or allocations.
    assert_same_nrmse(training['predicted'], fresh, rtol=1e-12)
    # The cached training's report is the first one's dict, its prediction run again on the
    # cached plant: compare it with a copy taken before.
    assert_same_nrmse(again['predicted'], first, rtol=1e-12)


def assert_same_nrmse(got, want, rtol):
    """Two {profile: {controller: NRMSE or None}} tables agree: the same entries, the same
    divergences (None), and every NRMSE to ``rtol``."""
    assert {p: set(v) for p, v in got.items()} == {p: set(v) for p, v in want.items()}
    for profile, values in want.items():
        for name, value in values.items():
            where = f'{profile} / {name}'
            if value is None:
                assert got[profile][name] is None, where
            else:
                assert got[profile][name] is not None, where
                np.testing.assert_allclose(got[profile][name], value, rtol=rtol, err_msg=where)
