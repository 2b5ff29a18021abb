"""The passive orientation and null-space task that holds what a Cartesian velocity law leaves free.

The controller, the probe and the prediction's arm model all add ``pose_task_torque`` to the
joint torque J_v^T F of their Cartesian force F, so a flange moving under velocity control keeps its
orientation and the arm's redundancy stays damped.
"""
from dataclasses import dataclass

import numpy as np

__all__ = ['TASK_GAIN_DEFAULTS', 'TaskGains', 'orientation_error', 'pose_task_torque']

# Default gains of the passive orientation / null-space task: the controller and the probe share them.
TASK_GAIN_DEFAULTS = {'orientation_kp': (30.0, 30.0, 30.0), 'orientation_kd': (3.0, 3.0, 3.0),
                      'nullspace_kp': (0.0,) * 7, 'nullspace_kd': (2.0,) * 7}


@dataclass(frozen=True)
class TaskGains:
    """Gains of the passive orientation and null-space tasks.

    Attributes
    ----------
    orientation_kp, orientation_kd : (3,) ndarray
        Rotational stiffness [Nm/rad] and damping [Nm s/rad] about base-frame axes.
    nullspace_kp, nullspace_kd : (7,) ndarray
        Joint stiffness [Nm/rad] (0 = damping only) and damping [Nm s/rad] in the null space.
    """

    orientation_kp: np.ndarray
    orientation_kd: np.ndarray
    nullspace_kp: np.ndarray
    nullspace_kd: np.ndarray


def orientation_error(R_ref, R):
    """Rotation vector of ``R_ref R^T`` [rad], base frame, shape (3,) (zero when R == R_ref)."""
    Re = R_ref @ R.T
    cos_a = np.clip((np.trace(Re) - 1.0) / 2.0, -1.0, 1.0)
    angle = np.arccos(cos_a)
    axis2 = np.array([Re[2, 1] - Re[1, 2], Re[0, 2] - Re[2, 0], Re[1, 0] - Re[0, 1]])
    if angle < 1e-9:
        return 0.5 * axis2
    if np.pi - angle < 1e-6:
        # Near pi the skew part vanishes: take the axis from the symmetric part.
        k = int(np.argmax(np.diag(Re)))
        axis = (Re[:, k] + np.eye(3)[:, k]) / np.sqrt(2.0 * (1.0 + Re[k, k]))
        return angle * axis
    return angle / (2.0 * np.sin(angle)) * axis2


def pose_task_torque(J, R, dq, q, R_ref, q_ref, gains):
    """Orientation PD through J_w^T plus projected null-space posture torque, shape (7,) [Nm].

    The null-space term uses the symmetric projector P = I - J^+ J, so its damping part
    -P D P dq only ever removes energy (dq^T tau = -|P dq|_D^2 <= 0).

    Parameters
    ----------
    J : (6, 7) ndarray
        Flange Jacobian, linear rows first, base frame.
    R : (3, 3) ndarray
        Current flange orientation; ``R_ref`` the orientation to hold.
    dq, q, q_ref : (7,) ndarray
        Joint velocity [rad/s], position and null-space posture target [rad].
    gains : TaskGains
    """
    Jw = J[3:]
    omega = Jw @ dq
    torque_o = gains.orientation_kp * orientation_error(R_ref, R) - gains.orientation_kd * omega
    P = np.eye(7) - np.linalg.pinv(J, rcond=1e-6) @ J
    null = gains.nullspace_kp * (q_ref - q) - gains.nullspace_kd * (P @ dq)
    return Jw.T @ torque_o + P @ null
