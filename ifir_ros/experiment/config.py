"""The ``experiment:`` section of an experiment YAML and where experiment files are found.

An experiment file is a ROS 2 parameter file with one section per node (bridge, probe, trainer,
controller) plus ``experiment:``, read only by ``ifir_experiment``: which setup is probed, which is
evaluated, which profiles, and the paper's numbers for the side-by-side table. Values stay scalars or
flat arrays so that the whole file remains a valid ``--params-file`` for the nodes.

The probed and evaluated setups (``train.*``, ``eval.*``) take type, default and range from the
bridge's parameter of the same meaning, and ``space`` from the controller's.
"""
from dataclasses import replace
import glob
import os

import yaml

from ifir_ros.core.errors import InputError
from ifir_ros.formats.share import config_dirs
from ifir_ros.params.schema import Param, Schema, check_sections, load_parameter_file, node_section
from ifir_ros.params.nodes import BASELINES, BRIDGE_SCHEMA, CONTROLLER_SCHEMA, FILE_SECTIONS

PROFILES = ('step', 'bode', 'random', 'trapezoid', 'sine')
CONTROLLERS = ('ifir',) + BASELINES   # the passive iFIR and the trainer's baselines


def _like(schema, name, new_name, description):
    """``schema``'s parameter ``name`` (type, default, range) under ``new_name`` with ``description``."""
    return replace(schema.get(name), name=new_name, description=description)


EXPERIMENT_SCHEMA = Schema('experiment', (
    Param('name', 'string', '', 'experiment name (defaults to the file name)'),
    Param('title', 'string', '', 'one-line description used in the report'),
    Param('case', 'string', 'nominal', 'row label in results.json'),
    _like(CONTROLLER_SCHEMA, 'space', 'space', 'joint or cartesian'),
    Param('seed', 'int', 0, 'seed of the simulator noise and random profiles', min=0),
    Param('controllers', 'string[]', ['pid', 'ifir'], 'controllers evaluated', choices=CONTROLLERS),
    Param('siso_per_axis', 'bool', False, 'train one SISO iFIR/PID per axis (diagonal MIMO)'),
    _like(BRIDGE_SCHEMA, 'payload', 'train.payload', 'payload while probing'),
    _like(BRIDGE_SCHEMA, 'strip_length', 'train.strip_length', 'strip length while probing [m]'),
    _like(BRIDGE_SCHEMA, 'pose', 'train.pose', 'named pose while probing'),
    _like(BRIDGE_SCHEMA, 'payload', 'eval.payload', 'payload during evaluation'),
    _like(BRIDGE_SCHEMA, 'strip_length', 'eval.strip_length', 'strip length during evaluation [m]'),
    _like(BRIDGE_SCHEMA, 'pose', 'eval.pose', 'named pose during evaluation'),
    Param('profiles', 'string[]', ['step', 'bode'], 'evaluation profiles', choices=PROFILES),
    Param('step.amplitude', 'double', 1.0, 'step height [rad/s or m/s]'),
    Param('step.t0', 'double', 0.2, 'step time [s]', min=0.0),
    Param('step.duration', 'double', 2.5, 'evaluation length [s]', min=0.1),
    Param('random.amplitude', 'double', 0.1, 'peak of the sum of cosines', min=0.0, min_exclusive=True),
    Param('random.w_min', 'double', 2.0, 'lowest frequency [rad/s]', min=0.0, min_exclusive=True),
    Param('random.w_max', 'double', 20.0, 'highest frequency [rad/s]', min=0.0, min_exclusive=True),
    Param('random.n', 'int', 10, 'number of cosines', min=1),
    Param('random.duration', 'double', 6.0, 'evaluation length [s]', min=0.1),
    Param('trapezoid.v_max', 'double', 0.1, 'plateau speed', min=0.0, min_exclusive=True),
    Param('trapezoid.t_ramp', 'double', 0.3, 'ramp time [s]', min=0.0, min_exclusive=True),
    Param('trapezoid.t_flat', 'double', 0.6, 'plateau time [s]', min=0.0),
    Param('trapezoid.duration', 'double', 4.0, 'evaluation length [s]', min=0.1),
    Param('direction', 'double[]', [1.0, 1.0, 1.0], 'Cartesian profiles: velocity direction (normalised)'),
    Param('bode.frequencies', 'double[]', [1.0, 2.0, 5.0, 10.0, 20.0, 40.0], 'test frequencies [rad/s]'),
    Param('bode.amplitude', 'double', 1.0, 'sinusoid amplitude', min=0.0, min_exclusive=True),
    Param('bode.periods', 'int', 3, 'periods analysed by DFT per frequency', min=1),
    Param('bode.settle', 'double', 1.0, 'settling time discarded before the DFT [s]', min=0.0),
    Param('stability.max_speed', 'double', 0.0, 'a response faster than this counts as unstable '
          '(0: only the velocity-limit abort)', min=0.0),
    Param('paper.profiles', 'string[]', [], 'profiles with paper numbers, aligned with the lists below'),
    Param('paper.pid', 'double[]', [], "the paper's PID NRMSE per paper.profiles"),
    Param('paper.ifir', 'double[]', [], "the paper's iFIR NRMSE per paper.profiles"),
    Param('paper.improvement_pct', 'double[]', [], "the paper's improvement per paper.profiles"),
    Param('paper.ifir_unconstrained', 'string', '', "the paper's word on the unconstrained iFIR"),
    Param('notes', 'string[]', [], 'choices made in the simulated setup, recorded for the report'),
))


def experiment_names():
    """Names of the experiments shipped in config/ (files with an ``experiment:`` section)."""
    names = set()
    for d in config_dirs():
        for path in glob.glob(os.path.join(d, '*.yaml')):
            with open(path) as f:
                if 'experiment' in (yaml.safe_load(f) or {}):
                    names.add(os.path.splitext(os.path.basename(path))[0])
    return sorted(names)


def find_experiment(name_or_path):
    """Path of an experiment YAML given its name (``joint_nominal``) or a path."""
    if os.path.isfile(name_or_path):
        return os.path.abspath(name_or_path)
    for d in config_dirs():
        path = os.path.join(d, name_or_path + '.yaml')
        if os.path.isfile(path):
            return path
    raise InputError('experiment', f'no experiment {name_or_path!r}; known: {", ".join(experiment_names())}')


def load_document(path):
    """The whole experiment YAML as a dict (one-line InputError on a bad file, or on a section
    other than the nodes', ``experiment`` and ``/**``: `FILE_SECTIONS`)."""
    document = load_parameter_file(path)
    check_sections(document, FILE_SECTIONS)
    return document


def experiment_config(document, path):
    """Validated ``experiment:`` values of a parameter document."""
    values = EXPERIMENT_SCHEMA.validate(node_section(document, 'experiment'))
    if not values['name']:
        values['name'] = os.path.splitext(os.path.basename(path))[0]
    n = len(values['paper.profiles'])
    for key in ('paper.pid', 'paper.ifir', 'paper.improvement_pct'):
        if values[key] and len(values[key]) != n:
            raise InputError(key, f'has {len(values[key])} entries, paper.profiles has {n}')
    return values
