"""ifir_calibrate's bookkeeping (no runs): scoring, the plant file it writes, and its ranges."""
import math

import numpy as np
import yaml

from ifir_ros.experiment import calibrate
from ifir_ros.formats.plant_file import load_plant_values
from ifir_ros.params.nodes import BRIDGE_SCHEMA, sim_kwargs


def test_worst_error_is_the_largest_relative_deviation():
    rows = [('a', 'step', 0.12, 0.156), ('b', 'step', 0.16, 0.146), ('c', 'step', 0.093, 0.093)]
    assert math.isclose(calibrate.worst_error(rows), 1 - 0.12 / 0.156)
    assert calibrate.worst_error(rows + [('d', 'step', None, 0.1)]) == math.inf


def test_plant_file_round_trips_into_the_simulator(tmp_path):
    point = {'strip_width': 0.08, 'strip_thickness': 0.002}
    joint = [('joint_nominal', 'step', 0.15, 0.156)]
    doc = calibrate.plant_document(point, joint, [], [(point, joint, 0.04)])
    path = tmp_path / 'plant.yaml'
    path.write_text(yaml.safe_dump(doc))
    values = load_plant_values(str(path))
    assert values['strip_width'] == 0.08 and values['friction'] == 'gaz'
    kwargs = sim_kwargs(BRIDGE_SCHEMA.validate({'plant': 'calibrated', 'plant_file': str(path)}))
    assert kwargs['strip'].width == 0.08 and kwargs['strip'].thickness == 0.002
    assert kwargs['pipeline'].delay_ticks == calibrate.FIXED['delay_ticks'][0]
    fit = doc['plant']['fit']['joint'][0]
    assert math.isclose(fit['deviation'], round(0.15 / 0.156 - 1, 4))
    assert '| strip_width | 0.08 |' in calibrate.report_text(doc, 1.0)


def test_every_value_lies_in_its_documented_range():
    table = calibrate.FIXED
    for key, (value, bounds, source) in table.items():
        assert source
        if isinstance(value, str):
            assert value in bounds, key
        else:
            nonzero = [v for v in np.ravel(value) if v] or [0.0]
            assert all(bounds[0] <= v <= bounds[1] for v in nonzero), key
    for key, (grid, bounds, source) in calibrate.SEARCH.items():
        assert source and all(bounds[0] <= v <= bounds[1] for v in grid), key
        # The grid reaches both ends, so a fit at its edge is one at the edge of the range.
        assert (min(grid), max(grid)) == tuple(bounds), key


def test_a_candidate_runs_the_papers_protocol_with_the_pid_alone(monkeypatch, tmp_path):
    """Whatever the experiments' default probe, a candidate is probed as the paper probes (its PID
    figures come from that protocol), on the candidate's custom plant, with only the PID evaluated."""
    from ifir_ros.experiment import results, run, setup_config
    seen = {}

    def fake_run(setup, out_dir, say, cache):
        seen['setup'] = setup
        return 'outcome'
    monkeypatch.setattr(run, 'run_experiment', fake_run)
    monkeypatch.setattr(results, 'summary_rows', lambda outcome: [
        {'profile': 'step', 'nrmse': {'pid': 0.1}, 'paper': {'pid': 0.156}}])
    point = {'strip_width': 0.3, 'strip_thickness': 0.004}
    rows = calibrate.pid_rows('joint_nominal', calibrate.candidate_values(point), {}, str(tmp_path),
                              lambda line: None)
    assert rows == [('joint_nominal', 'step', 0.1, 0.156)]
    setup = seen['setup']
    assert setup.probe['design'] == 'paper'
    assert setup_config.load_setup('joint_nominal').probe['design'] != 'paper'   # the default differs
    assert setup.bridge['plant'] == 'custom' and setup.bridge['strip_thickness'] == 0.004
    assert setup.exp['controllers'] == ['pid'] and setup.trainer['baselines'] == ['pid']
