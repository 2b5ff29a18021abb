"""Velocity controller runtime: what the law sees, whether it runs, which controller is in it.

`VelocityControllerRuntime` is a plain object: the controller node converts messages to arrays and
calls `on_state` (1 kHz), `on_joint_reference` / `on_twist_reference` and `tick` (at ``rate_hz``);
the embedded runner calls the very same methods in lockstep with the simulator. Nothing here
imports rclpy or mujoco.

The law itself, the mean of the states since the last tick, e = r - y, the controller's step and
the torque it maps to, is ``core/controllers/law.py``'s `VelocityLaw`, which the prediction runs
too. This object decides the rest: the reference the law sees (time-outs, rate limit, resume
ramp), whether it runs (hold; the safe torque on a stale state, a stall or a robot abort; faults),
which controller is in it (load, certified, and bumpless hot swap) and the diagnostics.

Torque layout: ``tau (7,)`` joint torque without gravity [Nm], joints ``fr3_joint1..7``.
"""
import numpy as np

from ifir_ros.core.controllers.law import CartesianOutput, JointOutput, VelocityLaw
from ifir_ros.core.controllers.spec import make_controller
from ifir_ros.core.errors import InputError, NotPassiveError
from ifir_ros.runtime.controller_certify import certify_for_loading
from ifir_ros.runtime.controller_config import MODES, ControllerConfig
from ifir_ros.runtime.controller_diagnostics import TickStatistics

__all__ = ['VelocityControllerRuntime']


class VelocityControllerRuntime:
    """Velocity control of the FR3 by an iFIR or PID law, joint or Cartesian space.

    Parameters
    ----------
    config : ControllerConfig
    controller_factory : callable, optional
        ``spec -> controller`` (objects with step/reset/swap); default
        ``ifir_ros.core.controllers.spec.make_controller``.
    certify : callable, optional
        ``(H, Gamma) -> Certificate`` for an iFIR's passivity; default the package's check
        (`certify_for_loading`).

    Attributes
    ----------
    law : VelocityLaw
        The tick law, with the controller in force (``controller``).
    """

    def __init__(self, config, controller_factory=None, certify=None):
        if not isinstance(config, ControllerConfig):
            raise InputError('config', 'expected a ControllerConfig')
        self.config = config
        self.kin = config.kinematics
        self._factory = make_controller if controller_factory is None else controller_factory
        self._certify = certify
        self._idx = config.joint_indices
        self.nc = len(self._idx) if config.space == 'joint' else 3
        self.mode = config.mode
        self.spec = None
        self._stats = TickStatistics(config.diagnostics_window)
        self.faults = []
        self.counts = {k: 0 for k in ('ticks', 'states', 'references', 'reference_refused',
                                      'reference_rate_limited', 'reference_timeouts',
                                      'state_timeouts', 'swaps',
                                      'rejected_loads', 'saturated', 'stalls',
                                      'robot_aborts')}
        self.energy = 0.0
        self.robot_error = None
        self._reset_signals()

    @property
    def controller(self):
        """The streaming controller in force (None before a load)."""
        return self.law.controller

    # ----------------------------------------------------------------- state and references
    def _reset_signals(self):
        cfg = self.config
        self.law = VelocityLaw(7, self.nc, offset_decay=np.exp(-cfg.ts / cfg.swap_bleed_tau))
        self._joint_output = JointOutput(self._idx) if cfg.space == 'joint' else None
        self._cartesian = None   # the Cartesian output, made at the first state (its pose to hold)
        self._q = None
        self._dq = None
        self._t_state = None
        self._q0 = None
        self._q_hold = None
        self._r = np.zeros(self.nc)
        self._t_ref = None
        self._stale = False
        self._ref_timed_out = False
        self._r_seen = None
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
        self.law.sample(dq)
        self.counts['states'] += 1
        if self._q0 is None:
            self._capture_pose(q)

    def _capture_pose(self, q):
        self._q0 = q.copy()
        self._q_hold = q.copy()
        if self.config.space == 'cartesian':
            self._cartesian = CartesianOutput(self.kin, q, self.config.task_gains)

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
    def load(self, spec):
        """Load a controller spec (fresh state). Raises NotPassiveError or InputError (ts, nc, kind)."""
        self._check(spec)
        self._start_law(spec)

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
        spec's coefficients by `certify_for_loading`); only the cheap checks run here."""
        self._check_fits(spec)
        self._accept_certificate(passive, why)
        self._install(spec)

    def _check(self, spec):
        self._check_fits(spec)
        self._accept_certificate(*certify_for_loading(spec, self._certify))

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

    def _start_law(self, spec):
        """Run ``spec`` from a fresh state (its kind becomes the mode unless holding)."""
        self.law.load(self._factory(spec))
        self._r_seen = None
        self.spec = spec
        if self.mode != 'hold':
            self.mode = spec.kind

    def _install(self, spec):
        if self.controller is None:
            self._start_law(spec)
            return
        if spec.kind == self.spec.kind:
            if spec.kind == 'ifir':
                self.controller.swap(spec.H, spec.Gamma)
            else:
                self.controller.swap(spec.kp, spec.ki, spec.kd)
        else:
            integrates = np.any(np.asarray(spec.Gamma if spec.kind == 'ifir' else spec.ki) != 0)
            self.law.change_kind(self._factory(spec), integrates)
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
            self._fresh_law()
        self.mode = mode

    def _enter_hold(self):
        if self._q is not None:
            self._q_hold = self._q.copy()
        self._fresh_law()
        self.mode = 'hold'

    def _fresh_law(self):
        """Forget the law's past: the controller's state, the bumpless-swap offset and the error
        history a kind change primes the new law on, and the rate limiter's last reference (it
        restarts from the measured velocity)."""
        self.law.reset()
        self._r_seen = None

    # ----------------------------------------------------------------- the control tick
    def tick(self, t):
        """One controller period at time t [s]; returns the joint torque command tau (7,) [Nm]."""
        t = float(t)
        latency = np.nan if self._t_state is None else t - self._t_state
        stalled = self._stats.last_t is not None and t - self._stats.last_t > self.config.stall_timeout
        self._stats.add(t, latency)
        self.counts['ticks'] += 1
        mean_dq = self.law.end_period()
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
            tau = self._control(t, mean_dq)
        return self._saturate(tau)

    def _control(self, t, mean_dq):
        if self.mode == 'hold' or self.controller is None:
            return self._posture(self._q_hold)
        r = self.reference(t)
        if self.config.space == 'joint':
            y = self._joint_output.output(mean_dq)
        else:
            J = self._cartesian.jacobian(self._q)
            y = self._cartesian.output(J, mean_dq)
        r = self._rate_limited(self._ramped(t, r, y), y)
        u = self._run_law(r, y)
        if self.mode == 'hold':  # the law tripped a fault
            return self._posture(self._q_hold)
        if self.config.space == 'joint':
            return self._joint_output.torque(u, self._posture(self._q0))
        return self._cartesian.torque(u, J, self._q, self._dq)

    def _run_law(self, r, y):
        """The law's u on (r, y), its energy counted; a non-finite u or the energy bound trips it."""
        cfg = self.config
        u, e = self.law.step(r, y)
        if not np.all(np.isfinite(u)):
            self._trip('non_finite_output')
            return np.zeros(self.nc)
        self.energy += float(u @ e) * cfg.ts
        self.last_u, self.last_e, self.last_y, self.last_r = u, e, y, r
        if -self.energy > cfg.energy_bound:
            self._trip(f'energy_bound: energy supplied {self.energy:.3g} J < -{cfg.energy_bound} J')
        return u

    def _posture(self, q_ref):
        """The joint PD that holds q_ref, (7,) [Nm]."""
        return self.config.posture_kp * (q_ref - self._q) - self.config.posture_kd * self._dq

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

    # ----------------------------------------------------------------- faults and the safe torque
    # A stale state, a stalled loop or a robot abort gives the safe torque for that tick and
    # restarts the law from a fresh state once the cause is gone; a law whose output is not finite
    # or that supplied more than energy_bound trips to 'hold'; a torque that is not finite is
    # replaced by zero. Every fault is named in ``faults``.
    def safe_torque(self):
        """-safe_damping * dq of the newest state, (7,) [Nm] (zero before any state)."""
        if self._dq is None:
            return np.zeros(7)
        return -self.config.safe_damping * self._dq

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

    def mark_stalled(self):
        """The loop stalled after a tick: the next fresh tick restarts the law."""
        self._stale = True

    def _note_state_timeout(self):
        if not self._stale:
            self._stale = True
            self.counts['state_timeouts'] += 1
        self.state_timed_out = True

    def _resume(self):
        # Fresh start after a state gap: stale errors must not feed the integrator.
        self._stale = False
        self.state_timed_out = False
        self._restart_law()

    def _restart_law(self):
        self._fresh_law()
        self._ramp = None   # (t0, y0) once the first tick after the restart has run

    def _trip(self, reason):
        """A fault of the law itself: named, and the law falls back to 'hold'."""
        self._fault(reason)
        self._enter_hold()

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
        mode, faults (list of str), state_timed_out, robot_error, counts (dict).
        """
        out = self._stats.summary(self.config.ts)
        out.update({
            'energy': float(self.energy),
            'mode': self.mode,
            'faults': list(self.faults),
            'state_timed_out': bool(self.state_timed_out),
            'robot_error': self.robot_error or '',
            'counts': dict(self.counts),
        })
        return out
