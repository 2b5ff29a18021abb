"""A JointState's fields as the runtime's arrays: positions and velocities in the kinematics' joint order."""
import numpy as np

from ifir_ros.core.errors import InputError

__all__ = ['joint_state_by_name']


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
