"""Every shipped parameter file is valid for ROS (rcl's parser) and for every node's schema."""
import glob
import os

import pytest

from ifir_ros.params.schema import load_parameter_file, node_section, ROS_BUILTIN
from ifir_ros.params.nodes import (BRIDGE_SCHEMA, CONTROLLER_SCHEMA, PROBE_SCHEMA, controller_config,
                                        probe_config, sim_kwargs, trainer_config)

CONFIGS = sorted(glob.glob(os.path.join(os.path.dirname(__file__), '..', 'config', '*.yaml')))
# Each node's schema and the runtime object its parameters build (a range the schema accepts must
# not be refused by the runtime object).
SCHEMAS = {'bridge': (BRIDGE_SCHEMA, sim_kwargs), 'controller': (CONTROLLER_SCHEMA, controller_config),
           'probe': (PROBE_SCHEMA, probe_config)}


def test_there_is_one_config_per_experiment_of_the_paper():
    names = {os.path.splitext(os.path.basename(p))[0] for p in CONFIGS}
    assert {'joint_nominal', 'joint_dynamics_change', 'joint_retrained', 'joint_second_order',
            'cartesian_siso_mr1', 'cartesian_mimo_mr1', 'cartesian_mimo_mr2', 'cartesian_mimo_offset'} <= names


@pytest.mark.parametrize('path', CONFIGS, ids=os.path.basename)
def test_config_validates_through_every_schema(path):
    doc = load_parameter_file(path)
    for node, (schema, build) in SCHEMAS.items():
        if node in doc:
            build(schema.validate(node_section(doc, node), allow_unknown=ROS_BUILTIN))
    if 'trainer' in doc:
        trainer_config(node_section(doc, 'trainer'))
    if 'experiment' in doc:
        from ifir_ros.experiment.setup_config import load_setup
        load_setup(path)


@pytest.mark.parametrize('path', CONFIGS, ids=os.path.basename)
def test_config_is_a_valid_ros_params_file(path):
    """rcl parses the whole file (every section), so an experiment section must stay ROS-typed."""
    rclpy = pytest.importorskip('rclpy')
    from rclpy.context import Context
    ctx = Context()
    rclpy.init(args=['--ros-args', '--params-file', path], context=ctx)
    try:
        node = rclpy.create_node('trainer', context=ctx, automatically_declare_parameters_from_overrides=True)
        assert node.has_parameter('order') or 'trainer' not in load_parameter_file(path)
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
