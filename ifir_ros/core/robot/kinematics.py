"""Franka Research 3 kinematics: modified DH (Craig), flange pose and geometric Jacobian.

Each row applies T_i = RotX(alpha_i) TransX(a_i) RotZ(q_i) TransZ(d_i); the flange row has no
joint (q = 0). Figures from the repository's docs/fr3.md (Franka's public robot specifications).
This module is the one home of the FR3's DH table, joint names and limits; the simulator reads them
from here.
"""
import numpy as np

from ifir_ros.core.errors import InputError

__all__ = ['JOINT_NAMES', 'DH_A', 'DH_D', 'DH_ALPHA', 'Q_MIN', 'Q_MAX', 'DQ_MAX', 'TAU_MAX',
           'DDQ_MAX', 'HOME', 'forward_kinematics', 'joint_frames', 'jacobian', 'flange_position']

JOINT_NAMES = tuple(f'fr3_joint{i}' for i in range(1, 8))

# Rows joint1..joint7, flange. a, d [m]; alpha [rad].
DH_A = np.array([0.0, 0.0, 0.0, 0.0825, -0.0825, 0.0, 0.088, 0.0])
DH_D = np.array([0.333, 0.0, 0.316, 0.0, 0.384, 0.0, 0.0, 0.107])
DH_ALPHA = np.array([0.0, -np.pi / 2, np.pi / 2, np.pi / 2, -np.pi / 2, np.pi / 2, np.pi / 2, 0.0])

Q_MIN = np.array([-2.7437, -1.7837, -2.9007, -3.0421, -2.8065, 0.5445, -3.0159])     # rad
Q_MAX = np.array([2.7437, 1.7837, 2.9007, -0.1518, 2.8065, 4.5169, 3.0159])          # rad
DQ_MAX = np.array([2.62, 2.62, 2.62, 2.62, 5.26, 4.18, 5.26])                         # rad/s
TAU_MAX = np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0])                        # Nm
DDQ_MAX = 10.0                                                                        # rad/s^2
HOME = np.array([0.0, 0.0, 0.0, -1.5708, 0.0, 1.5708, -0.7853])                       # rad

_CA, _SA = np.cos(DH_ALPHA), np.sin(DH_ALPHA)


def _check_q(q):
    q = np.asarray(q, dtype=float)
    if q.shape != (7,):
        raise InputError('q', f'expected shape (7,), got {q.shape}')
    if not np.all(np.isfinite(q)):
        raise InputError('q', 'not finite')
    return q


def _link_transforms(q):
    """(8, 4, 4) ndarray of the per-row transforms T_i (flange row with q = 0)."""
    qa = np.append(q, 0.0)
    c, s = np.cos(qa), np.sin(qa)
    T = np.zeros((8, 4, 4))
    T[:, 0, 0] = c
    T[:, 0, 1] = -s
    T[:, 0, 3] = DH_A
    T[:, 1, 0] = s * _CA
    T[:, 1, 1] = c * _CA
    T[:, 1, 2] = -_SA
    T[:, 1, 3] = -_SA * DH_D
    T[:, 2, 0] = s * _SA
    T[:, 2, 1] = c * _SA
    T[:, 2, 2] = _CA
    T[:, 2, 3] = _CA * DH_D
    T[:, 3, 3] = 1.0
    return T


def joint_frames(q):
    """Frames of joints 1..7 and the flange in the base frame.

    Parameters
    ----------
    q : (7,) array_like
        Joint positions [rad].

    Returns
    -------
    (8, 4, 4) ndarray
        Homogeneous transforms; frame i's z axis is joint i+1's axis (i < 7), row 7 the flange.
    """
    T = _link_transforms(_check_q(q))
    frames = np.empty_like(T)
    frames[0] = T[0]
    for i in range(1, 8):
        frames[i] = frames[i - 1] @ T[i]
    return frames


def forward_kinematics(q):
    """(4, 4) ndarray: flange pose in the base frame (positions in m)."""
    return joint_frames(q)[7]


def flange_position(q):
    """(3,) ndarray: flange origin in the base frame [m]."""
    return joint_frames(q)[7, :3, 3]


def jacobian(q):
    """Geometric Jacobian at the flange origin, base frame, linear rows first.

    Parameters
    ----------
    q : (7,) array_like
        Joint positions [rad].

    Returns
    -------
    (6, 7) ndarray
        [v; w] = J dq with v [m/s] the flange origin's velocity and w [rad/s] the angular velocity.
    """
    frames = joint_frames(q)
    z = frames[:7, :3, 2]                      # (7, 3) joint axes
    r = frames[7, :3, 3] - frames[:7, :3, 3]   # (7, 3) joint origin -> flange
    J = np.empty((6, 7))
    # z x r written out: np.cross costs more than the whole forward kinematics here.
    J[0] = z[:, 1] * r[:, 2] - z[:, 2] * r[:, 1]
    J[1] = z[:, 2] * r[:, 0] - z[:, 0] * r[:, 2]
    J[2] = z[:, 0] * r[:, 1] - z[:, 1] * r[:, 0]
    J[3:] = z.T
    return J
