"""Parameter schemas of the four nodes and their mapping to the runtime objects.

One `Schema` per node, in the order the graph starts them:

========== ==================== ===================================================
node       schema               runtime object it builds
========== ==================== ===================================================
bridge     `BRIDGE_SCHEMA`      keyword arguments of ``Fr3Sim`` (`sim_kwargs`)
controller `CONTROLLER_SCHEMA`  `ControllerConfig` (`controller_config`)
probe      `PROBE_SCHEMA`       `ProbeConfig` (`probe_config`)
trainer    `TRAINER_SCHEMA`     `TrainerConfig` (`trainer_config`, `load_trainer_config`),
                                its `TrainingOptions` (`training_options`)
========== ==================== ===================================================

The nodes declare these parameters (type, range, description) and the embedded runner reads the
same sections of an experiment YAML through them, so a file means the same thing in both.

A controller, probe or trainer parameter that sets a field of the runtime config (the trainer's:
of its `TrainingOptions`, `_trainer_param`) takes that field's default (`_field_param`): the
dataclass is the one place the default is written, and the node declares it with the type, range
and description given here. A field whose default is None ("not set") is declared as 0, which the
mapping reads back as None.
"""
from dataclasses import MISSING, dataclass, fields, replace
import os

from ifir_ros.core.errors import InputError
from ifir_ros.core.robot.kinematics import DQ_MAX
from ifir_ros.core.training.options import (EPS_SELECTION_PROFILES, MAX_EPS_CANDIDATES, MIN_EPS_CANDIDATES,
                                            TrainingOptions)
from ifir_ros.core.vrft.reference_model import FAST_POLE_FACTOR, MIN_POLE
from ifir_ros.params.schema import (Param, Schema, ROS_BUILTIN, check_sections, load_parameter_file,
                                      node_section)
from ifir_ros.runtime.controller_config import ControllerConfig
from ifir_ros.core.signals.excitation import DESIGNS
from ifir_ros.runtime.probe import DEFAULT_DURATION, ProbeConfig
from ifir_ros.formats.plant_file import PLANT_FILE, load_plant_values
from ifir_ros.formats.plant_file import value_field as plant_value_field
from sim_bridge.params import (FRICTION_MODELS, AbortParams, JointParams, LoadParams, NoiseParams,
                               PipelineParams)
from sim_bridge.strip import MOUNTS, StripParams

NOT_SET = 0.0   # the declared value of a config field left unset (ROS parameters have no None)


def _field_default(config, name):
    """Default of the dataclass field ``name`` of ``config`` (KeyError for a name it lacks)."""
    for f in fields(config):
        if f.name == name and f.default is not MISSING:
            return f.default
    raise KeyError(f'{config.__name__} has no field {name!r} with a default')


def _field_param(config, name, type, description, **limits):
    """A `Param` for the field ``name`` of ``config``, with the field's default as its default.

    Parameters
    ----------
    config : dataclass type
        `ControllerConfig` or `ProbeConfig`.
    name, type, description : str
        As `Param`; ``name`` is the field's name.
    **limits
        ``min``, ``max``, ``choices``, ... as `Param`.

    Returns
    -------
    Param
        Tuples are declared as lists (ROS arrays) and None as `NOT_SET`.
    """
    default = _field_default(config, name)
    default = NOT_SET if default is None else list(default) if isinstance(default, tuple) else default
    return Param(name, type, default, description, **limits)


def _config_from(config, schema, values, prefix='', **extra):
    """``config(...)`` from the validated ``values`` of ``schema``: every parameter named
    ``prefix`` + a field's name.

    A field whose default is None receives None for the value `NOT_SET`; ``extra`` sets fields
    that are no parameter of the node.
    """
    kwargs = dict(extra)
    names = schema.names()
    for f in fields(config):
        if prefix + f.name in names:
            value = values[prefix + f.name]
            kwargs[f.name] = None if f.default is None and value == NOT_SET else value
    return config(**kwargs)


_VEC7 = 'double[]'
# The simulator's defaults, read from its plain-data modules (no MuJoCo import).
_STRIP, _LOAD, _PIPELINE = StripParams(), LoadParams(), PipelineParams()
_NOISE, _ABORTS, _JOINTS = NoiseParams(), AbortParams(), JointParams()
PLANTS = ('ideal', 'calibrated', 'custom')

BRIDGE_SCHEMA = Schema('bridge', (
    Param('time_mode', 'string', 'realtime', 'realtime: paced to the wall clock; lockstep: advance a '
          'control period only when its command has arrived', choices=('realtime', 'lockstep')),
    Param('lockstep_period_ticks', 'int', 5, 'lockstep: 1 ms ticks per command (5 for 200 Hz)', min=1,
          max=1000),
    Param('payload', 'string', 'strip', 'payload at the flange', choices=('none', 'strip', 'rigid')),
    Param('pose', 'string', 'joint_space', 'named pose at start and on ~/reset'),
    Param('seed', 'int', 0, 'seed of the measurement noise', min=0),
    Param('command_timeout', 'double', 0.020, 'realtime: abort with communication loss after this long '
          'without a command [s] (libfranka: 20 lost ticks)', min=0.001, max=1.0),
    Param('strip_length', 'double', _STRIP.length, 'strip length [m]', min=0.05, max=3.0),
    Param('strip_width', 'double', _STRIP.width, 'strip width [m] (vertical)', min=0.001, max=0.5),
    Param('strip_thickness', 'double', _STRIP.thickness, 'strip thickness [m] (bending direction)',
          min=1e-4, max=0.05),
    Param('strip_youngs_modulus', 'double', _STRIP.youngs_modulus, "strip Young's modulus [Pa] (beech)",
          min=1e6),
    Param('strip_density', 'double', _STRIP.density, 'strip density [kg/m^3]', min=1.0),
    Param('strip_damping_ratio', 'double', _STRIP.damping_ratio, 'first-mode damping ratio of the strip',
          min=0.0, max=1.0),
    Param('strip_segments', 'int', _STRIP.segments, 'hinge-chain segments', min=2, max=60),
    Param('strip_mount', 'string', _STRIP.mount, 'strip clamped at one end or at its middle',
          choices=MOUNTS),
    Param('load_mass', 'double', _LOAD.mass, 'rigid load mass [kg]', min=0.0),
    Param('load_com', 'double[]', list(_LOAD.com), 'rigid load CoM in the flange frame [m]'),
    Param('declare_load', 'bool', _LOAD.declared, 'compensate the payload weight (a declared load)'),
    Param('lowpass', 'bool', _PIPELINE.lowpass, 'libfranka first-order command low-pass'),
    Param('cutoff_hz', 'double', _PIPELINE.cutoff_hz, 'low-pass cutoff [Hz]', min=1.0, max=1000.0),
    # The bridge stands in for libfranka's Robot::control, whose limit_rate defaults to true; the bare
    # simulator leaves the limiter off.
    Param('rate_limit', 'bool', True, 'libfranka torque rate limiter (1 Nm per tick; on by default in '
          'libfranka Robot::control, limit_rate=true)'),
    Param('abort_discontinuity', 'bool', _ABORTS.discontinuity, 'abort on a torque jump above the rate '
          'limit'),
    Param('q_noise_std', 'double', _NOISE.q_noise_std, 'joint position noise [rad]', min=0.0),
    Param('q_resolution', 'double', _NOISE.q_resolution, 'joint position quantisation [rad]', min=0.0),
    Param('dq_noise_std', 'double', _NOISE.dq_noise_std, 'joint velocity noise [rad/s]', min=0.0),
    Param('dq_from_position', 'bool', _NOISE.dq_from_position, 'dq as the backward difference of the '
          'measured q'),
    Param('plant', 'string', 'ideal', "ideal: the effects below off (joints rigid, Coulomb friction, no "
          "delay, ideal torque loop, unfiltered dq), whatever their parameters; calibrated: the values "
          "of plant_file for the effects and the strip's unknowns; custom: every value as set",
          choices=PLANTS),
    Param('plant_file', 'string', '', "calibrated plant values ('': the package's "
          "config/plant/calibrated.yaml)"),
    Param('delay_ticks', 'int', _PIPELINE.delay_ticks, 'extra 1 ms ticks before a command acts',
          min=0, max=100),
    Param('torque_bandwidth_hz', 'double', _PIPELINE.torque_bandwidth_hz, "bandwidth of the joints' "
          'first-order torque loop [Hz] (0: ideal)', min=0.0),
    Param('dq_filter_hz', 'double', _NOISE.dq_filter_hz, 'first-order low-pass on the reported dq [Hz] '
          '(0: unfiltered)', min=0.0),
    Param('friction', 'string', _JOINTS.friction, "coulomb on every joint, or gaz: Gaz et al. (2019) "
          "sigmoid on joint 7", choices=FRICTION_MODELS),
    Param('joint_stiffness', _VEC7, list(_JOINTS.stiffness), 'transmission stiffness per joint '
          '[Nm/rad] (0: rigid)'),
    Param('transmission_damping', _VEC7, list(_JOINTS.transmission_damping), 'transmission damping '
          'per joint [Nm s/rad]'),
    Param('publish_twist', 'bool', True, 'publish the flange linear velocity (TwistStamped)'),
    Param('realtime_priority', 'int', 0, 'realtime mode: SCHED_FIFO priority of the node process '
          '(0: normal scheduling; needs CAP_SYS_NICE)', min=0, max=99),
))


_SIM_KEYS = ('payload', 'strip_length', 'seed')
# What plant: ideal turns off (the strip's unknowns keep their parameters: today's strip).
_EFFECT_KEYS = ('delay_ticks', 'torque_bandwidth_hz', 'dq_filter_hz', 'friction', 'joint_stiffness',
                'transmission_damping')


# The plant file's per-joint lists, checked as the joints' parameters check them (their names there).
_JOINT_LISTS = {'joint_stiffness': 'stiffness', 'transmission_damping': 'transmission_damping'}


def plant_file_values(path=''):
    """The values of the plant file ``path`` (``''``: the shipped one), each checked as its bridge
    parameter; a bad one is named as written in the file (``plant_file values.joint_stiffness``).
    """
    calibrated = load_plant_values(path)
    checked = {}
    for key, value in calibrated.items():
        try:
            checked[key] = BRIDGE_SCHEMA.get(key).check(value)
            if key in _JOINT_LISTS:
                JointParams(**{_JOINT_LISTS[key]: checked[key]})
        except InputError as exc:
            raise InputError(plant_value_field(key), exc.message) from None
    return checked


def _refuse_set_plant_keys(values, calibrated):
    """Refuse a plant-file key the user set (a value other than its default) to another value.

    A set value that ``plant: calibrated`` replaced silently would run another plant than the one
    asked for; a value equal to the schema default is what "not set" means here, so it takes the
    file's value (the experiment files keep their 30 x 3 mm strip, the defaults, for plant: ideal).
    """
    defaults = BRIDGE_SCHEMA.defaults()
    source = values['plant_file'] or os.path.join('config', PLANT_FILE)
    for key, value in calibrated.items():
        if values[key] != defaults[key] and values[key] != value:
            raise InputError(key, f'set to {values[key]!r}, but plant: calibrated takes {value!r} from '
                                  f'{source}; use plant: custom to run the values as set (or leave '
                                  f'{key} unset)')


def plant_values(values):
    """Bridge parameters with the plant choice applied (``plant``: ideal / calibrated / custom).

    Raises
    ------
    InputError
        ``plant: calibrated``: a bad plant file (field ``plant_file`` or ``plant_file values.<key>``),
        or a parameter of the file set to another value (field: that parameter).
    """
    values = dict(values)
    if values['plant'] == 'ideal':
        values.update({k: BRIDGE_SCHEMA.defaults()[k] for k in _EFFECT_KEYS})
    elif values['plant'] == 'calibrated':
        calibrated = plant_file_values(values['plant_file'])
        _refuse_set_plant_keys(values, calibrated)
        values.update(calibrated)
    return values


def sim_kwargs(values, **overrides):
    """Keyword arguments of ``Fr3Sim`` from validated bridge parameters (plus overrides).

    The bridge's flat parameter names are the user interface; they are grouped here into the
    simulator's parameter objects, after the ``plant`` choice is applied.
    """
    values = plant_values(values)
    if len(values['load_com']) != 3:
        raise InputError('load_com', 'expected 3 values')
    kwargs = {k: values[k] for k in _SIM_KEYS}
    kwargs['strip'] = StripParams(
        width=values['strip_width'], thickness=values['strip_thickness'],
        youngs_modulus=values['strip_youngs_modulus'], density=values['strip_density'],
        damping_ratio=values['strip_damping_ratio'], segments=values['strip_segments'],
        mount=values['strip_mount'])
    kwargs['load'] = LoadParams(mass=values['load_mass'], com=tuple(values['load_com']),
                                declared=values['declare_load'])
    kwargs['pipeline'] = PipelineParams(lowpass=values['lowpass'], cutoff_hz=values['cutoff_hz'],
                                        rate_limit=values['rate_limit'], delay_ticks=values['delay_ticks'],
                                        torque_bandwidth_hz=values['torque_bandwidth_hz'])
    kwargs['noise'] = NoiseParams(q_noise_std=values['q_noise_std'], q_resolution=values['q_resolution'],
                                  dq_noise_std=values['dq_noise_std'],
                                  dq_from_position=values['dq_from_position'],
                                  dq_filter_hz=values['dq_filter_hz'])
    kwargs['aborts'] = AbortParams(discontinuity=values['abort_discontinuity'])
    kwargs['joints'] = JointParams(friction=values['friction'], stiffness=tuple(values['joint_stiffness']),
                                   transmission_damping=tuple(values['transmission_damping']))
    kwargs.update(overrides)
    return kwargs


CONTROLLER_SCHEMA = Schema('controller', (
    _field_param(ControllerConfig, 'mode', 'string', 'control law', choices=('ifir', 'pid', 'hold')),
    Param('controller_file', 'string', '', 'controller YAML (docs/interfaces.md) for mode ifir'),
    Param('pid_file', 'string', '', 'controller YAML for mode pid (default: controller_file)'),
    _field_param(ControllerConfig, 'rate_hz', 'double', 'control rate [Hz]; must equal 1/ts of the '
                 'loaded file', min=1.0, max=1000.0),
    _field_param(ControllerConfig, 'space', 'string', 'joint or cartesian velocity control',
                 choices=('joint', 'cartesian')),
    _field_param(ControllerConfig, 'joints', 'string[]', 'joints controlled in joint space'),
    Param('arm_prefix', 'string', '', "franka_bringup's arm_prefix: the node's joints (in states, "
          'references and joints) are {arm_prefix}_{robot_type}_jointN, or {robot_type}_jointN '
          'when empty'),
    Param('robot_type', 'string', 'fr3', "franka_bringup's robot_type (the kinematics are the "
          "FR3's)", choices=('fr3',)),
    _field_param(ControllerConfig, 'allow_non_passive', 'bool', 'accept a controller whose passivity '
                 'certificate fails'),
    Param('reference_stamped', 'bool', True, 'reference/twist is TwistStamped (false: Twist)'),
    Param('reference_lockstep', 'bool', False, 'lockstep: wait for the reference of each tick'),
    _field_param(ControllerConfig, 'reference_timeout', 'double', 'a reference older than this '
                 'becomes zero [s]', min=1e-3),
    _field_param(ControllerConfig, 'state_timeout', 'double', 'state older than this gives the safe '
                 'torque [s]', min=1e-3),
    _field_param(ControllerConfig, 'resume_ramp', 'double', 'after a restart of the law the reference '
                 'ramps from the measured velocity over this time [s]', min=1e-3, max=10.0),
    _field_param(ControllerConfig, 'stall_timeout', 'double', 'a loop silent this long gets the safe '
                 'torque and restarts its law [s]', min=1e-3, max=10.0),
    _field_param(ControllerConfig, 'posture_kp', 'double[]', 'joint PD posture stiffness for the '
                 'joints not controlled [Nm/rad]'),
    _field_param(ControllerConfig, 'posture_kd', 'double[]', 'joint PD posture damping [Nm s/rad]'),
    _field_param(ControllerConfig, 'orientation_kp', 'double[]', 'Cartesian orientation stiffness '
                 '[Nm/rad]'),
    _field_param(ControllerConfig, 'orientation_kd', 'double[]', 'Cartesian orientation damping '
                 '[Nm s/rad]'),
    _field_param(ControllerConfig, 'nullspace_kp', 'double[]', 'Cartesian null-space stiffness '
                 '(0: damping only)'),
    _field_param(ControllerConfig, 'nullspace_kd', 'double[]', 'Cartesian null-space damping '
                 '[Nm s/rad]'),
    _field_param(ControllerConfig, 'reference_limit', 'double[]', 'per joint [rad/s]: a joint '
                 'reference beyond it is refused like NaN (counted in reference_refused, the last '
                 'valid reference holds); default half the FR3 velocity limits DQ_MAX, at most DQ_MAX',
                 min=1e-3, max=float(max(DQ_MAX))),
    _field_param(ControllerConfig, 'cartesian_speed_max', 'double', 'the Cartesian reference_limit '
                 '[m/s]: a twist faster than this is refused (counted, the last valid one holds)',
                 min=1e-3, max=3.0),
    _field_param(ControllerConfig, 'reference_rate_limit', 'bool', 'rate-limit the reference the '
                 'law sees by the acceleration limits, per tick (libfranka limitRate); false only '
                 'to evaluate a true step'),
    _field_param(ControllerConfig, 'reference_accel_limit', 'double[]', 'joint reference '
                 'acceleration limit per joint [rad/s^2] (FR3: 10)', min=1e-3),
    _field_param(ControllerConfig, 'cartesian_accel_limit', 'double', 'Cartesian reference '
                 'acceleration limit on the linear velocity [m/s^2] (FR3: 9)', min=1e-3),
    _field_param(ControllerConfig, 'energy_bound', 'double', 'passivity monitor: energy injected '
                 'before falling back to hold [J]', min=1e-6),
    Param('diagnostics_period', 'double', 1.0, 'diagnostics publication period [s]', min=0.05),
    Param('load_timeout', 'double', 600.0, 'realtime: a controller load (read and certify in the '
          'loader worker) taking longer is refused and the worker restarted [s]', min=0.1,
          max=3600.0),
    Param('time_mode', 'string', 'realtime', 'realtime: tick at rate_hz on the wall clock, on the first '
          'state after each deadline; lockstep: tick on the state that completes a period (as the '
          "bridge's time_mode)", choices=('realtime', 'lockstep')),
    Param('realtime_priority', 'int', 0, 'realtime mode: SCHED_FIFO priority of the node process '
          '(0: normal scheduling; needs CAP_SYS_NICE)', min=0, max=99),
))


def controller_config(values):
    """The controller runtime's configuration from validated controller parameters.

    Parameters
    ----------
    values : dict
        ``CONTROLLER_SCHEMA.validate(...)`` output (or ``CONTROLLER_SCHEMA.defaults() | overrides``).

    Returns
    -------
    ControllerConfig

    Raises
    ------
    InputError
        Naming the field (e.g. ``joints`` for an unknown joint).
    """
    return _config_from(ControllerConfig, CONTROLLER_SCHEMA, values)


PROBE_SCHEMA = Schema('probe', (
    _field_param(ProbeConfig, 'space', 'string', 'joint or cartesian probing',
                 choices=('joint', 'cartesian')),
    _field_param(ProbeConfig, 'joints', 'string[]', 'probed joints (joint space)'),
    _field_param(ProbeConfig, 'duration', 'double', 'recorded seconds (0: {joint:g} joint, '
                 '{cartesian:g} Cartesian as the paper)'.format(**DEFAULT_DURATION), min=0.0),
    _field_param(ProbeConfig, 'design', 'string', 'excitation design: paper (equal lines from '
                 'n_sines, w_min, w_max) or broadband (log-spaced harmonic lines from broadband_*, '
                 'flat velocity spectrum, Schroeder phases)', choices=DESIGNS),
    _field_param(ProbeConfig, 'n_sines', 'int', 'number of sines', min=1, max=100),
    _field_param(ProbeConfig, 'w_min', 'double', 'lowest excitation frequency [rad/s]', min=1e-3),
    _field_param(ProbeConfig, 'w_max', 'double', 'highest excitation frequency [rad/s]', min=1e-3),
    _field_param(ProbeConfig, 'broadband_lines', 'int', 'broadband design: least number of '
                 'distinct lines', min=1, max=200),
    _field_param(ProbeConfig, 'broadband_w_min', 'double', 'broadband design: lowest line [rad/s], '
                 'also the base frequency 2 pi / period', min=1e-3),
    _field_param(ProbeConfig, 'broadband_w_max', 'double', 'broadband design: highest line [rad/s]',
                 min=1e-3),
    _field_param(ProbeConfig, 'amplitude', 'double', 'amplitude of a weight-1 line [rad or m]: '
                 'every sine (paper), the lowest line (broadband); 0: largest within the limits',
                 min=0.0),
    _field_param(ProbeConfig, 'limit_margin', 'double', 'margin to the joint limits [rad]', min=1e-3),
    _field_param(ProbeConfig, 'velocity_fraction', 'double', 'reference speed below this fraction of '
                 'the limit', min=1e-3, max=1.0),
    _field_param(ProbeConfig, 'radius', 'double', 'Cartesian offset bound [m] (0.05: 0.1 m diameter)',
                 min=1e-3, max=0.3),
    _field_param(ProbeConfig, 'kp', 'double[]', 'joint PD stiffness [Nm/rad]'),
    _field_param(ProbeConfig, 'kd', 'double[]', 'joint PD damping [Nm s/rad]'),
    _field_param(ProbeConfig, 'cartesian_kp', 'double[]', 'Cartesian PD stiffness [N/m]'),
    _field_param(ProbeConfig, 'cartesian_kd', 'double[]', 'Cartesian PD damping [N s/m]'),
    _field_param(ProbeConfig, 'settle_time', 'double', 'unrecorded settling before each Cartesian '
                 'segment [s]', min=0.0),
    Param('out_dir', 'string', 'probe_data', 'where the bag and probe.npz are written'),
    Param('realtime_priority', 'int', 0, 'SCHED_FIFO priority of the probe process (0: normal '
          'scheduling; its writer process stays normal)', min=0, max=99),
))


def probe_config(values, payload='unknown'):
    """The probe runtime's configuration from validated probe parameters.

    Parameters
    ----------
    values : dict
        ``PROBE_SCHEMA.validate(...)`` output; ``duration`` or ``amplitude`` 0 means not set.
    payload : str
        Recorded in the probe data's metadata (no parameter of the probe node).

    Returns
    -------
    ProbeConfig
    """
    return _config_from(ProbeConfig, PROBE_SCHEMA, values, payload=payload)


BASELINES = ('pid', 'ifir_unconstrained')

# The option groups of `TrainingOptions` by their section of the trainer's parameters
# (``passivity`` holds ``passivity.eps``, ...).
_TRAINING_GROUPS = {f.name: f.default_factory for f in fields(TrainingOptions)
                    if f.default_factory is not MISSING}


def _trainer_param(name, type, description, **limits):
    """A trainer `Param` for the `TrainingOptions` field that ``name`` names, with its default.

    ``name`` is the parameter's dotted name: ``passivity.eps`` is the field ``eps`` of the group
    ``passivity`` (`PassivityOptions`), ``order`` a field of `TrainingOptions` itself.
    """
    section, _, field_name = name.rpartition('.')
    group = _TRAINING_GROUPS[section] if section else TrainingOptions
    return replace(_field_param(group, field_name, type, description, **limits), name=name)


TRAINER_SCHEMA = Schema('trainer', (
    _trainer_param('ts', 'double', 'controller sample period [s]; data at another rate is resampled',
                   min=0.0, min_exclusive=True, max=1.0),
    _trainer_param('order', 'int', 'm, FIR length of the iFIR controller', min=1, max=20000),
    _trainer_param('reference_model.kind', 'string', 'reference model M_r',
                   choices=('first_order', 'second_order', 'tf')),
    _trainer_param('reference_model.tau', 'double', 'first order: 1/(tau s + 1) [s]',
                   min=0.0, min_exclusive=True),
    _trainer_param('reference_model.wn', 'double', 'second order natural frequency [rad/s]',
                   min=0.0, min_exclusive=True),
    _trainer_param('reference_model.zeta', 'double', 'second order damping ratio', min=0.0,
                   min_exclusive=True),
    _trainer_param('reference_model.num', 'double[]', 'tf numerator, highest power first'),
    _trainer_param('reference_model.den', 'double[]', 'tf denominator, highest power first'),
    _trainer_param('passivity.enforce', 'bool', "apply Theorem 1's constraints"),
    _trainer_param('passivity.eps', 'double', "Theorem 1's epsilon (margin on the sampled F)", min=0.0),
    _trainer_param('passivity.eps_rule', 'string', "fixed: eps as given; pid: eps = max(eps, eps_fraction * "
                   "the VRFT PID's certified min eig F), a margin in the plant's own units; predicted: of "
                   "eps_fractions of that margin, the one whose passive iFIR the probe data predict to track a "
                   "step best", choices=('fixed', 'pid', 'predicted')),
    _trainer_param('passivity.eps_fraction', 'double', 'eps_rule pid: fraction of the PID margin', min=0.0),
    _trainer_param('passivity.eps_shape', 'string', "eps_rule pid and predicted, MIMO: isotropic: F >= eps I "
                   "(the paper's); pid: F >= fraction (Kp + Kp') of the VRFT PID, the same fraction of its "
                   "damping in every direction (eps I where that is below passivity.eps)",
                   choices=('isotropic', 'pid')),
    _trainer_param('passivity.eps_fractions', 'double[]', 'eps_rule predicted: the candidate fractions of '
                   f'the PID margin ({MIN_EPS_CANDIDATES} to {MAX_EPS_CANDIDATES}; each costs a synthesis)',
                   min=0.0),
    _trainer_param('passivity.eps_selection_profile', 'string', 'eps_rule predicted: the reference each '
                   "candidate is predicted on: random_steps, levels in +-the record's rms output held for "
                   "4-12 of M_r's slowest time constants (a generic task, no evaluation's profile); step: "
                   "a 2.5 s step from rest (the joint experiments' evaluation step)",
                   choices=EPS_SELECTION_PROFILES),
    _trainer_param('passivity.grid_M', 'int', "Theorem 1's M: initial sampled grid on [0, pi]", min=2,
                   max=1 << 16),
    _trainer_param('passivity.rho0', 'double', "Theorem 1's rho0: bound on ||H_0||", min=1.0),
    _trainer_param('passivity.rho', 'double', "Theorem 1's rho: decay of the bounds ||H_k|| <= rho0 rho^k",
                   min=0.0, max=1.0, min_exclusive=True, max_exclusive=True),
    _trainer_param('passivity.certificate_grid', 'int', 'dense grid of the passivity certificate',
                   min=1024, max=1 << 20),
    _trainer_param('passivity.max_rounds', 'int', 'exchange / cutting-plane rounds before giving up',
                   min=1, max=1000),
    _trainer_param('passivity.method', 'string', 'auto: exchange method, handed to the interior-point '
                   'method when many constraints bind (MIMO); dual / primal: exchange method only; ipm: '
                   'interior-point method on the sampled LMIs', choices=('auto', 'dual', 'primal', 'ipm')),
    _trainer_param('passivity.lift_gap', 'double', 'interior-point method: keep a Fejer-lifted controller '
                   'whose cost is within this fraction of the lower bound instead of solving again (0: '
                   'never lift)', min=0.0),
    _trainer_param('baselines', 'string[]', 'baselines trained beside the passive iFIR', choices=BASELINES),
    _trainer_param('solver', 'string', 'QP backend', choices=('daqp', 'osqp', 'piqp', 'clarabel')),
    _trainer_param('ridge', 'double', 'ridge regularisation added to the Gram matrix (relative to its '
                   'trace/p)', min=0.0),
    _trainer_param('vrft.inverse', 'string', 'M_r^-1: exact non-causal or fast_poles approximation',
                   choices=('exact', 'fast_poles')),
    _trainer_param('vrft.fast_pole_tau', 'double', 'fast pole time constant [s] (0: ts); at most the '
                   f"reference model's fastest time constant / {FAST_POLE_FACTOR:g} (checked before "
                   f'training) and {1 / MIN_POLE:g} s, the slowest time constant a reference model may '
                   'have', min=0.0, max=1.0 / MIN_POLE),
    _trainer_param('vrft.prefilter', 'string', 'VRFT prefilter L applied to u and e',
                   choices=('none', 'campi')),
    _trainer_param('vrft.iv', 'string', 'instrumental variables for the iFIR fit against noise bias: '
                   'period = the record shifted by one period of the (periodic) probe excitation',
                   choices=('none', 'period')),
    _trainer_param('vrft.resample', 'string', 'anti-alias method when decimating data to ts',
                   choices=('mean', 'fir')),
    _trainer_param('vrft.regularization', 'string', 'kernel prior on the FIR taps (TC or DC, '
                   'hyperparameters by marginal likelihood); Gamma is not regularised',
                   choices=('none', 'tc', 'dc')),
    _trainer_param('vrft.hf_gain_rule', 'string', "price of the passive iFIR's gain above the loop's "
                   "band: pid, the weights 0, 1e-3, ..., 10 in turn until the iFIR's RMS gain there is at "
                   "most the VRFT PID's, while the records predict it tracks within 10 % of the unpriced "
                   "iFIR; fixed: vrft.hf_gain_weight", choices=('pid', 'fixed')),
    _trainer_param('vrft.hf_gain_weight', 'double', "hf_gain_rule fixed: the weight, relative to the fit: "
                   "adds weight x the virtual error's power x the band's mean |C|^2 (0: none); convex, so "
                   'the controller stays certified', min=0.0),
    _trainer_param('vrft.hf_band_start', 'double', "that band's lower edge as a multiple of M_r's fastest "
                   'pole (it ends at pi / ts); every controller reports its gain there', min=1.0),
    _trainer_param('vrft.max_condition', 'double', 'refuse data whose Gram condition number exceeds this '
                   '(non-exciting input) unless ridge > 0', min=1.0),
    _trainer_param('pid.ts', 'double', 'PID sample period [s] (0: same as ts)', min=0.0, max=1.0),
    _trainer_param('pid.fit_ts', 'double', 'period of the data the PID gains are fitted on [s] (0: '
                   'pid.ts). Kp, Ki, Kd keep their continuous-time meaning at any rate, so gains fitted at '
                   '200 Hz run at pid.ts; fitting at 1 kHz differentiates noise five times finer', min=0.0,
                   max=1.0),
    _trainer_param('pid.derivative_filter_tau', 'double', 'PID derivative filter time constant [s]',
                   min=0.0),
    _trainer_param('pid.passive', 'bool', 'constrain PID gains to be passive (>= 0 / PSD)'),
    Param('data', 'strings', [], 'probe data (.npz or rosbag2 dir) the trainer node trains on; a list '
          'of records (payloads, poses) trains one controller on all of them, each an equal share'),
    Param('out_dir', 'string', 'controllers', 'where the trainer node writes controller files'),
    Param('train_on_probe_done', 'bool', True, "train when the probe announces completion"),
))


@dataclass(frozen=True)
class TrainerConfig:
    """Validated trainer parameters, and the training's options built from them.

    Attributes
    ----------
    values : dict
        ``{dotted.name: value}`` for every parameter of `TRAINER_SCHEMA`, as in the YAML
        (``config['out_dir']``).
    training : TrainingOptions
        What ``pipeline.train`` reads: the parameters other than the node's own (``data``,
        ``out_dir``, ``train_on_probe_done``), typed and grouped by section.
    """

    values: dict
    training: TrainingOptions

    def __getitem__(self, name):
        return self.values[name]


def _training_options(values):
    """`TrainingOptions` of validated trainer parameters: each field from the parameter of its name.

    Lists become tuples (the options are immutable) and a parameter left at `NOT_SET` becomes None
    where the field's default is None.
    """
    values = {name: tuple(value) if isinstance(value, list) else value for name, value in values.items()}
    groups = {section: _config_from(group, TRAINER_SCHEMA, values, prefix=f'{section}.')
              for section, group in _TRAINING_GROUPS.items()}
    return _config_from(TrainingOptions, TRAINER_SCHEMA, values, **groups)


def trainer_config(values):
    """The trainer's configuration from a flat (dotted) or nested parameter dict.

    Parameters
    ----------
    values : dict
        Trainer parameters over `TRAINER_SCHEMA`'s defaults; ROS's own (``use_sim_time``) are ignored.

    Returns
    -------
    TrainerConfig

    Raises
    ------
    InputError
        Naming the parameter: unknown name, wrong type, out of range or not one of its choices.
    """
    validated = TRAINER_SCHEMA.validate(values, allow_unknown=ROS_BUILTIN)
    return TrainerConfig(values=validated, training=_training_options(validated))


def training_options(values):
    """The `TrainingOptions` of a trainer section, flat (dotted) or nested (`trainer_config`)."""
    return trainer_config(values).training


# Each node's parameter schema by node name.
NODE_SCHEMAS = {schema.node: schema for schema in (BRIDGE_SCHEMA, CONTROLLER_SCHEMA, PROBE_SCHEMA,
                                                   TRAINER_SCHEMA)}


# The top-level sections an experiment or parameter file of the package may hold, besides ``/**``:
# one per node, and ``experiment`` (read by ifir_experiment only). The trainer reads such a whole
# file; a section none of them reads is refused by name (`check_sections`).
FILE_SECTIONS = tuple(NODE_SCHEMAS) + ('experiment',)


def load_trainer_config(path):
    """`trainer_config` of the ``trainer`` section (over ``/**``) of the ROS 2 parameter YAML ``path``;
    a section other than `FILE_SECTIONS` and ``/**`` is refused by name (after a missing ``trainer``
    section, which names the sections the file has: a ``trainr:`` typo)."""
    document = load_parameter_file(path)
    section = node_section(document, 'trainer', required=True)
    check_sections(document, FILE_SECTIONS)
    return trainer_config(section)
