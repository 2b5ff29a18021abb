"""results/README.md: the combined table, its recorded settings, and variant runs beside this run."""
import json

from ifir_ros.experiment.summary import write_summary


def _result(name, pid, ifir, design='broadband'):
    return {'experiment': name, 'probe_design': design,
            'rows': [{'case': 'nominal', 'profile': 'step', 'nrmse': {'pid': pid, 'ifir': ifir},
                      'stable': {'pid': True, 'ifir': True},
                      'improvement_pct': 100.0 * (pid - ifir) / pid,
                      'paper': {'pid': 0.156, 'ifir': 0.092, 'improvement_pct': 41.0}}],
            'training_seconds': {'ifir': 0.5, 'pid': 0.01},
            'passivity': {'ifir': {'certified': True, 'bound': 1e-3}}}


def test_summary_records_its_settings_and_shows_variant_runs_beside_it(tmp_path):
    variant = tmp_path / 'variants' / 'ideal_plant'
    write_summary([_result('joint_nominal', 0.034, 0.041)], str(variant), 10.0,
                  overrides=['bridge.plant=ideal'])
    (variant / 'joint_nominal').mkdir()
    (variant / 'joint_nominal' / 'results.json').write_text(
        json.dumps(_result('joint_nominal', 0.034, 0.041)))
    assert json.loads((variant / 'summary.json').read_text())['overrides'] == ['bridge.plant=ideal']

    path = write_summary([_result('joint_nominal', 0.080, 0.060)], str(tmp_path), 20.0)
    text = open(path).read()
    assert '## The same experiments with other settings' in text
    assert '- `ideal_plant`: `--set bridge.plant=ideal`' in text
    row = next(line for line in text.splitlines() if line.startswith('| joint_nominal | nominal | step | 0.080 / 0.060'))
    cells = [c.strip() for c in row.strip('|').split('|')]
    assert cells[3] == '0.080 / 0.060 (25.0 %)'
    assert cells[4] == '0.034 / 0.041 (-20.6 %)'
    assert cells[5] == '0.156 / 0.092 (41.0 %)'


def _headline_cells(text, name):
    row = next(line for line in text.splitlines() if line.startswith(f'| [{name}]'))
    return [c.strip() for c in row.strip('|').split('|')]


def test_summary_without_variants_has_no_variant_table(tmp_path):
    text = open(write_summary([_result('joint_nominal', 0.08, 0.06)], str(tmp_path), 1.0)).read()
    assert 'other settings' not in text
    cells = _headline_cells(text, 'joint_nominal')
    assert cells[3:8] == ['0.080', 'broadband', '—', '0.060', '—']
    assert cells[9] == '25.0'
    assert "sign on 1 of its 1 entries" in text


def _probe_variant(tmp_path, results):
    variant = tmp_path / 'variants' / 'paper_probe'
    write_summary(results, str(variant), 1.0, overrides=['probe.design=paper'])
    for res in results:
        (variant / res['experiment']).mkdir()
        (variant / res['experiment'] / 'results.json').write_text(json.dumps(res))


def test_the_headline_gives_the_pid_its_best_probe_design_per_row_and_the_ifir_its_own(tmp_path):
    """Row by row the PID's figure is the lower of the two designs' (the design named, the other
    beside it), the iFIR's is its own design's (the other beside), and the improvement and the sign
    count are against that PID."""
    _probe_variant(tmp_path, [_result('joint_nominal', 0.050, 0.030, 'paper'),
                              _result('joint_retrained', 0.090, 0.010, 'paper')])
    text = open(write_summary([_result('joint_nominal', 0.080, 0.060),
                               _result('joint_retrained', 0.070, 0.065)], str(tmp_path), 1.0)).read()
    nominal = _headline_cells(text, 'joint_nominal')
    assert nominal[3:8] == ['0.050', 'paper', '0.080 (broadband)', '0.060', '0.030 (paper)']
    assert nominal[9] == '-20.0'                        # 0.060 against the paper-probe PID's 0.050
    retrained = _headline_cells(text, 'joint_retrained')
    assert retrained[3:8] == ['0.070', 'broadband', '0.090 (paper)', '0.065', '0.010 (paper)']
    assert retrained[9] == '7.1'
    assert "sign on 1 of its 2 entries" in text        # the paper's +41 %: kept once, lost once
