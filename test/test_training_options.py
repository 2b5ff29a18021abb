"""The trainer's options at the boundary: every training parameter reaches its typed field, the
schema's defaults are the options', the eps-candidate limits are one constant, and ifir_train checks
its inputs once."""
from dataclasses import fields, is_dataclass

import numpy as np
import pytest
import yaml

from ifir_ros import train_cli
from ifir_ros.core.errors import InputError
from ifir_ros.core.training import pipeline
from ifir_ros.core.training.options import (MAX_EPS_CANDIDATES, MIN_EPS_CANDIDATES, PassivityOptions,
                                            TrainingOptions)
from ifir_ros.formats.probe_file import save_probe_data
from ifir_ros.params.nodes import TRAINER_SCHEMA, trainer_config, training_options

from test_training import plant_data

NODE_ONLY = ('data', 'out_dir', 'train_on_probe_done')     # the trainer node's, not the training's

# A value other than the default for every training parameter, each within its range.
CHANGED = {
    'ts': 0.01, 'order': 30, 'ridge': 1e-3, 'solver': 'osqp', 'baselines': ['ifir_unconstrained'],
    'reference_model.kind': 'tf', 'reference_model.tau': 0.2, 'reference_model.wn': 7.0,
    'reference_model.zeta': 0.4, 'reference_model.num': [2.0], 'reference_model.den': [0.1, 1.0],
    'passivity.enforce': False, 'passivity.eps': 0.3, 'passivity.eps_rule': 'pid',
    'passivity.eps_fraction': 0.25, 'passivity.eps_shape': 'isotropic', 'passivity.eps_fractions': [1.0, 3.0],
    'passivity.grid_M': 500, 'passivity.rho0': 50.0, 'passivity.rho': 0.9, 'passivity.certificate_grid': 4096,
    'passivity.max_rounds': 7, 'passivity.method': 'ipm', 'passivity.lift_gap': 0.2,
    'vrft.inverse': 'fast_poles', 'vrft.fast_pole_tau': 0.002, 'vrft.prefilter': 'campi', 'vrft.iv': 'period',
    'vrft.resample': 'fir', 'vrft.regularization': 'tc', 'vrft.max_condition': 1e9,
    'vrft.hf_gain_rule': 'pid', 'vrft.hf_gain_weight': 0.5, 'vrft.hf_band_start': 3.0,
    'passivity.eps_selection_profile': 'step',
    'pid.ts': 0.002, 'pid.fit_ts': 0.004, 'pid.derivative_filter_tau': 0.01, 'pid.passive': False,
}


def _option(options, name):
    """The options' value of the dotted parameter ``name`` (``passivity.eps`` -> options.passivity.eps)."""
    value = options
    for part in name.split('.'):
        value = getattr(value, part)
    return value


def _option_names(options_type, prefix=''):
    """Dotted names of every scalar field of ``options_type`` and of its groups."""
    names = []
    for f in fields(options_type):
        if is_dataclass(f.default_factory):
            names += _option_names(f.default_factory, f'{prefix}{f.name}.')
        else:
            names.append(prefix + f.name)
    return names


def test_every_training_parameter_is_one_field_of_the_options_and_reaches_it():
    training = [name for name in TRAINER_SCHEMA.names() if name not in NODE_ONLY]
    assert sorted(training) == sorted(_option_names(TrainingOptions))
    assert sorted(CHANGED) == sorted(training)
    options = training_options(CHANGED)
    for name, value in CHANGED.items():
        got = _option(options, name)
        assert got != _option(TrainingOptions(), name), name
        assert got == (tuple(value) if isinstance(value, list) else value), name


def test_the_schema_defaults_are_the_options_defaults_and_unset_periods_are_none():
    assert training_options({}) == TrainingOptions()
    for name in ('pid.ts', 'pid.fit_ts', 'vrft.fast_pole_tau'):
        assert TRAINER_SCHEMA.get(name).default == 0.0 and _option(TrainingOptions(), name) is None
    options = training_options({'ts': 0.004, 'pid': {'ts': 0.0, 'fit_ts': 0.0}})
    assert options.pid_ts == 0.004 and options.pid_fit_ts == 0.004
    options = training_options({'ts': 0.004, 'pid': {'ts': 0.001}})
    assert options.pid_ts == 0.001 and options.pid_fit_ts == 0.001


def test_the_nested_and_the_flat_section_give_the_same_options_and_bad_values_are_named():
    nested = training_options({'passivity': {'eps': 0.2, 'eps_fractions': [0.5]}, 'vrft': {'iv': 'period'}})
    flat = training_options({'passivity.eps': 0.2, 'passivity.eps_fractions': [0.5], 'vrft.iv': 'period'})
    assert nested == flat and nested == trainer_config({'passivity.eps': 0.2, 'passivity.eps_fractions': [0.5],
                                                        'vrft.iv': 'period'}).training
    with pytest.raises(InputError) as info:
        training_options({'passivity': {'rho': 1.0}})
    assert info.value.field == 'passivity.rho'


def test_the_eps_candidate_limits_are_one_constant_for_the_schema_text_and_the_check():
    text = TRAINER_SCHEMA.get('passivity.eps_fractions').description
    assert f'({MIN_EPS_CANDIDATES} to {MAX_EPS_CANDIDATES};' in text
    most = PassivityOptions(eps_fractions=(1.0,) * MAX_EPS_CANDIDATES)
    assert most.candidate_fractions() == [1.0] * MAX_EPS_CANDIDATES
    for count in (MIN_EPS_CANDIDATES - 1, MAX_EPS_CANDIDATES + 1):
        with pytest.raises(InputError) as info:
            PassivityOptions(eps_fractions=(1.0,) * count).candidate_fractions()
        assert info.value.field == 'passivity.eps_fractions'
        assert f'needs {MIN_EPS_CANDIDATES} to {MAX_EPS_CANDIDATES} fractions, got {count}' in str(info.value)


def test_the_synthesis_options_carry_the_passivity_choices_with_the_runs_margin_and_ridge():
    options = training_options(CHANGED)
    synthesis = options.synthesis_options(True, 0.7, 2e-6)
    p = options.passivity
    assert (synthesis.enforce_passivity, synthesis.eps, synthesis.ridge) == (True, 0.7, 2e-6)
    assert (synthesis.grid_M, synthesis.rho0, synthesis.rho, synthesis.max_rounds) == (
        p.grid_M, p.rho0, p.rho, p.max_rounds)
    assert (synthesis.method, synthesis.certificate_grid, synthesis.lift_gap, synthesis.solver) == (
        p.method, p.certificate_grid, p.lift_gap, options.solver)


def _counting(monkeypatch, module):
    calls = []
    real = module.check_training_inputs

    def counted(data, options):
        calls.append(options)
        return real(data, options)
    monkeypatch.setattr(module, 'check_training_inputs', counted)
    return calls


def test_ifir_train_checks_its_inputs_once_and_train_checks_them_once(tmp_path, monkeypatch):
    data = tmp_path / 'probe.npz'
    save_probe_data(data, plant_data(seconds=6.0))
    config = tmp_path / 'exp.yaml'
    config.write_text(yaml.safe_dump({'trainer': {'ros__parameters': {'order': 10, 'baselines': []}}}))
    in_cli, in_pipeline = _counting(monkeypatch, train_cli), _counting(monkeypatch, pipeline)
    code = train_cli.main(['--data', str(data), '--config', str(config), '--out', str(tmp_path / 'out'),
                           '--quiet'])
    assert code == 0 and len(in_cli) == 1 and in_pipeline == []
    result = pipeline.train(plant_data(seconds=6.0), in_cli[0])
    assert len(in_pipeline) == 1 and result.specs['ifir'].passivity['certified']
    assert np.asarray(result.specs['ifir'].H).shape == (10, 1, 1)
