"""What one tick of the simulated FR3 reports: the measurement, libfranka's abort names, the poses."""
from dataclasses import dataclass

import numpy as np

from sim_bridge import fr3_data as fr3

VELOCITY_ABORT = 'joint_velocity_violation'
POSITION_ABORT = 'joint_position_violation'
DISCONTINUITY_ABORT = 'controller_torque_discontinuity'
COMM_ABORT = 'communication_constraints_violation'


class SimulationError(RuntimeError):
    """The integration diverged (the state is no longer finite)."""


@dataclass(slots=True)
class SimState:
    """Measurement after one tick (all (7,) arrays are fresh copies).

    Attributes
    ----------
    t : float
        Simulated time at the end of the tick [s].
    q, dq : (7,) ndarray
        Measured joint position [rad] and velocity [rad/s] (noisy when noise is configured).
    tau : (7,) ndarray
        Torque applied during the tick, without gravity, after filter/limiter/saturation [Nm].
    tau_cmd : (7,) ndarray
        Command held during the tick (the controller's raw value) [Nm].
    tau_J : (7,) ndarray
        Joint torque felt by the links [Nm]: ``tau`` plus the robot's gravity compensation; for an
        elastic joint, its transmission's spring and damper torque plus the gravity compensation.
    q_true, dq_true : (7,) ndarray
        Noise-free state [rad], [rad/s].
    error : str or None
        The abort's name, or None.
    """

    t: float
    q: np.ndarray
    dq: np.ndarray
    tau: np.ndarray
    tau_cmd: np.ndarray
    tau_J: np.ndarray
    q_true: np.ndarray
    dq_true: np.ndarray
    error: object


def named_poses():
    """Joint-space poses (7,) [rad], all well inside the limits and away from singularities."""
    return {
        'home': fr3.HOME.copy(),
        # Joint 7's axis vertical (flange pointing down) and the strip pointing along +x, away from the base.
        'joint_space': np.array([0.0, -np.pi / 4, 0.0, -3 * np.pi / 4, 0.0, np.pi / 2, 0.0]),
        # Flange pointing down (q6 = q2 - q4 with q1 = q3 = q5 = 0).
        'cartesian_train': np.array([0.0, -0.1, 0.0, -2.0, 0.0, 1.9, np.pi / 4]),
        'cartesian_offset': np.array([0.35, 0.15, 0.0, -1.75, 0.0, 1.9, np.pi / 4 + 0.35]),
    }
