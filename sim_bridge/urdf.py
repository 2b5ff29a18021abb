"""URDF of the simulated FR3 arm, generated from the same figures as the MJCF model (`fr3_data`).

The bridge publishes it on ``robot_description`` so a ``robot_state_publisher`` on a ROS machine
gives the TF tree of the arm from ``/joint_states``, as with franka_description. It holds what the
simulator knows: the modified-DH chain (link i's frame is its parent's moved by RotX(alpha_i)
TransX(a_i) TransZ(d_i), joint i turns about the new z axis), the link inertials in those frames,
the joint limits, and the flange ``fr3_link8`` at ``FLANGE_D`` along link 7's z axis. It has no
meshes and no payload (the strip is a MuJoCo hinge chain with no URDF counterpart).
"""
import numpy as np

from sim_bridge import fr3_data as fr3

__all__ = ['fr3_urdf', 'BASE_FRAME', 'FLANGE_FRAME']

BASE_FRAME = 'base'
FLANGE_FRAME = 'fr3_link8'


def _num(values):
    return ' '.join(f'{float(v):.10g}' for v in values)


def _joint_origin(i):
    """xyz and rpy of joint i (0-based) in its parent link's frame."""
    a, d, alpha = fr3.DH[i]
    return (a, -d * np.sin(alpha), d * np.cos(alpha)), (alpha, 0.0, 0.0)


def _link(i):
    ixx, iyy, izz, ixy, ixz, iyz = fr3.LINK_INERTIA[i - 1]
    return [
        f'  <link name="fr3_link{i}">',
        '    <inertial>',
        f'      <origin xyz="{_num(fr3.LINK_COM[i - 1])}" rpy="0 0 0"/>',
        f'      <mass value="{fr3.LINK_MASS[i - 1]:.10g}"/>',
        f'      <inertia ixx="{ixx:.10g}" ixy="{ixy:.10g}" ixz="{ixz:.10g}" iyy="{iyy:.10g}" '
        f'iyz="{iyz:.10g}" izz="{izz:.10g}"/>',
        '    </inertial>',
        '  </link>',
    ]


def _joint(i):
    xyz, rpy = _joint_origin(i - 1)
    j = i - 1
    return [
        f'  <joint name="{fr3.JOINT_NAMES[j]}" type="revolute">',
        f'    <parent link="fr3_link{i - 1}"/>',
        f'    <child link="fr3_link{i}"/>',
        f'    <origin xyz="{_num(xyz)}" rpy="{_num(rpy)}"/>',
        '    <axis xyz="0 0 1"/>',
        f'    <limit lower="{fr3.Q_MIN[j]:.10g}" upper="{fr3.Q_MAX[j]:.10g}" '
        f'effort="{fr3.TAU_MAX[j]:.10g}" velocity="{fr3.DQ_MAX[j]:.10g}"/>',
        f'    <dynamics damping="{fr3.DAMPING[j]:.10g}" friction="{fr3.FRICTION[j]:.10g}"/>',
        '  </joint>',
    ]


def fr3_urdf(name='fr3'):
    """The URDF document (str): ``base`` -> ``fr3_link0`` ... ``fr3_link7`` -> ``fr3_link8``."""
    lines = ['<?xml version="1.0"?>', f'<robot name="{name}">',
             f'  <link name="{BASE_FRAME}"/>', '  <link name="fr3_link0"/>',
             '  <joint name="base_joint" type="fixed">',
             f'    <parent link="{BASE_FRAME}"/>', '    <child link="fr3_link0"/>',
             '    <origin xyz="0 0 0" rpy="0 0 0"/>', '  </joint>']
    for i in range(1, 8):
        lines += _link(i) + _joint(i)
    lines += [f'  <link name="{FLANGE_FRAME}"/>',
              '  <joint name="fr3_joint8" type="fixed">',
              '    <parent link="fr3_link7"/>', f'    <child link="{FLANGE_FRAME}"/>',
              f'    <origin xyz="0 0 {fr3.FLANGE_D:.10g}" rpy="0 0 0"/>', '  </joint>',
              '</robot>']
    return '\n'.join(lines) + '\n'


if __name__ == '__main__':
    # ``python -m sim_bridge.urdf > fr3.urdf``: the file robot_state_publisher's parameter takes.
    print(fr3_urdf(), end='')
