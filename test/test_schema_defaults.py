"""A node's parameter defaults and its runtime object's defaults are one set of values."""
from dataclasses import fields

import numpy as np
import pytest

from ifir_ros.experiment.config import EXPERIMENT_SCHEMA
from ifir_ros.params.nodes import (BRIDGE_SCHEMA, CONTROLLER_SCHEMA, PROBE_SCHEMA, TRAINER_SCHEMA,
                                        controller_config, probe_config)
from ifir_ros.runtime.controller_config import ControllerConfig
from ifir_ros.runtime.probe import ProbeConfig


def assert_same_config(a, b):
    for f in fields(a):
        if f.compare:
            assert np.array_equal(getattr(a, f.name), getattr(b, f.name)), f.name


@pytest.mark.parametrize('schema, build, config', [
    (CONTROLLER_SCHEMA, controller_config, ControllerConfig),
    (PROBE_SCHEMA, probe_config, ProbeConfig),
], ids=['controller', 'probe'])
def test_node_defaults_build_the_runtime_defaults(schema, build, config):
    assert_same_config(build(schema.defaults()), config())
    for space in ('joint', 'cartesian'):
        assert_same_config(build(schema.defaults() | {'space': space}), config(space=space))


# One value per parameter that sets a field, each different from its default.
CONTROLLER_VALUES = {
    'mode': 'pid', 'rate_hz': 500.0, 'space': 'cartesian', 'joints': ['fr3_joint4', 'fr3_joint6'],
    'allow_non_passive': True, 'reference_timeout': 0.25, 'state_timeout': 0.02,
    'posture_kp': [7.0] * 7, 'posture_kd': [6.0] * 7, 'orientation_kp': [5.0] * 3,
    'orientation_kd': [4.0] * 3, 'nullspace_kp': [3.0] * 7, 'nullspace_kd': [2.5] * 7,
    'cartesian_speed_max': 0.5, 'energy_bound': 9.0, 'stall_timeout': 0.2, 'resume_ramp': 0.1,
    'reference_limit': [1.0] * 7, 'reference_rate_limit': False, 'reference_accel_limit': [5.0] * 7,
    'cartesian_accel_limit': 4.0}
PROBE_VALUES = {
    'space': 'cartesian', 'joints': ['fr3_joint2'], 'duration': 12.0, 'n_sines': 4, 'w_min': 2.0,
    'w_max': 8.0, 'amplitude': 0.02, 'limit_margin': 0.2, 'velocity_fraction': 0.5, 'radius': 0.04,
    'kp': [7.0] * 7, 'kd': [6.0] * 7, 'cartesian_kp': [900.0] * 3, 'cartesian_kd': [70.0] * 3,
    'settle_time': 0.5, 'design': 'paper', 'broadband_lines': 12, 'broadband_w_min': 2.0,
    'broadband_w_max': 60.0}


@pytest.mark.parametrize('schema, build, config, values', [
    (CONTROLLER_SCHEMA, controller_config, ControllerConfig, CONTROLLER_VALUES),
    (PROBE_SCHEMA, probe_config, ProbeConfig, PROBE_VALUES),
], ids=['controller', 'probe'])
def test_every_parameter_named_like_a_field_sets_that_field(schema, build, config, values):
    assert set(values) == {f.name for f in fields(config)} & set(schema.names())
    built = build(schema.defaults() | values)
    for name, value in values.items():
        assert value != schema.get(name).default, name
        assert np.array_equal(getattr(built, name), value), name


def test_defaults_are_the_papers_setup():
    controller, probe = controller_config(CONTROLLER_SCHEMA.defaults()), probe_config(PROBE_SCHEMA.defaults())
    assert controller.rate_hz == 200.0 and controller.ts == TRAINER_SCHEMA.get('ts').default
    assert (probe.n_sines, probe.w_min, probe.w_max, probe.duration) == (10, 1.0, 10.0, 180.0)
    assert probe.design == 'broadband'
    assert probe_config(PROBE_SCHEMA.defaults() | {'space': 'cartesian'}).duration == 60.0
    assert '180 joint, 60 Cartesian' in PROBE_SCHEMA.get('duration').description


@pytest.mark.parametrize('phase', ['train', 'eval'])
def test_experiment_setups_read_like_the_bridge(phase):
    for name in ('payload', 'strip_length', 'pose'):
        mine, bridge = EXPERIMENT_SCHEMA.get(f'{phase}.{name}'), BRIDGE_SCHEMA.get(name)
        assert (mine.type, mine.default, mine.min, mine.max, mine.choices) == \
            (bridge.type, bridge.default, bridge.min, bridge.max, bridge.choices)
    assert EXPERIMENT_SCHEMA.get('space').choices == CONTROLLER_SCHEMA.get('space').choices
