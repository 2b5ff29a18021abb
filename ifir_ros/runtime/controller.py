# controller.py - the velocity controller runtime driven by the controller node and the embedded runner
"""Velocity controller runtime: references, state averaging, tasks, hot swap, safety and diagnostics.

`VelocityControllerRuntime` is a plain object: the controller node converts messages to arrays and
calls `on_state` (1 kHz), `on_joint_reference` / `on_twist_reference` and `tick` (at ``rate_hz``);
the embedded runner calls the very same methods in lockstep with the simulator. Nothing here
imports rclpy or mujoco.

Torque layout: ``tau (7,)`` joint torque without gravity [Nm], joints ``fr3_joint1..7``.
"""
from dataclasses import dataclass, field
import importlib

import numpy as np

from ifir_ros.core.errors import InputError, NotPassiveError
from ifir_ros.core.robot.kinematics import DDQ_MAX, DQ_MAX
# The pose task is pure math shared with the probe and the prediction; its names stay importable here.
from ifir_ros.core.robot.pose_task import TASK_GAIN_DEFAULTS, TaskGains, orientation_error, pose_task_torque
from ifir_ros.core.validation import broadcast_vector, positive

__all__ = ['ControllerConfig', 'VelocityControllerRuntime', 'TaskGains', 'pose_task_torque',
           'orientation_error', 'load_kinematics', 'joint_state_by_name']

SPACES = ('joint', 'cartesian')
MODES = ('ifir', 'pid', 'hold')
# Default joint reference_limit as a fraction of the FR3 velocity limit DQ_MAX: a tracking law
# overshoots its reference a little, and the limit must stay well clear of the robot's abort.
REFERENCE_LIMIT_FRACTION = 0.5
# FR3 translational acceleration limit [m/s^2] (libfranka's Cartesian limit rate).
CARTESIAN_DDX_MAX = 9.0


def load_kinematics(kinematics=None):
    """Return the kinematics provider (module-like: forward_kinematics, jacobian, limits).

    Parameters
    ----------
    kinematics : module or object, optional
        Anything with ``forward_kinematics(q) -> (4, 4)``, ``jacobian(q) -> (6, 7)``, ``JOINT_NAMES``,
        ``Q_MIN``, ``Q_MAX``, ``DQ_MAX``, ``TAU_MAX``. Default: ``ifir_ros.core.robot.kinematics``.
    """
    if kinematics is not None:
        return kinematics
    return importlib.import_module('ifir_ros.core.robot.kinematics')


def joint_state_by_name(names, position, velocity, joint_names):
    """Positions and velocities of a JointState in ``joint_names`` order.

    Parameters
    ----------
    names : sequence of str
        The message's ``name`` field; empty means the values are already in ``joint_names`` order.
        Extra names (e.g. gripper fingers) are ignored; every one of ``joint_names`` must appear.
    position, velocity : sequence of float
        One value per name [rad], [rad/s].
    joint_names : sequence of str
        The order wanted (fr3_joint1..7).

    Returns
    -------
    q, dq : (len(joint_names),) ndarray

    Raises
    ------
    InputError
        ``position`` / ``velocity`` for a length that does not match, ``name`` for a missing or
        repeated joint.
    """
    names = list(names)
    n = len(names) if names else len(joint_names)
    for field_name, values in (('position', position), ('velocity', velocity)):
        if len(values) != n:
            raise InputError(field_name, f'{len(values)} values for {n} joints')
    q, dq = np.asarray(position, dtype=float), np.asarray(velocity, dtype=float)
    if not names or names == list(joint_names):
        return q, dq
    if len(set(names)) != len(names):
        raise InputError('name', f'repeated joint names {names}')
    missing = [j for j in joint_names if j not in names]
    if missing:
        raise InputError('name', f'joint state misses {missing}')
    order = [names.index(j) for j in joint_names]
    return q[order], dq[order]






@dataclass(frozen=True)
class ControllerConfig:
    """Validated configuration of `VelocityControllerRuntime` (errors name the field).

    The defaults below are the controller node's parameter defaults too: ``CONTROLLER_SCHEMA``
    (``ifir_ros.params.nodes``) reads them from these fields.

    Attributes
    ----------
    space : {'joint', 'cartesian'}
    joints : tuple of str
        Joints controlled in joint space (the others hold their first measured pose by PD).
    rate_hz : float
        Controller rate [Hz]; a loaded file must have ts == 1/rate_hz.
    mode : {'ifir', 'pid', 'hold'}
    allow_non_passive : bool
        Accept a controller whose passivity certificate fails.
    reference_timeout, state_timeout : float
        [s] A reference older than this is replaced by zero; state older than this gives the safe
        torque -safe_damping * dq.
    posture_kp, posture_kd : (7,) array_like
        Joint PD posture gains [Nm/rad], [Nm s/rad] for the joints not controlled (and 'hold').
    safe_damping : (7,) array_like, optional
        Damping of the safe torque [Nm s/rad]; default posture_kd.
    orientation_kp, orientation_kd : (3,) array_like
        Cartesian orientation task [Nm/rad], [Nm s/rad].
    nullspace_kp, nullspace_kd : (7,) array_like
        Cartesian null-space task (kp = 0: damping only).
    reference_limit : (7,) array_like
        [rad/s] A joint reference beyond this (per joint, for the controlled joints) is not
        physical: it is refused, counted (``reference_refused``) and the last valid reference holds.
        Default ``REFERENCE_LIMIT_FRACTION * DQ_MAX`` (half the FR3 velocity limits); at most DQ_MAX.
    cartesian_speed_max : float
        [m/s] The Cartesian reference_limit: a twist whose linear speed exceeds it is refused like
        a joint reference beyond reference_limit (FR3 limit 3.0).
    reference_rate_limit : bool
        Rate-limit the reference the law sees, per tick, by the acceleration limits below (as
        libfranka's limitRate does for velocity commands), so that no valid reference, however
        abrupt, drives the arm past its velocity limit. Off only to evaluate a true step.
    reference_accel_limit : (7,) array_like
        [rad/s^2] Joint reference acceleration limit; default DDQ_MAX (10, the FR3's).
    cartesian_accel_limit : float
        [m/s^2] Cartesian reference acceleration limit, on the norm of the change of the linear
        velocity reference; default 9 (the FR3's translational limit).
    tau_max : (7,) array_like, optional
        Torque saturation [Nm]; default TAU_MAX.
    energy_bound : float
        [J] If the energy supplied to the controller, -sum u.e.ts, exceeds it: fall back to 'hold'.
    resume_ramp : float
        [s] Whenever the law restarts from a fresh state (after an abort's recovery, a state gap or
        a stall) the reference it sees ramps from the measured velocity to the reference in this
        time: a PI-like law stepped from rest overshoots through its zero, a ramp does not.
    stall_timeout : float
        [s] A tick this much later than the previous one means the loop itself stalled (the robot
        held the last command meanwhile): that tick gives the safe torque and the controller
        restarts from a fresh state, as after a state gap.
    swap_bleed_tau : float
        [s] Same-kind swaps and kind changes are both bumpless; after a kind change to a law
        without integral action the absorbed offset bleeds out with this time constant.
    diagnostics_window : int
        Number of ticks in the rate / jitter / latency statistics.
    """

    space: str = 'joint'
    joints: tuple = ('fr3_joint7',)
    rate_hz: float = 200.0
    mode: str = 'ifir'
    allow_non_passive: bool = False
    reference_timeout: float = 0.5
    state_timeout: float = 0.01
    posture_kp: tuple = (600.0, 600.0, 600.0, 600.0, 250.0, 150.0, 50.0)
    posture_kd: tuple = (50.0, 50.0, 50.0, 50.0, 30.0, 25.0, 5.0)
    safe_damping: tuple = None
    orientation_kp: tuple = TASK_GAIN_DEFAULTS['orientation_kp']
    orientation_kd: tuple = TASK_GAIN_DEFAULTS['orientation_kd']
    nullspace_kp: tuple = TASK_GAIN_DEFAULTS['nullspace_kp']
    nullspace_kd: tuple = TASK_GAIN_DEFAULTS['nullspace_kd']
    reference_limit: tuple = tuple(float(REFERENCE_LIMIT_FRACTION * v) for v in DQ_MAX)
    cartesian_speed_max: float = 1.0
    reference_rate_limit: bool = True
    reference_accel_limit: tuple = (DDQ_MAX,) * 7
    cartesian_accel_limit: float = CARTESIAN_DDX_MAX
    tau_max: tuple = None
    energy_bound: float = 50.0
    stall_timeout: float = 0.05
    resume_ramp: float = 0.5
    swap_bleed_tau: float = 0.5
    diagnostics_window: int = 1000
    kinematics: object = field(default=None, repr=False, compare=False)

    def __post_init__(self):
        kin = load_kinematics(self.kinematics)
        names = tuple(kin.JOINT_NAMES)
        if self.space not in SPACES:
            raise InputError('space', f'expected one of {SPACES}, got {self.space!r}')
        if self.mode not in MODES:
            raise InputError('mode', f'expected one of {MODES}, got {self.mode!r}')
        joints = (self.joints,) if isinstance(self.joints, str) else tuple(self.joints)
        if not joints or len(set(joints)) != len(joints):
            raise InputError('joints', f'expected distinct joint names, got {joints!r}')
        for j in joints:
            if j not in names:
                raise InputError('joints', f'unknown joint {j!r}; known: {names}')
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731 (frozen dataclass)
        set_('joints', joints)
        set_('kinematics', kin)
        for key in ('rate_hz', 'reference_timeout', 'state_timeout', 'cartesian_speed_max',
                    'cartesian_accel_limit', 'energy_bound', 'stall_timeout', 'resume_ramp',
                    'swap_bleed_tau'):
            set_(key, positive(key, getattr(self, key)))
        if not isinstance(self.diagnostics_window, (int, np.integer)) or self.diagnostics_window < 2:
            raise InputError('diagnostics_window', 'must be an integer >= 2')
        for key in ('allow_non_passive', 'reference_rate_limit'):
            if not isinstance(getattr(self, key), (bool, np.bool_)):
                raise InputError(key, 'must be a bool')
        defaults = {'safe_damping': self.posture_kd, 'tau_max': kin.TAU_MAX}
        for key, n in (('posture_kp', 7), ('posture_kd', 7), ('safe_damping', 7),
                       ('orientation_kp', 3), ('orientation_kd', 3), ('nullspace_kp', 7),
                       ('nullspace_kd', 7), ('reference_limit', 7), ('reference_accel_limit', 7),
                       ('tau_max', 7)):
            value = getattr(self, key)
            value = defaults[key] if value is None else value
            set_(key, broadcast_vector(key, value, n))
        for key in ('tau_max', 'reference_limit', 'reference_accel_limit'):
            if np.any(getattr(self, key) <= 0):
                raise InputError(key, 'must be > 0')
        if np.any(self.reference_limit > np.asarray(kin.DQ_MAX)):
            raise InputError('reference_limit', f'must be at most the velocity limits DQ_MAX '
                             f'{list(kin.DQ_MAX)} rad/s')

    @property
    def ts(self):
        """Controller period 1/rate_hz [s]."""
        return 1.0 / self.rate_hz

    @property
    def joint_indices(self):
        """Indices (into fr3_joint1..7) of the controlled joints, in config order."""
        names = list(self.kinematics.JOINT_NAMES)
        return np.array([names.index(j) for j in self.joints], dtype=int)

    @property
    def task_gains(self):
        """The orientation / null-space gains as a `TaskGains`."""
        return TaskGains(self.orientation_kp, self.orientation_kd, self.nullspace_kp,
                         self.nullspace_kd)


def check_passivity(spec, certify=None):
    """Re-check a controller spec's passivity from its coefficients; return (certified, reason).

    Uses ``ifir_ros.core.passivity.controller_certificate.verify_controller`` (the one passivity check of the package) at
    the file's recorded grid resolution or 2^16, whichever is finer: the file's own verdict is
    never trusted, only its resolution. ``certify`` overrides the check (tests).
    """
    if certify is not None and spec.kind == 'ifir':
        cert = certify(spec.H, spec.Gamma)
    else:
        from ifir_ros.core.passivity.controller_certificate import verify_controller
        grid = int((spec.passivity or {}).get('grid') or 0)
        cert = verify_controller(spec, grid=min(max(grid, 2 ** 16), 2 ** 21))
    if not cert.certified:
        return False, (f'passivity certificate fails: min eig F = {cert.min_eig_F:.3g}, '
                       f'bound on [0, pi] = {cert.bound:.3g}')
    return True, ''


class _RateStats:
    """Ring buffers of tick periods and latencies for diagnostics."""

    def __init__(self, window):
        self.periods = np.full(window, np.nan)
        self.latencies = np.full(window, np.nan)
        self.i = 0
        self.last_t = None

    def add(self, t, latency):
        k = self.i % self.periods.size
        self.periods[k] = np.nan if self.last_t is None else t - self.last_t
        self.latencies[k] = latency
        self.last_t = t
        self.i += 1


class VelocityControllerRuntime:
    """Velocity control of the FR3 by an iFIR or PID law, joint or Cartesian space.

    Parameters
    ----------
    config : ControllerConfig
    controller_factory : callable, optional
        ``spec -> controller`` (objects with step/reset/swap); default
        ``ifir_ros.core.controllers.spec.make_controller``.
    certify : callable, optional
        ``(H, Gamma) -> Certificate``; default ``ifir_ros.core.passivity.certificate.certify``.
    """

    def __init__(self, config, controller_factory=None, certify=None):
        if not isinstance(config, ControllerConfig):
            raise InputError('config', 'expected a ControllerConfig')
        self.config = config
        self.kin = config.kinematics
        self._factory = controller_factory
        self._certify = certify
        self._idx = config.joint_indices
        self.nc = len(self._idx) if config.space == 'joint' else 3
        self.mode = config.mode
        self.controller = None
        self.spec = None
        self._stats = _RateStats(config.diagnostics_window)
        self.faults = []
        self.counts = {k: 0 for k in ('ticks', 'states', 'references', 'reference_refused',
                                      'reference_rate_limited', 'reference_timeouts',
                                      'state_timeouts', 'swaps',
                                      'rejected_loads', 'saturated', 'stalls',
                                      'robot_aborts')}
        self.energy = 0.0
        self.robot_error = None
        self._reset_signals()

    # ----------------------------------------------------------------- state and references
    def _reset_signals(self):
        self._q = None
        self._dq = None
        self._t_state = None
        self._dq_sum = np.zeros(7)
        self._n_avg = 0
        self._dq_avg = np.zeros(7)
        self._q0 = None
        self._R0 = None
        self._q_hold = None
        self._r = np.zeros(self.nc)
        self._t_ref = None
        self._stale = False
        self._ref_timed_out = False
        self._fresh_history()
        self._offset_decays = False
        self._ramp = False
        self.last_u = np.zeros(self.nc)
        self.last_e = np.zeros(self.nc)
        self.last_y = np.zeros(self.nc)
        self.last_r = np.zeros(self.nc)
        self.last_tau = np.zeros(7)
        self.state_timed_out = False

    def on_state(self, t, q, dq):
        """Take one measured joint state (1 kHz). q [rad], dq [rad/s], shape (7,) each."""
        q = np.asarray(q, dtype=float).reshape(-1)
        dq = np.asarray(dq, dtype=float).reshape(-1)
        if q.size != 7 or dq.size != 7:
            raise InputError('state', f'expected 7 positions and velocities, got {q.size}, {dq.size}')
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(dq))):
            raise InputError('state', 'non-finite joint state')
        if self._t_state is not None and float(t) < self._t_state:
            # An older sample than the one in use would make the averaged velocity go back in time.
            raise InputError('stamp', f'state at {float(t)} s is older than the last ({self._t_state} s)')
        self._q, self._dq, self._t_state = q, dq, float(t)
        self._dq_sum += dq
        self._n_avg += 1
        self.counts['states'] += 1
        if self._q0 is None:
            self._capture_pose(q)

    def _capture_pose(self, q):
        self._q0 = q.copy()
        self._q_hold = q.copy()
        self._R0 = np.asarray(self.kin.forward_kinematics(q))[:3, :3].copy()

    def on_joint_reference(self, t, names, velocities):
        """Set the joint velocity reference [rad/s].

        Parameters
        ----------
        t : float
            Receive time [s].
        names : sequence of str or None
            Joint names of ``velocities`` (any order, JointState style, each at most once); None:
            ``velocities`` is in config ``joints`` order (Float64MultiArray style). Known joints
            that are not controlled are ignored; controlled joints not named keep zero.
        velocities : (n,) array_like

        Raises
        ------
        InputError
            The reference is refused (counted in ``reference_refused``; the last valid one holds):
            ``velocity`` for a non-finite value, a wrong count or a value beyond
            ``reference_limit``, ``name`` for an unknown or repeated joint, ``stamp`` for one
            older than the reference in force.
        """
        self._refusing(lambda: self._set_reference(t, self._joint_values(names, velocities)))

    def _joint_values(self, names, velocities):
        if self.config.space != 'joint':
            raise InputError('reference', 'joint velocity reference given to a Cartesian controller')
        v = np.asarray(velocities, dtype=float).reshape(-1)
        if not np.all(np.isfinite(v)):
            raise InputError('velocity', 'non-finite reference')
        r = np.zeros(self.nc)
        if names is None or len(names) == 0:
            if v.size != self.nc:
                raise InputError('velocity', f'expected {self.nc} values, got {v.size}')
            r = v.copy()
        else:
            if len(names) != v.size:
                raise InputError('velocity', f'{len(names)} names but {v.size} velocities')
            names = list(names)
            repeated = sorted({n for n in names if names.count(n) > 1})
            if repeated:
                raise InputError('name', f'joint names repeated in one reference: {repeated}')
            known = list(self.kin.JOINT_NAMES)
            for name, value in zip(names, v):
                if name not in known:
                    raise InputError('name', f'unknown joint {name!r}')
                if name in self.config.joints:
                    r[self.config.joints.index(name)] = value
        lim = self.config.reference_limit[self._idx]
        beyond = np.abs(r) > lim
        if np.any(beyond):
            j = int(np.argmax(beyond))
            raise InputError('velocity', f'{r[j]:.6g} rad/s for {self.config.joints[j]} is beyond '
                             f'its reference_limit {lim[j]:g} rad/s: refused, the last valid '
                             'reference holds')
        return r

    def on_twist_reference(self, t, v):
        """Set the Cartesian linear velocity reference v (3,) [m/s], base frame.

        Raises
        ------
        InputError
            The twist is refused (counted in ``reference_refused``; the last valid one holds):
            ``twist`` for a wrong size, a non-finite value or a speed beyond
            ``cartesian_speed_max``, ``reference`` on a joint-space controller, ``stamp`` for one
            older than the reference in force.
        """
        self._refusing(lambda: self._set_reference(t, self._twist_values(v)))

    def _twist_values(self, v):
        if self.config.space != 'cartesian':
            raise InputError('reference', 'twist reference given to a joint-space controller')
        v = np.asarray(v, dtype=float).reshape(-1)
        if v.size != 3 or not np.all(np.isfinite(v)):
            raise InputError('twist', f'expected 3 finite values, got {v!r}')
        vmax = self.config.cartesian_speed_max
        # Scaled by the largest component: the plain norm of values near 1e308 overflows.
        peak = float(np.max(np.abs(v)))
        speed = peak * float(np.linalg.norm(v / peak)) if peak > 0 else 0.0
        if speed > vmax:
            raise InputError('twist', f'speed {speed:.6g} m/s is beyond cartesian_speed_max '
                             f'{vmax:g} m/s: refused, the last valid reference holds')
        return v.copy()

    def _refusing(self, accept):
        """Run ``accept()``; a reference it refuses (InputError) is counted, then re-raised."""
        try:
            accept()
        except InputError:
            self.counts['reference_refused'] += 1
            raise

    def _set_reference(self, t, r):
        if self._t_ref is not None and float(t) < self._t_ref:
            # A late, out-of-order reference must not replace a newer one.
            raise InputError('stamp', f'reference at {float(t)} s is older than the last '
                             f'({self._t_ref} s)')
        self._r = r
        self._t_ref = float(t)
        self._ref_timed_out = False
        self.counts['references'] += 1

    def reference(self, t):
        """The reference in force at time t, (nc,) (zero after reference_timeout)."""
        if self._t_ref is None or t - self._t_ref > self.config.reference_timeout:
            if self._t_ref is not None and not self._ref_timed_out:
                self._ref_timed_out = True
                self.counts['reference_timeouts'] += 1
            return np.zeros(self.nc)
        return self._r

    # ----------------------------------------------------------------- controller loading
    def _make(self, spec):
        if self._factory is None:
            self._factory = importlib.import_module('ifir_ros.core.controllers.spec').make_controller
        return self._factory(spec)

    def _check(self, spec):
        self._check_fits(spec)
        self._accept_certificate(*check_passivity(spec, self._certify))

    def _check_fits(self, spec):
        if spec.kind not in ('ifir', 'pid'):
            raise InputError('kind', f'expected ifir or pid, got {spec.kind!r}')
        if abs(float(spec.ts) - self.config.ts) > 1e-9 * self.config.ts:
            raise InputError('ts', f'controller file has ts = {spec.ts} s but the controller runs at '
                             f'{self.config.rate_hz} Hz (ts = {self.config.ts} s); retrain or change '
                             'rate_hz')
        if int(spec.nc) != self.nc:
            raise InputError('nc', f'controller has nc = {spec.nc}, this {self.config.space} '
                             f'controller needs {self.nc}')

    def _accept_certificate(self, ok, why):
        if not ok and not self.config.allow_non_passive:
            self.counts['rejected_loads'] += 1
            raise NotPassiveError(f'refusing controller: {why} (set allow_non_passive to override)')
        self.passive = ok

    def load(self, spec):
        """Load a controller spec (fresh state). Raises NotPassiveError or InputError (ts, nc, kind)."""
        self._check(spec)
        self.controller = self._make(spec)
        self.spec = spec
        self._fresh_history()
        if self.mode == 'hold':
            return
        self.mode = spec.kind

    def swap(self, spec):
        """Hot swap to a new spec, bumpless: the next torque differs only by the new law's increment.

        Same kind: the controller's own bumpless ``swap``. Kind change: a new controller is primed
        on the recent error history and the difference to the last output is absorbed as an
        integral-like offset (constant if the new law integrates, else bled out by swap_bleed_tau).
        """
        self._check(spec)
        self._install(spec)

    def swap_certified(self, spec, passive, why=''):
        """`swap` with the passivity verdict already computed (off the control path, from the
        spec's coefficients by `check_passivity`); only the cheap checks run here."""
        self._check_fits(spec)
        self._accept_certificate(passive, why)
        self._install(spec)

    def _install(self, spec):
        if self.controller is None:
            self.controller = self._make(spec)
            self.spec = spec
            self._fresh_history()
            if self.mode != 'hold':
                self.mode = spec.kind
            return
        if spec.kind == self.spec.kind:
            if spec.kind == 'ifir':
                self.controller.swap(spec.H, spec.Gamma)
            else:
                self.controller.swap(spec.kp, spec.ki, spec.kd)
        else:
            new = self._make(spec)
            u_new = np.zeros(self.nc)
            for e in self._e_hist:
                u_new = np.asarray(new.step(e), dtype=float).reshape(-1)
            self._offset = self.last_u - u_new if self._e_hist else self._offset
            integrates = np.any(np.asarray(spec.Gamma if spec.kind == 'ifir' else spec.ki) != 0)
            self._offset_decays = not integrates
            self.controller = new
        self.spec = spec
        self.counts['swaps'] += 1
        if self.mode != 'hold':
            self.mode = spec.kind

    def set_mode(self, mode):
        """Switch mode; 'ifir'/'pid' need a loaded controller of that kind."""
        if mode not in MODES:
            raise InputError('mode', f'expected one of {MODES}, got {mode!r}')
        if mode != 'hold' and (self.spec is None or self.spec.kind != mode):
            raise InputError('mode', f'no {mode} controller loaded')
        if mode == 'hold' and self.mode != 'hold':
            self._enter_hold()
        elif mode != 'hold' and self.mode == 'hold':
            self.controller.reset()
            self._fresh_history()
        self.mode = mode

    def _enter_hold(self):
        if self._q is not None:
            self._q_hold = self._q.copy()
        if self.controller is not None:
            self.controller.reset()
        self._fresh_history()
        self.mode = 'hold'

    def set_robot_error(self, error):
        """The robot's error state (``franka/error``): a name while it is aborted, '' or None when OK.

        While the robot is aborted it brakes and ignores commands: the controller gives the safe
        torque and its FIR history and integrator stay at zero, so e = r - 0 cannot wind them up.
        When the error clears it starts again from that fresh state (bumpless: the robot also
        restarts from a zero command).
        """
        error = error or None
        if error and not self.robot_error:
            self.counts['robot_aborts'] += 1
            self._fault(f'robot_error: {error}')
            self._restart_law()
        elif self.robot_error and not error:
            self._restart_law()
        self.robot_error = error

    # ----------------------------------------------------------------- the control tick
    def tick(self, t):
        """One controller period at time t [s]; returns the joint torque command tau (7,) [Nm]."""
        t = float(t)
        latency = np.nan if self._t_state is None else t - self._t_state
        stalled = self._stats.last_t is not None and t - self._stats.last_t > self.config.stall_timeout
        self._stats.add(t, latency)
        self.counts['ticks'] += 1
        if self._n_avg:
            self._dq_avg = self._dq_sum / self._n_avg
        self._dq_sum[:] = 0.0
        self._n_avg = 0
        # A stale state is a state timeout whether or not the loop also stalled: the diagnostics
        # report it either way.
        state_stale = self._t_state is None or latency > self.config.state_timeout
        if state_stale:
            self._note_state_timeout()
        if stalled:
            self.counts['stalls'] += 1
            self.mark_stalled()
        if stalled or state_stale or self.robot_error:
            tau = self.safe_torque()
        else:
            if self._stale:
                self._resume()
            tau = self._control(t)
        return self._saturate(tau)

    def mark_stalled(self):
        """The loop stalled after a tick: the next fresh tick restarts the law."""
        self._stale = True

    def _note_state_timeout(self):
        if not self._stale:
            self._stale = True
            self.counts['state_timeouts'] += 1
        self.state_timed_out = True

    def safe_torque(self):
        """-safe_damping * dq of the newest state, (7,) [Nm] (zero before any state)."""
        if self._dq is None:
            return np.zeros(7)
        return -self.config.safe_damping * self._dq

    def _resume(self):
        # Fresh start after a state gap: stale errors must not feed the integrator.
        self._stale = False
        self.state_timed_out = False
        self._restart_law()

    def _restart_law(self):
        if self.controller is not None:
            self.controller.reset()
        self._fresh_history()
        self._ramp = None   # (t0, y0) once the first tick after the restart has run

    def _fresh_history(self):
        """Forget the law's past: the bumpless-swap offset, the error history a kind change
        primes the new law on, and the rate limiter's last reference (it restarts from the
        measured velocity)."""
        self._offset = np.zeros(self.nc)
        self._e_hist = []
        self._r_seen = None

    def _ramped(self, t, r, y):
        """The reference during the `resume_ramp` after a restart of the law."""
        if self._ramp is False:
            return r
        if self._ramp is None:
            self._ramp = (t, y.copy())
        t0, y0 = self._ramp
        a = (t - t0) / self.config.resume_ramp
        if a >= 1.0:
            self._ramp = False
            return r
        return y0 + a * (r - y0)

    def _rate_limited(self, r, y):
        """The reference the law sees: r with its change per tick bounded by the acceleration limit.

        The bound is per tick of the nominal period ts (a late tick only lowers the acceleration).
        The limiter starts from the measured output y whenever the law starts from a fresh state
        (``_r_seen`` None: the first tick, after a restart, leaving hold, a load), so neither a
        step of the reference nor a fresh start jumps; a timed-out reference ramps to its zero.
        Joint space bounds each joint; Cartesian space the norm of the change (its direction kept).
        """
        cfg = self.config
        if not cfg.reference_rate_limit:
            return r
        prev = y if self._r_seen is None else self._r_seen
        step = r - prev
        if cfg.space == 'joint':
            bound = cfg.reference_accel_limit[self._idx] * cfg.ts
            limited = np.abs(step) > bound
            seen = np.where(limited, prev + np.sign(step) * bound, r)
        else:
            bound = cfg.cartesian_accel_limit * cfg.ts
            norm = float(np.linalg.norm(step))
            limited = norm > bound
            seen = prev + step * (bound / norm) if limited else r.copy()
        self.counts['reference_rate_limited'] += int(np.any(limited))
        self._r_seen = seen
        return seen

    def _posture(self, q_ref, mask):
        tau = self.config.posture_kp * (q_ref - self._q) - self.config.posture_kd * self._dq
        return np.where(mask, tau, 0.0)

    def _control(self, t):
        cfg = self.config
        if self.mode == 'hold' or self.controller is None:
            return self._posture(self._q_hold, np.ones(7, bool))
        r = self.reference(t)
        if cfg.space == 'joint':
            y = self._dq_avg[self._idx]
        else:
            J = np.asarray(self.kin.jacobian(self._q))
            y = J[:3] @ self._dq_avg
        r = self._rate_limited(self._ramped(t, r, y), y)
        e = r - y
        u = self._step(r, y, e)
        if self.mode == 'hold':  # the energy monitor tripped inside _step
            return self._posture(self._q_hold, np.ones(7, bool))
        if cfg.space == 'joint':
            mask = np.ones(7, bool)
            mask[self._idx] = False
            tau = self._posture(self._q0, mask)
            tau[self._idx] += u
            return tau
        R = np.asarray(self.kin.forward_kinematics(self._q))[:3, :3]
        return J[:3].T @ u + pose_task_torque(J, R, self._dq, self._q, self._R0, self._q0,
                                              cfg.task_gains)

    def _step(self, r, y, e):
        cfg = self.config
        u = np.asarray(self.controller.step(e), dtype=float).reshape(-1) + self._offset
        if self._offset_decays:
            self._offset *= np.exp(-cfg.ts / cfg.swap_bleed_tau)
        if not np.all(np.isfinite(u)):
            self._fault('non_finite_output')
            self._enter_hold()
            return np.zeros(self.nc)
        self._e_hist.append(e.copy())
        if len(self._e_hist) > self._history_length():
            self._e_hist.pop(0)
        self.energy += float(u @ e) * cfg.ts
        self.last_u, self.last_e, self.last_y, self.last_r = u, e, y, r
        if -self.energy > cfg.energy_bound:
            self._fault(f'energy_bound: energy supplied {self.energy:.3g} J < -{cfg.energy_bound} J')
            self._enter_hold()
        return u

    def _history_length(self):
        m = getattr(self.controller, 'order', None)
        return int(m) if m else 3

    def _fault(self, reason):
        self.faults.append(reason)

    def _saturate(self, tau):
        lim = self.config.tau_max
        if not np.all(np.isfinite(tau)):
            self._fault('non_finite_torque')
            tau = np.zeros(7)
        sat = np.clip(tau, -lim, lim)
        self.counts['saturated'] += int(np.any(sat != tau))
        self.last_tau = sat
        return sat

    # ----------------------------------------------------------------- diagnostics
    def diagnostics(self):
        """Dict of run statistics.

        Keys: rate_hz (achieved, 1/mean period), jitter_p99 [s] (p99 of |period - nominal|),
        latency_mean / latency_p99 [s] (tick time minus the newest state's time), energy [J],
        mode, faults (list of str), state_timed_out, counts (dict).
        """
        periods = self._stats.periods[np.isfinite(self._stats.periods)]
        lat = self._stats.latencies[np.isfinite(self._stats.latencies)]
        rate = 1.0 / periods.mean() if periods.size and periods.mean() > 0 else float('nan')
        jitter = np.percentile(np.abs(periods - self.config.ts), 99) if periods.size else float('nan')
        return {
            'rate_hz': float(rate),
            'jitter_p99': float(jitter),
            'latency_mean': float(lat.mean()) if lat.size else float('nan'),
            'latency_p99': float(np.percentile(lat, 99)) if lat.size else float('nan'),
            'energy': float(self.energy),
            'mode': self.mode,
            'faults': list(self.faults),
            'state_timed_out': bool(self.state_timed_out),
            'robot_error': self.robot_error or '',
            'counts': dict(self.counts),
        }
