"""Controller node ``controller``: loads a controller file, re-checks its passivity certificate and
runs `VelocityControllerRuntime` at ``rate_hz``.

Subscribes ``franka/joint_states`` (JointState), ``reference/joint_velocity`` (JointState: name +
velocity), ``reference/joint_velocity_array`` (Float64MultiArray in ``joints`` order),
``reference/twist`` (TwistStamped, or Twist when ``reference_stamped`` is false) and
``controller/update`` (String with a controller YAML, transient local: bumpless hot swap).
Publishes ``effort_controller/commands`` (Float64MultiArray, 7 torques without gravity) and
``diagnostics``.

Clocks (`ifir_ros.runtime.clocks`): ``realtime`` stamps states and references with their
receive time (time.monotonic) and asks `RealtimeClock` whether a state or the wall timer ticks;
the timer keeps the rate and gives the safe torque after ``state_timeout`` when states stop.
``lockstep`` uses simulated time from the JointState header and asks `LockstepClock`, which ticks
on the state that completes a period (with ``reference_lockstep``, once its reference is in).

Safety in realtime: a hot swap (``controller/update``, or the ``controller_file`` / ``pid_file`` /
``mode`` parameters) is read and certified by `ControllerLoader`'s worker process while the loop
keeps commanding the controller in force, and swapped in at a tick; a refused file leaves the old
controller running (a refused parameter is set back to its old value). In realtime the node does
not subscribe to ``controller/update`` itself: a message of megabytes, taken in this process,
would stall the loop past a robot's 20 ms communication timeout. The worker does, as the node
``<name>_update`` in this node's namespace (`ifir_ros.nodes.update_listener`), on the topic name
this node resolves (namespace and remaps applied): a message over 4 MiB
(``controller_file.MAX_UPDATE_BYTES``) is refused by name, counted (``updates_too_large``) and
never decoded; the worker decodes and certifies the rest, and the result is swapped in at a tick.
In lockstep (the simulator waits for the loop anyway) the node subscribes itself, raw, refuses an
oversized message the same way and loads the rest inline. A path that is not
a regular file (a FIFO, ``/dev/zero``) is refused at the parameter set and at start-up, and a load
still running after ``load_timeout`` is refused, its worker killed and restarted
(``loads_timed_out``). ``franka/error`` (String, transient local) is watched: while the robot is
aborted the law is held at a fresh state and the safe torque is sent. A loop that stalls beyond
``stall_timeout`` gets the safe torque from a watchdog thread (a JointGroupEffortController would
hold the last command), and its first late tick restarts the law. No callback lets an exception
out: it is logged, counted (``callback_errors``) and answered with the safe torque.
"""
import functools
import sys
import threading
import time

import numpy as np
from rclpy.node import Node
from rclpy.parameter import Parameter
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import Twist, TwistStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String

from ifir_ros.core.errors import IfirError, InputError
from ifir_ros.formats.controller_file import (check_controller_path, check_update_size,
                                                load_controller, load_controller_message,
                                                load_controller_text)
from ifir_ros.nodes.overrides import declare_overrides
from ifir_ros.nodes.update_listener import UpdateListener
from ifir_ros.nodes.common import (COMMAND_QOS, DIAGNOSTICS_QOS, LATCHED_QOS, JointNameMap,
                                   REFERENCE_QOS, STATE_QOS, ConfigRefused, declare_schema,
                                   diagnostic_array, run_node, schema_callback,
                                   set_realtime_priority, stamp_to_sec)
from ifir_ros.nodes.joint_state import joint_state_by_name
from ifir_ros.runtime.controller import VelocityControllerRuntime
from ifir_ros.runtime.loader import ControllerLoader
from ifir_ros.runtime.clocks import LockstepClock, RealtimeClock, period_ticks
from ifir_ros.params.nodes import CONTROLLER_SCHEMA, controller_config

__all__ = ['ControllerNode', 'spec_from_text', 'guarded', 'main']

_DYNAMIC = ('mode', 'controller_file', 'pid_file')
_SWITCH_INTERVAL = 5e-4   # [s] (Python's default: 5 ms)


def spec_from_text(text):
    """ControllerSpec from controller YAML text (the ``controller/update`` payload), validated."""
    return load_controller_text(text)


def guarded(callback):
    """Wrap a node callback: nothing it raises leaves it (logged, counted, safe torque sent), and
    its CPU time is recorded (the loop's own share of a stall, whatever the machine's load)."""
    @functools.wraps(callback)
    def run(self, *args):
        cpu0 = time.thread_time()
        try:
            return callback(self, *args)
        except Exception as exc:  # noqa: BLE001 - the callback boundary
            self.callback_errors += 1
            self.get_logger().error(f'{callback.__name__} failed ({type(exc).__name__}: {exc}); '
                                    'sending the safe torque', throttle_duration_sec=1.0)
            self._publish_safe()
        finally:
            self.callback_cpu_max = max(self.callback_cpu_max, time.thread_time() - cpu0)
    return run


class ControllerNode(Node):
    """The velocity controller as a ROS node (see the module docstring)."""

    def __init__(self):
        super().__init__('controller', automatically_declare_parameters_from_overrides=False)
        declare_overrides(self, CONTROLLER_SCHEMA)
        self.values = declare_schema(self, CONTROLLER_SCHEMA, dynamic=_DYNAMIC)
        v = self.values
        try:
            # The ROS side names joints as franka_bringup does; the runtime, as the kinematics.
            self.joint_names = JointNameMap(v['arm_prefix'], v['robot_type'])
            joints = self.joint_names.inward(v['joints'], 'joints')
            self.runtime = VelocityControllerRuntime(controller_config(dict(v, joints=joints)))
        except InputError as exc:
            raise ConfigRefused(exc.field, exc.message) from None
        self.lockstep = v['time_mode'] == 'lockstep'
        try:
            self.clock = (LockstepClock(period_ticks(1.0 / v['rate_hz']), v['reference_lockstep'])
                          if self.lockstep else RealtimeClock(1.0 / v['rate_hz']))
        except InputError as exc:
            raise ConfigRefused(exc.field, f'{v["time_mode"]}: {exc.message}') from None
        self._load_initial(v)
        self.published = 0
        self.callback_errors = 0
        self.updates_too_large = 0
        self.stall_commands = 0
        self.callback_cpu_max = 0.0
        self.command_gap_max = 0.0
        self._last_publish_wall = None
        self._publish_lock = threading.Lock()
        self._reverting = False
        self._stopping = False
        self._warned_timeout = False
        self._bridge_listens = False
        # Realtime loads run in a worker process; lockstep loads stay inline (the simulator waits
        # for the command anyway, and the swap then lands on the same tick in every run).
        self.loader = None if self.lockstep else ControllerLoader(
            timeout=v['load_timeout'], listener=UpdateListener.of(self),
            update_tag=('update', None, None))
        # The loader's pipe threads share the GIL with the loop: wait at most 0.5 ms for it.
        sys.setswitchinterval(_SWITCH_INTERVAL)
        self._create_interfaces(v)
        self._watchdog = None
        if not self.lockstep:
            set_realtime_priority(self, v['realtime_priority'])
            self._watchdog = threading.Thread(target=self._watch_loop, name='stall_watchdog',
                                              daemon=True)
            self._watchdog.start()
        self.get_logger().info(f"controller ready: {v['space']} {self.runtime.mode} at "
                               f"{v['rate_hz']:g} Hz ({v['time_mode']})")

    # ----------------------------------------------------------------- set-up
    def _create_interfaces(self, v):
        self.pub_cmd = self.create_publisher(Float64MultiArray, 'effort_controller/commands',
                                             COMMAND_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, 'diagnostics', DIAGNOSTICS_QOS)
        self.sub_state = self.create_subscription(JointState, 'franka/joint_states', self.on_state,
                                                  STATE_QOS)
        self._subscribe_references(v)
        if self.lockstep:
            # Raw: a message's size is checked before it is decoded. In realtime the loader's
            # worker subscribes instead (rclpy's take copies the whole message on this thread).
            self.create_subscription(String, 'controller/update', self.on_update, LATCHED_QOS,
                                     raw=True)
        self.create_subscription(String, 'franka/error', self.on_robot_error, LATCHED_QOS)
        if not self.lockstep:
            self.create_timer(self.clock.timer_period, self.on_timer)
        self.create_timer(v['diagnostics_period'], self.publish_diagnostics)
        self.add_on_set_parameters_callback(schema_callback(CONTROLLER_SCHEMA, self._apply_param))

    def _controller_path(self, v, mode):
        return (v['pid_file'] or v['controller_file']) if mode == 'pid' else v['controller_file']

    @staticmethod
    def _path_param(v, mode):
        """The parameter that names the file of ``mode`` (what a refusal of that file names)."""
        return 'pid_file' if mode == 'pid' and v['pid_file'] else 'controller_file'

    def _load_initial(self, v):
        path = self._controller_path(v, v['mode'])
        field = self._path_param(v, v['mode'])
        if not path:
            if v['mode'] == 'hold':
                return
            raise ConfigRefused('controller_file', f"required for mode {v['mode']}")
        try:
            self.runtime.load(load_controller(path))
        except IfirError as exc:  # not a regular file, unreadable, wrong ts / nc, not passive
            raise ConfigRefused(field, f'{path}: {exc}') from None
        if v['mode'] == 'hold':
            self.runtime.set_mode('hold')

    def _subscribe_references(self, v):
        if v['space'] == 'joint':
            self.create_subscription(JointState, 'reference/joint_velocity', self.on_joint_ref,
                                     REFERENCE_QOS)
            self.create_subscription(Float64MultiArray, 'reference/joint_velocity_array',
                                     self.on_joint_array_ref, REFERENCE_QOS)
        elif v['reference_stamped']:
            self.create_subscription(TwistStamped, 'reference/twist', self.on_twist_stamped,
                                     REFERENCE_QOS)
        else:
            self.create_subscription(Twist, 'reference/twist', self.on_twist, REFERENCE_QOS)

    # ----------------------------------------------------------------- state and ticks
    @guarded
    def on_robot_error(self, msg):
        was = self.runtime.robot_error
        self.runtime.set_robot_error(msg.data)
        if msg.data and not was:
            self.get_logger().error(f'robot aborted ({msg.data}): holding the law at a fresh state, '
                                    'sending the safe torque until it recovers')
        elif was and not msg.data:
            self.get_logger().info(f'robot recovered from {was}: control restarts from rest')

    @guarded
    def on_state(self, msg):
        try:
            q, dq = joint_state_by_name(msg.name, msg.position, msg.velocity,
                                         self.joint_names.names)
        except InputError as exc:
            self.get_logger().error(f'joint state ignored: {exc}', throttle_duration_sec=1.0)
            return
        if self.lockstep:
            if not self._state_source_listens():
                return  # the bridge re-sends this state until a command comes
            t = stamp_to_sec(msg.header.stamp)
            if not self.clock.admit_state(t):
                return  # a repeated state (the bridge re-sends while it waits) counts once
        else:
            t = time.monotonic()
        try:
            self.runtime.on_state(t, q, dq)
        except InputError as exc:
            self.get_logger().error(f'joint state ignored: {exc}', throttle_duration_sec=1.0)
            return
        if self.lockstep:
            self.clock.state_used(t)
            self._try_lockstep_tick()
        elif self.clock.state_due(t):
            self._tick(t)

    def _state_source_listens(self):
        """Lockstep: whether a node that publishes the states also subscribes the commands, as
        this node's graph sees it (the command writer is then matched to that reader).

        A command sent before the bridge's reader is matched is lost, and the bridge, re-sending
        the state it waits on, would get none: each state counts once. So no state is taken before
        then.
        """
        if not self._bridge_listens:
            def nodes(infos):
                return {(i.node_namespace, i.node_name) for i in infos
                        if not i.node_name.startswith('_NODE_NAME_UNKNOWN')}
            sources = nodes(self.get_publishers_info_by_topic(self.sub_state.topic_name))
            readers = nodes(self.get_subscriptions_info_by_topic(self.pub_cmd.topic_name))
            self._bridge_listens = bool(sources & readers)
        return self._bridge_listens

    def _try_lockstep_tick(self):
        t = self.clock.take_tick()
        if t is not None:
            self._tick(t)

    @guarded
    def on_timer(self):
        """Wall-clock fallback: keeps the rate (and gives the safe torque) when states stop."""
        if self.runtime.counts['states'] == 0:
            return  # nothing measured yet: no command, so the robot's comm watchdog is not armed
        now = time.monotonic()
        if self.clock.timer_due(now):
            self._tick(now)

    def _tick(self, t):
        if self.loader is not None and self.loader.busy:
            for result in self.loader.poll():
                self._take_load(result)
        tau = self.runtime.tick(t)
        if not self.lockstep and time.monotonic() - t > self.runtime.config.stall_timeout:
            # The loop was descheduled between its tick and the publication: what the tick
            # computed is stale by now, and the next tick restarts the law (a stall).
            self.runtime.counts['stalls'] += 1
            self.runtime.mark_stalled()
            tau = self.runtime.safe_torque()
        self._publish(tau)

    def _publish(self, tau):
        with self._publish_lock:
            self.pub_cmd.publish(Float64MultiArray(data=tau.tolist()))
            now = time.monotonic()
            if self._last_publish_wall is not None:
                self.command_gap_max = max(self.command_gap_max, now - self._last_publish_wall)
            self._last_publish_wall = now
            self.published += 1
        if self.runtime.state_timed_out and not self._warned_timeout:
            self.get_logger().warn('joint state timed out: sending the safe (damping) torque')
        self._warned_timeout = self.runtime.state_timed_out

    def _publish_safe(self):
        """The safe torque of the newest state (after a failed callback; nothing before a state)."""
        if self.runtime.counts['states']:
            self._publish(self.runtime.safe_torque())

    def _watch_loop(self):
        """Watchdog thread: when the loop published nothing for ``stall_timeout`` (a callback stuck,
        the loop descheduled), send the safe torque instead of letting the last command stand."""
        bound = self.runtime.config.stall_timeout
        while self.context.ok() and not self._stopping:
            time.sleep(bound / 2)
            last = self._last_publish_wall
            if last is not None and time.monotonic() - last > bound and not self._stopping:
                self.stall_commands += 1
                try:
                    self._publish(self.runtime.safe_torque())
                except Exception:  # noqa: BLE001 - the node is shutting down under the thread
                    return

    # ----------------------------------------------------------------- references
    def _ref_time(self, stamp):
        """Reference time on the runtime's clock, from the message stamp [s] (0 or None: unstamped)."""
        return self.clock.reference_time(stamp) if self.lockstep else time.monotonic()

    def _reference(self, stamp, apply):
        counts = self.runtime.counts
        refused = counts['reference_refused']
        try:
            apply()
        except InputError as exc:
            # Refused (not physical: non-finite, beyond reference_limit, a joint named twice; or
            # older than the reference in force, a late copy): without side effects, so the last
            # valid reference holds and the lockstep gate keeps waiting for the reference of its
            # own tick. Counted once, also when refused before the runtime saw it (a joint name
            # that is none of this arm's).
            counts['reference_refused'] = max(counts['reference_refused'], refused + 1)
            self.get_logger().error(f'reference refused, the last valid one holds: {exc}',
                                    throttle_duration_sec=1.0)
            return
        if self.lockstep:
            self.clock.reference_accepted(stamp)
            self._try_lockstep_tick()

    @guarded
    def on_joint_ref(self, msg):
        stamp = stamp_to_sec(msg.header.stamp)
        t = self._ref_time(stamp)
        self._reference(stamp, lambda: self.runtime.on_joint_reference(
            t, self.joint_names.inward(msg.name), np.array(msg.velocity)))

    @guarded
    def on_joint_array_ref(self, msg):
        t = self._ref_time(None)
        self._reference(None, lambda: self.runtime.on_joint_reference(t, None, np.array(msg.data)))

    @guarded
    def on_twist_stamped(self, msg):
        stamp = stamp_to_sec(msg.header.stamp)
        t = self._ref_time(stamp)
        lin = msg.twist.linear
        self._reference(stamp, lambda: self.runtime.on_twist_reference(t, [lin.x, lin.y, lin.z]))

    @guarded
    def on_twist(self, msg):
        t = self._ref_time(None)
        lin = msg.linear
        self._reference(None, lambda: self.runtime.on_twist_reference(t, [lin.x, lin.y, lin.z]))

    # ----------------------------------------------------------------- hot swap and parameters
    @guarded
    def on_update(self, data):
        """A serialized ``controller/update`` message in lockstep: refused when over the size
        bound, else decoded, read and certified inline (in realtime the loader's worker
        receives the updates, and `_take_load` takes its results)."""
        try:
            check_update_size(len(data))
        except InputError as exc:
            self.updates_too_large += 1
            self.runtime.counts['rejected_loads'] += 1
            self.get_logger().error(f'controller update refused, keeping the current controller: '
                                    f'{exc}')
            return
        try:
            spec = load_controller_message(data)
            self.runtime.swap(spec)
        except IfirError as exc:
            self.get_logger().error(f'controller update refused, keeping the current controller: {exc}')
            return
        self.get_logger().info(f'hot-swapped to a new {spec.kind} controller (order {spec.order})')

    def _take_load(self, result):
        """Swap in a finished load at this tick, or log why it was refused (old controller stays)."""
        source, name, old = result.tag
        if source == 'update':
            self.get_logger().info('controller update received by the loader worker')
            self.updates_too_large += int(result.too_large)
        try:
            if result.spec is None:
                raise InputError('controller', result.why)
            self.runtime.swap_certified(result.spec, result.passive, result.why)
            if source == 'mode':
                self.runtime.set_mode(name)
        except IfirError as exc:
            self.runtime.counts['rejected_loads'] += int(result.spec is None)
            self.get_logger().error(f'controller {source} refused, keeping the current controller: '
                                    f'{exc}')
            if source in ('param', 'mode'):
                self._revert(name if source == 'param' else 'mode', old)
            return
        spec = result.spec
        self.get_logger().info(f'hot-swapped to a new {spec.kind} controller (order {spec.order}) '
                               f'from {source}')

    def _revert(self, name, old):
        """Set a parameter whose load was refused back to the value in force."""
        self._reverting = True
        try:
            self.set_parameters([Parameter(name, value=old)])
        finally:
            self._reverting = False
        self.values[name] = old

    def _apply_param(self, name, value):
        if self._reverting:
            return
        if name not in _DYNAMIC:
            raise InputError(name, 'read-only at run time')
        if self.loader is not None:
            self._apply_param_async(name, value)
        else:
            self._apply_param_now(name, value)
        self.values[name] = value

    def _needs_load(self, mode):
        return mode != 'hold' and (self.runtime.spec is None or self.runtime.spec.kind != mode)

    def _mode_path(self, mode):
        """The file a switch to ``mode`` loads, checked (refused naming ``mode`` and its file)."""
        path = self._controller_path(self.values, mode)
        if not path:
            raise InputError('mode', f'no {mode} controller file configured')
        try:
            check_controller_path(path, 'mode')
        except InputError as exc:
            field = self._path_param(self.values, mode)
            raise InputError('mode', f'{field}: {exc.message}') from None
        return path

    def _apply_param_async(self, name, value):
        old = self.values[name]
        if name == 'mode':
            if self._needs_load(value):
                self.loader.submit(self._mode_path(value), ('mode', value, old))
                return
            self.runtime.set_mode(value)
        elif value:
            # Refused at the set (the parameter keeps naming the running file): a FIFO or a
            # device would never finish loading.
            check_controller_path(value, name)
            self.loader.submit(value, ('param', name, old))
            self.get_logger().info(f'{name} set: loading {value} off the control path')

    def _apply_param_now(self, name, value):
        if name == 'mode':
            if self._needs_load(value):
                self.runtime.swap(load_controller(self._mode_path(value)))
            self.runtime.set_mode(value)
        elif value:
            check_controller_path(value, name)
            self.runtime.swap(load_controller(value))
            self.get_logger().info(f'hot-swapped to {value}')

    def destroy_node(self):
        self._stopping = True
        if self._watchdog is not None:
            self._watchdog.join(1.0)
        if self.loader is not None:
            self.loader.close()
        counts = self.runtime.counts
        self.get_logger().info(f"controller stopped: {self.published} commands published, "
                               f"{counts['states']} states received, {counts['ticks']} ticks")
        super().destroy_node()

    @guarded
    def publish_diagnostics(self):
        d = self.runtime.diagnostics()
        counts = d.pop('counts')
        faults = d.pop('faults')
        d.update({f'count_{k}': v for k, v in counts.items()})
        d['faults'] = '; '.join(faults)
        d['commands_published'] = self.published
        d['callback_errors'] = self.callback_errors
        d['stall_commands'] = self.stall_commands
        d['loads_pending'] = int(self.loader is not None and self.loader.busy)
        d['loads_timed_out'] = self.loader.timed_out if self.loader is not None else 0
        d['updates_too_large'] = self.updates_too_large
        # Per diagnostics window: the longest CPU time of one callback of the loop thread and the
        # longest wall time between two commands [s].
        d['callback_cpu_max'], self.callback_cpu_max = self.callback_cpu_max, 0.0
        d['command_gap_max'], self.command_gap_max = self.command_gap_max, 0.0
        level = DiagnosticStatus.OK
        message = 'ok'
        if d['robot_error']:
            level, message = DiagnosticStatus.ERROR, f"robot aborted: {d['robot_error']}"
        elif d['state_timed_out']:
            level, message = DiagnosticStatus.ERROR, 'joint state timeout: safe torque'
        elif faults:
            level, message = DiagnosticStatus.WARN, faults[-1]
        self.pub_diag.publish(diagnostic_array(self, 'controller', d, level, message))


def main(args=None):
    run_node(ControllerNode, args)


if __name__ == '__main__':
    main()
