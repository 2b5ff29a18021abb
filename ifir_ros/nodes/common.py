"""What every ifir_ros node does the same way.

* `declare_schema` declares each parameter of a core `Schema` with a ParameterDescriptor (type,
  range, description), validates the values given in the parameter file through the Schema, and
  refuses unknown names: a bad file stops the node with one log line naming the parameter.
* QoS profiles of the package's topics (one place, so publishers and subscribers agree).
* franka_description's joint names of one arm (`franka_joint_names`, `JointNameMap`), mapped to
  the kinematics' ``fr3_joint1..7`` at the message boundary, so the runtime keeps one set of names.
* `run_node` is the ros2/demos ``main()`` idiom, plus exit code 2 for a refused configuration,
  and a shutdown in one order: SIGINT or SIGTERM only asks the loop to end (`running` turns
  False); the loop's own thread then removes the node from its executor, destroys the node and
  shuts rclpy down.
"""
import gc
import math
import os
import re
import signal
import sys
import threading

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType, SetParametersResult)
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from ifir_ros.core.errors import IfirError, InputError
from ifir_ros.core.robot.kinematics import JOINT_NAMES
from ifir_ros.runtime.os_priority import thread_ids
from ifir_ros.params.schema import ROS_BUILTIN

__all__ = ['ConfigRefused', 'declare_schema', 'node_parameters_from_file', 'schema_callback',
           'run_node', 'STATE_QOS', 'COMMAND_QOS', 'CLOCK_QOS', 'LATCHED_QOS', 'REFERENCE_QOS',
           'DIAGNOSTICS_QOS', 'JOINT_NAMES', 'diagnostic_array', 'diagnostic_values',
           'make_executor', 'set_realtime_priority', 'follow_simulated_time', 'stamp_to_sec',
           'sec_to_stamp', 'EXIT_CONFIG', 'running', 'request_stop', 'ROBOT_TYPES',
           'franka_joint_names', 'JointNameMap']

EXIT_CONFIG = 2

STATE_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                       history=HistoryPolicy.KEEP_LAST)
COMMAND_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                         history=HistoryPolicy.KEEP_LAST)
# rclpy's own /clock subscription is best-effort depth 1 (ros.md).
CLOCK_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT,
                       history=HistoryPolicy.KEEP_LAST)
# Controller hand-over, probe completion and error state: a late joiner must still get the last one.
LATCHED_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL, history=HistoryPolicy.KEEP_LAST)
REFERENCE_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                           history=HistoryPolicy.KEEP_LAST)
DIAGNOSTICS_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                             history=HistoryPolicy.KEEP_LAST)

_ROS_TYPES = {
    'bool': ParameterType.PARAMETER_BOOL,
    'int': ParameterType.PARAMETER_INTEGER,
    'double': ParameterType.PARAMETER_DOUBLE,
    'string': ParameterType.PARAMETER_STRING,
    'double[]': ParameterType.PARAMETER_DOUBLE_ARRAY,
    'string[]': ParameterType.PARAMETER_STRING_ARRAY,
    'int[]': ParameterType.PARAMETER_INTEGER_ARRAY,
    'strings': ParameterType.PARAMETER_NOT_SET,   # dynamically typed: `_descriptor`
}
_PARAM_TYPES = {
    'bool': Parameter.Type.BOOL, 'int': Parameter.Type.INTEGER, 'double': Parameter.Type.DOUBLE,
    'string': Parameter.Type.STRING, 'double[]': Parameter.Type.DOUBLE_ARRAY,
    'string[]': Parameter.Type.STRING_ARRAY, 'int[]': Parameter.Type.INTEGER_ARRAY,
}
_INT64 = 2 ** 63 - 1


class ConfigRefused(InputError):
    """A node refuses its configuration at start (logged with the parameter's name, exit code 2)."""


# franka_description's robot types whose kinematics are ifir_ros.core.robot.kinematics' (the FR3's).
ROBOT_TYPES = ('fr3',)
_PREFIX = re.compile(r'[A-Za-z][A-Za-z0-9_]*')


def franka_joint_names(arm_prefix='', robot_type='fr3'):
    """The seven joint names franka_description gives one arm.

    ``{arm_prefix}_{robot_type}_joint1..7``, or ``{robot_type}_joint1..7`` when ``arm_prefix`` is
    empty (franka_description's ros2_control xacro joins them so, and franka_bringup passes its
    ``arm_prefix`` and ``robot_type`` arguments to it).

    Raises
    ------
    InputError
        ``arm_prefix`` not empty and not a name (letter, then letters, digits, ``_``), or
        ``robot_type`` not one of `ROBOT_TYPES`.
    """
    if arm_prefix and not _PREFIX.fullmatch(arm_prefix):
        raise InputError('arm_prefix', f'expected empty or a name ([A-Za-z][A-Za-z0-9_]*), '
                         f'got {arm_prefix!r}')
    if robot_type not in ROBOT_TYPES:
        raise InputError('robot_type', f'expected one of {ROBOT_TYPES} (the kinematics are the '
                         f"FR3's), got {robot_type!r}")
    stem = f'{arm_prefix}_{robot_type}' if arm_prefix else robot_type
    return tuple(f'{stem}_joint{i}' for i in range(1, len(JOINT_NAMES) + 1))


class JointNameMap:
    """One arm's joint names on the ROS side <-> the kinematics' `JOINT_NAMES`, joint N to joint N.

    Parameters
    ----------
    arm_prefix, robot_type : str
        As franka_bringup's launch arguments (see `franka_joint_names`).

    Attributes
    ----------
    names : tuple of str
        The ROS-side names in joint order (what a JointState of this arm carries).
    """

    def __init__(self, arm_prefix='', robot_type='fr3'):
        self.names = franka_joint_names(arm_prefix, robot_type)
        self._inward = dict(zip(self.names, JOINT_NAMES))

    def inward(self, names, field='name'):
        """The kinematics' names of ROS-side ``names`` (a list, same order).

        Raises
        ------
        InputError
            ``field``: a name that is none of this arm's (another arm's joint is never taken).
        """
        try:
            return [self._inward[n] for n in names]
        except KeyError as exc:
            raise InputError(field, f'unknown joint {exc.args[0]!r}; this arm has '
                             f'{", ".join(self.names)}') from None

    def outward(self, names):
        """The ROS-side names of the kinematics' ``names``."""
        back = dict(zip(JOINT_NAMES, self.names))
        return [back[n] for n in names]


def _descriptor(param, read_only):
    """ParameterDescriptor of a Schema Param (ranges only for scalar numbers: ROS checks those)."""
    text = param.description + (f' ({param.range_text()})' if param.range_text() else '')
    # A 'strings' parameter takes a string or a list of them: ROS checks neither type, the schema both.
    desc = ParameterDescriptor(name=param.name, type=_ROS_TYPES[param.type], description=text,
                               read_only=read_only, dynamic_typing=param.type == 'strings')
    lo = -math.inf if param.min is None else param.min
    hi = math.inf if param.max is None else param.max
    if param.type == 'double' and (param.min is not None or param.max is not None):
        desc.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi),
                                                        step=0.0)]
    elif param.type == 'int' and (param.min is not None or param.max is not None):
        desc.integer_range = [IntegerRange(from_value=int(max(lo, -_INT64)),
                                           to_value=int(min(hi, _INT64)), step=1)]
    if param.choices:
        desc.additional_constraints = 'one of ' + ', '.join(map(str, param.choices))
    return desc


def declare_schema(node, schema, dynamic=()):
    """Declare every parameter of ``schema`` on ``node`` and return the validated values.

    The node must be created with ``automatically_declare_parameters_from_overrides=True`` so the
    names given in the parameter file are visible here: any name the schema does not know (other
    than ROS's own, e.g. ``use_sim_time``) is refused.

    Parameters
    ----------
    node : rclpy.node.Node
    schema : ifir_ros.params.schema.Schema
    dynamic : iterable of str
        Parameters that may change at run time (the others are declared read-only).

    Returns
    -------
    dict
        ``{name: value}`` checked by ``schema.validate``.

    Raises
    ------
    ConfigRefused
        Naming the offending parameter.
    """
    given = {}
    for name in node._parameters.keys():
        if name in schema.names():
            given[name] = node.get_parameter(name).value
        elif not any(name == b or name.startswith(b + '.') for b in ROS_BUILTIN):
            raise ConfigRefused(name, f'unknown parameter of node {schema.node!r}')
    try:
        values = schema.validate(given, allow_unknown=ROS_BUILTIN)
    except InputError as exc:
        raise ConfigRefused(exc.field, exc.message) from None
    dynamic = set(dynamic)
    for param in schema.params:
        if node.has_parameter(param.name):
            node.undeclare_parameter(param.name)
        value = values[param.name]
        if isinstance(value, (list, tuple)):
            value = list(value)
        if isinstance(value, list) and not value:
            # An empty list has no inferable type: declare the type ('' for a dynamically typed
            # 'strings' parameter, which reads it as no string).
            value = '' if param.type == 'strings' else _PARAM_TYPES[param.type]
        node.declare_parameter(param.name, value, _descriptor(param, param.name not in dynamic),
                               ignore_override=True)
    follow_simulated_time(node, schema, values)
    return values


def follow_simulated_time(node, schema, values):
    """A lockstep node other than the bridge runs on ``/clock``: ``use_sim_time`` becomes true.

    The bridge is the clock's source (as mujoco_ros2_control and Gazebo), so its ``/clock`` gives
    the controller's timers, log times and diagnostics stamps the simulated time its states carry.
    A ``use_sim_time`` given in the parameter file is kept as given, except that a realtime node
    refuses ``use_sim_time: true``: a realtime bridge publishes no ``/clock``, so the node's timers
    (the controller's safe-torque fallback among them) would never fire.

    Raises
    ------
    ConfigRefused
        ``use_sim_time`` true for a node whose ``time_mode`` is realtime.
    """
    mode = values.get('time_mode')
    if schema.node == 'bridge' or mode is None:
        return False
    if mode == 'realtime':
        if node.get_parameter('use_sim_time').value:
            raise ConfigRefused('use_sim_time', 'must be false in realtime: time_mode realtime '
                                'runs on the wall clock and no /clock is published')
        return False
    if 'use_sim_time' in getattr(node, '_parameter_overrides', {}):
        return False
    node.set_parameters([Parameter('use_sim_time', Parameter.Type.BOOL, True)])
    return True


def node_parameters_from_file(path, node):
    """``{name: value}`` of ``node``'s section (over ``/**``) of a ROS 2 parameter YAML, read by
    rclpy's own reader (`rclpy.parameter.parameter_dict_from_yaml_file`).

    What rclpy gives a node started with ``--params-file path``; the CLIs without rclpy read the
    same file with ``ifir_ros.params.schema.node_section`` (test_ros_params checks they agree).
    """
    from rclpy.parameter import parameter_dict_from_yaml_file, parameter_value_to_python
    raw = parameter_dict_from_yaml_file(str(path), use_wildcard=True, target_nodes=[node])
    return {name: parameter_value_to_python(param.value) for name, param in raw.items()}


def schema_callback(schema, apply):
    """An on-set-parameters callback that validates through ``schema`` then calls ``apply(name, value)``.

    ``apply`` may raise IfirError to refuse the change; the reason is returned to the caller.
    """
    def callback(params):
        try:
            for p in params:
                if p.name in schema.names():
                    value = schema.get(p.name).check(p.value)
                    apply(p.name, value)
        except IfirError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)
    return callback


def set_realtime_priority(node, priority):
    """Run this process under SCHED_FIFO at ``priority`` (1-99; 0 leaves it alone).

    Refused by the OS without CAP_SYS_NICE / rtprio limits: then a warning, not a failure (the
    graph still runs, only with more jitter).
    """
    if priority <= 0:
        return False
    # Every thread of the process: the middleware's receive threads already exist and deliver
    # the messages the node reacts to, so they need the priority as much as the main thread.
    try:
        for tid in thread_ids():
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(int(priority)))
    except (PermissionError, OSError, AttributeError) as exc:
        node.get_logger().warn(f'realtime_priority {priority} not granted ({exc}); normal scheduling')
        return False
    node.get_logger().info(f'running under SCHED_FIFO priority {priority}')
    return True


def stamp_to_sec(stamp):
    """builtin_interfaces/Time -> float seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


def sec_to_stamp(stamp, t):
    """Fill a builtin_interfaces/Time from float seconds t >= 0 (rounded to the ns)."""
    ns = int(round(t * 1e9))
    stamp.sec, stamp.nanosec = ns // 1_000_000_000, ns % 1_000_000_000
    return stamp


def diagnostic_values(values, prefix=''):
    """Flatten ``values`` into ``[(key, text)]``: one key per value, nested dicts as ``a.b``.

    None becomes '' (nothing to report), booleans ``true`` / ``false``, floats ``repr``-exact
    numbers; so a reader parses every value as one number or one word, never a Python repr.
    """
    out = []
    for key, value in values.items():
        key = f'{prefix}{key}'
        if isinstance(value, dict):
            out += diagnostic_values(value, key + '.')
        elif value is None:
            out.append((key, ''))
        elif isinstance(value, bool):
            out.append((key, 'true' if value else 'false'))
        elif isinstance(value, (list, tuple)):
            out += diagnostic_values({str(i): v for i, v in enumerate(value)}, key + '.')
        else:
            out.append((key, str(value)))
    return out


def diagnostic_array(node, name, values, level=DiagnosticStatus.OK, message='ok'):
    """DiagnosticArray with one status of ``level`` whose key/values are `diagnostic_values`."""
    msg = DiagnosticArray()
    msg.header.stamp = node.get_clock().now().to_msg()
    status = DiagnosticStatus(level=level, name=name, message=message, hardware_id='fr3')
    status.values = [KeyValue(key=k, value=v) for k, v in diagnostic_values(values)]
    msg.status = [status]
    return msg


def make_executor():
    """The executor the nodes spin on: rclpy's C++ EventsExecutor when present (several times less
    overhead per callback than the SingleThreadedExecutor, which matters at 1 kHz), else the
    SingleThreadedExecutor."""
    try:
        from rclpy.experimental import EventsExecutor
    except ImportError:
        return SingleThreadedExecutor()
    if os.environ.get('IFIR_EXECUTOR') == 'single':
        return SingleThreadedExecutor()
    return EventsExecutor()


_stop = threading.Event()


def request_stop(*_):
    """Ask the node's loop to end at its next turn (the SIGINT and SIGTERM handler, or a node's own
    fatal error); `run_node` then tears the node down from the loop's thread."""
    _stop.set()


def running():
    """Whether the node's loop goes on: no stop asked for, and the context still valid."""
    return not _stop.is_set() and rclpy.ok()


def run_node(factory, args=None, spin=None):
    """The ros2/demos main(): init, build, spin, shut down; exit 2 when the configuration is refused.

    rclpy's own signal handlers are not installed: they shut the context down from another thread
    at any instant, so that a loop between ``rclpy.ok()`` and a publication fails on an invalid
    context, and an executor can be destroyed with the node still in it (which aborts the
    process). Here a signal only sets the flag `running` reads.

    Parameters
    ----------
    factory : callable() -> Node
        Builds the node (may raise ConfigRefused or IfirError for a refused configuration).
    spin : callable(node, executor), optional
        Custom loop (the bridge paces itself) while `running`. Default: ``spin_once`` on the
        executor while `running` (``rclpy.spin`` with the EventsExecutor dispatched no callbacks
        in this rclpy).
    """
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, request_stop)
    node = executor = None
    code = 0
    try:
        node = factory()
        executor = make_executor()
        executor.add_node(node)
        freeze_startup_objects()
        (spin or _spin_until_stopped)(node, executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ConfigRefused as exc:
        _refuse(node, f'refusing parameter {exc.field}: {exc.message}')
        code = EXIT_CONFIG
    except IfirError as exc:
        _refuse(node, f'refusing configuration: {exc}')
        code = EXIT_CONFIG
    finally:
        if executor is not None:
            executor.remove_node(node)
        if node is not None:
            code = code or getattr(node, 'exit_code', 0)
            node.destroy_node()
        if executor is not None:
            executor.shutdown()
        rclpy.try_shutdown()
    if code:
        sys.exit(code)


def freeze_startup_objects():
    """Put every object alive after start-up beyond the cyclic garbage collector's reach.

    A full (generation-2) collection walks every tracked object: about 27 ms for the ~100,000
    that rclpy, MuJoCo, NumPy and SciPy leave after start-up, longer than the robot's 20 ms
    communication timeout. The interpreter runs one whenever enough objects have survived, at an
    instant the loop does not choose, and holds the GIL meanwhile. Frozen, the start-up objects
    are never walked again; what the loop allocates later is still collected, in a fraction of a
    millisecond.
    """
    gc.collect()
    gc.freeze()


def _spin_until_stopped(node, executor):
    while running():
        executor.spin_once(timeout_sec=0.1)


def _refuse(node, text):
    if node is not None:
        node.get_logger().fatal(text)
    else:
        rclpy.logging.get_logger('ifir_ros').fatal(text)
