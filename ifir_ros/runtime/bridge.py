"""Bridge core: what stands between the ``effort_controller/commands`` topic and `Fr3Sim`.

Like franka_ros2's JointGroupEffortController, invalid commands (wrong length, non-finite, or a
joint torque beyond ``tau_limit``) are dropped and counted, and the last valid command is held
(zero-order hold). The magnitude is checked before any arithmetic on the values, so a finite but
huge command (1e308) cannot overflow in the simulator and end the robot's process. In ``realtime`` mode a
command older than ``command_timeout`` aborts with ``communication_constraints_violation`` (the
robot's own rule: 20 lost 1 ms ticks); in ``lockstep`` mode the simulator advances a control period
only once the command for it has arrived, so a run does not depend on process scheduling.

Brakes: like an FR3, whose brakes stay closed until a control loop starts, the arm is held at rest
from the start, a reset and a recovery until the first valid command, which releases it. In
``realtime`` the simulator keeps ticking meanwhile with its arm joints braked (`Fr3Sim.engage_brakes`,
the brake an abort closes, without the error); in ``lockstep`` the gate already holds the simulator
(nothing is integrated before the first command), so no brake is applied there and lockstep runs
are exactly what they were without brakes. Commands that stop after that end in communication
loss (realtime), whose abort brakes the arm until ``recover``; after it the brakes stay closed
until the next valid command.
"""
import numpy as np

from ifir_ros.core.errors import InputError
from ifir_ros.core.robot.kinematics import TAU_MAX

__all__ = ['BridgeCore', 'TIME_MODES', 'COMM_LOSS']

TIME_MODES = ('realtime', 'lockstep')
COMM_LOSS = 'communication_constraints_violation'


class BridgeCore:
    """Command gate and clock of the simulated robot.

    Parameters
    ----------
    sim : Fr3Sim-like
        ``step(tau) -> state``, ``reset(pose)``, ``recover()``, ``error``.
    time_mode : {'realtime', 'lockstep'}
    command_timeout : float
        [s] realtime mode: abort when no valid command arrived for this long (default 20 ms).
    n_joints : int
        Expected command length.
    dt : float
        Simulator step [s] (1 ms).
    tau_limit : (n_joints,) array_like, optional
        [Nm] largest accepted |torque| per joint; default the FR3's TAU_MAX.
    """

    def __init__(self, sim, time_mode='realtime', command_timeout=0.020, n_joints=7, dt=0.001,
                 tau_limit=None):
        if time_mode not in TIME_MODES:
            raise InputError('time_mode', f'expected one of {TIME_MODES}, got {time_mode!r}')
        if not np.isfinite(command_timeout) or command_timeout <= 0:
            raise InputError('command_timeout', f'must be > 0, got {command_timeout}')
        if not np.isfinite(dt) or dt <= 0:
            raise InputError('dt', f'must be > 0, got {dt}')
        self.sim = sim
        self.time_mode = time_mode
        self.command_timeout = float(command_timeout)
        self.n_joints = int(n_joints)
        self.dt = float(dt)
        self.tau_limit = self._limit(tau_limit)
        self.dropped = {'wrong_length': 0, 'non_finite': 0, 'over_limit': 0}
        self.last_drop_reason = None
        self._clear()

    def _limit(self, tau_limit):
        if tau_limit is None:
            tau_limit = TAU_MAX if self.n_joints == len(TAU_MAX) else np.full(self.n_joints, np.inf)
        limit = np.broadcast_to(np.asarray(tau_limit, dtype=float), (self.n_joints,)).copy()
        if np.any(np.isnan(limit)) or np.any(limit <= 0):
            raise InputError('tau_limit', f'must be > 0 per joint, got {limit.tolist()}')
        return limit

    def _clear(self):
        self.command = np.zeros(self.n_joints)
        self.has_command = False
        self.ticks_since_command = 0
        self.ticks = 0
        self.commands = 0
        self._error = None
        self.state = None
        self._engage_brakes()

    def _engage_brakes(self):
        """Brakes on until the next valid command (realtime: the simulator's brake, when it has one)."""
        self._held = True
        engage = getattr(self.sim, 'engage_brakes', None)
        if self.time_mode == 'realtime' and callable(engage):
            engage()

    def _release_brakes(self):
        self._held = False
        release = getattr(self.sim, 'release_brakes', None)
        if self.time_mode == 'realtime' and callable(release):
            release()

    @property
    def brakes_engaged(self):
        """True while the arm is held: before the first valid command (since start, reset or
        recovery) and while aborted."""
        return self._held or self.error is not None

    @property
    def timeout_ticks(self):
        """Ticks without a command that trigger communication loss (realtime mode)."""
        return int(round(self.command_timeout / self.dt))

    @property
    def error(self):
        """None, or the abort's name (the bridge's own communication loss or the simulator's)."""
        return self._error or getattr(self.sim, 'error', None)

    def on_command(self, values):
        """Accept a torque command (7,) [Nm]; returns False (and counts why) when it is dropped."""
        try:
            tau = np.asarray(values, dtype=float).reshape(-1)
        except (TypeError, ValueError, OverflowError):
            tau = np.full(1, np.nan)
        if tau.size != self.n_joints:
            return self._drop('wrong_length')
        if not np.all(np.isfinite(tau)):
            return self._drop('non_finite')
        if np.any(np.abs(tau) > self.tau_limit):
            return self._drop('over_limit')
        self.command = tau.copy()
        self.has_command = True
        if self._held:
            self._release_brakes()
        self.ticks_since_command = 0
        self.commands += 1
        return True

    def _drop(self, reason):
        self.dropped[reason] += 1
        self.last_drop_reason = reason
        return False

    def ready_to_advance(self, control_period_ticks):
        """Lockstep gate: True while the held command still covers the current control period.

        A command covers the ``control_period_ticks`` ticks that follow its arrival; before the
        first command nothing advances. Realtime mode always advances (the wall clock rules).
        """
        if self.time_mode == 'realtime':
            return True
        if control_period_ticks < 1:
            raise InputError('control_period_ticks', 'must be >= 1')
        return self.has_command and self.ticks_since_command < control_period_ticks

    def tick(self):
        """One 1 ms simulator step with the held command; returns the simulator state.

        Realtime mode aborts with communication loss once ``timeout_ticks`` ticks passed without a
        valid command (only after the first command: a bridge waiting for its controller is fine).
        """
        if (self.time_mode == 'realtime' and self.has_command and self._error is None
                and self.ticks_since_command >= self.timeout_ticks):
            self._abort(COMM_LOSS)
        tau = np.zeros(self.n_joints) if self.error else self.command
        self.state = self.sim.step(tau)
        self.ticks += 1
        self.ticks_since_command += 1
        return self.state

    def _abort(self, reason):
        self._error = reason
        # Let the simulator brake when it offers an abort hook; otherwise zero torque is sent.
        abort = getattr(self.sim, 'abort', None)
        if callable(abort):
            abort(reason)

    def reset(self, pose):
        """Reset the simulator to a named pose and forget the held command and any error."""
        self.sim.reset(pose)
        self._clear()

    def recover(self):
        """Clear an abort (simulator recovery); the held command restarts at zero and the brakes
        stay closed until the next valid command. Without an abort the arm is not braked (it may
        be moving), so then the brakes are left as they are."""
        aborted = self.error is not None
        self.sim.recover()
        self.command = np.zeros(self.n_joints)
        self.has_command = False
        self.ticks_since_command = 0
        self._error = None
        if aborted:
            self._engage_brakes()

    def diagnostics(self):
        """Dict: ticks, commands, dropped counts by reason, last drop reason, error, time_mode,
        brakes (``engaged`` / ``released``)."""
        return {'ticks': self.ticks, 'commands': self.commands, 'dropped': dict(self.dropped),
                'last_drop_reason': self.last_drop_reason, 'error': self.error,
                'time_mode': self.time_mode,
                'brakes': 'engaged' if self.brakes_engaged else 'released'}
