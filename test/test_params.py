"""Parameter schemas: typed, ranged, unknown names refused, ROS YAML layout understood."""
import pytest
import yaml

from ifir_ros.core.errors import InputError
from ifir_ros.params.schema import node_section
from ifir_ros.params.nodes import load_trainer_config, trainer_config


def test_defaults_and_nested_and_dotted_forms_agree():
    nested = trainer_config({'order': 50, 'reference_model': {'kind': 'second_order', 'wn': 10.0, 'zeta': 0.3}})
    dotted = trainer_config({'order': 50, 'reference_model.kind': 'second_order',
                             'reference_model.wn': 10.0, 'reference_model.zeta': 0.3})
    assert nested.values == dotted.values
    assert nested.training.reference_model.as_params() == {'kind': 'second_order', 'wn': 10.0, 'zeta': 0.3}
    assert nested['ts'] == 0.005 and nested.training.pid_ts == 0.005


@pytest.mark.parametrize('values, field', [
    ({'order': 0}, 'order'),
    ({'order': 2.5}, 'order'),
    ({'order': True}, 'order'),
    ({'ts': 0.0}, 'ts'),
    ({'ts': -1.0}, 'ts'),
    ({'ts': 'fast'}, 'ts'),
    ({'passivity': {'rho': 1.0}}, 'passivity.rho'),
    ({'passivity': {'rho': 0.0}}, 'passivity.rho'),
    ({'passivity': {'eps': -1e-3}}, 'passivity.eps'),
    ({'passivity': {'grid_M': 1}}, 'passivity.grid_M'),
    ({'passivity': {'rho0': 0.5}}, 'passivity.rho0'),
    ({'reference_model': {'kind': 'third_order'}}, 'reference_model.kind'),
    ({'reference_model': {'tau': float('nan')}}, 'reference_model.tau'),
    ({'baselines': ['lqr']}, 'baselines'),
    ({'solver': 'cplex'}, 'solver'),
    ({'ordr': 10}, 'ordr'),
], ids=lambda v: str(v))
def test_bad_values_name_the_parameter(values, field):
    with pytest.raises(InputError) as info:
        trainer_config(values)
    assert info.value.field == field
    assert str(info.value).startswith(field + ':')


def test_ros_builtins_are_ignored():
    assert trainer_config({'use_sim_time': True, 'order': 5})['order'] == 5


def test_node_section_merges_wildcard_then_node(tmp_path):
    doc = {'/**': {'ros__parameters': {'ts': 0.01, 'order': 7}},
           '/ns/trainer': {'ros__parameters': {'order': 9}},
           'controller': {'ros__parameters': {'rate_hz': 200.0}}}
    assert node_section(doc, 'trainer') == {'ts': 0.01, 'order': 9}
    path = tmp_path / 'exp.yaml'
    path.write_text(yaml.safe_dump(doc))
    cfg = load_trainer_config(path)
    assert cfg['order'] == 9 and cfg['ts'] == 0.01


def test_missing_ros_parameters_and_bad_yaml(tmp_path):
    with pytest.raises(InputError, match='ros__parameters'):
        node_section({'trainer': {'order': 3}}, 'trainer')
    bad = tmp_path / 'bad.yaml'
    bad.write_text('trainer: [unclosed')
    with pytest.raises(InputError) as info:
        load_trainer_config(bad)
    assert info.value.field == 'config'
