"""The controller runtime's configuration: `ControllerConfig`, each field validated by name."""
from dataclasses import dataclass, field

import numpy as np

from ifir_ros.core.errors import InputError
from ifir_ros.core.robot import kinematics as fr3_kinematics
from ifir_ros.core.robot.kinematics import DDQ_MAX, DQ_MAX
from ifir_ros.core.robot.pose_task import TASK_GAIN_DEFAULTS, TaskGains
from ifir_ros.core.validation import broadcast_vector, positive

__all__ = ['ControllerConfig', 'load_kinematics', 'SPACES', 'MODES']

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
    return fr3_kinematics if kinematics is None else kinematics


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
