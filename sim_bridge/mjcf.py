"""MJCF generator for the FR3 with a payload (no hand-written XML; one generator for every case).

The kinematic chain follows the modified-DH table: link i's frame is its parent's frame moved by
RotX(alpha_i) TransX(a_i) TransZ(d_i), and joint i turns about the new z axis. Link inertials are given in
these frames. Gravity compensation is ``gravcomp="1"`` on link1..7 (and on a payload only when its load is
declared, as with libfranka's load settings); MuJoCo applies it as a passive force, so the actuator
``ctrlrange`` never limits it. Contacts are disabled: the experiments have no contact and the strip may
sweep through the base region.
"""
from dataclasses import dataclass, field

import numpy as np

from ifir_ros.core.errors import InputError

from sim_bridge import fr3_data as fr3
from sim_bridge.params import JointParams, LoadParams
from sim_bridge.strip import StripParams

_INTEGRATORS = ('discrete', 'implicitfast', 'implicit', 'Euler', 'RK4')


@dataclass(frozen=True)
class ModelOptions:
    """Everything the generator needs; see :class:`sim_bridge.Fr3Sim` for the meaning of each."""

    payload: str = 'strip'
    strip: StripParams = field(default_factory=StripParams)
    load: LoadParams = field(default_factory=LoadParams)
    joints: JointParams = field(default_factory=JointParams)
    timestep: float = 1e-3
    integrator: str = 'discrete'
    saturate: bool = True
    torque_bandwidth_hz: float = 0.0

    def __post_init__(self):
        if self.payload not in ('none', 'strip', 'rigid'):
            raise InputError('payload', f'must be "none", "strip" or "rigid", got {self.payload!r}')
        if self.integrator not in _INTEGRATORS:
            raise InputError('integrator', f'must be one of {_INTEGRATORS}, got {self.integrator!r}')
        if not np.isfinite(self.timestep) or self.timestep <= 0:
            raise InputError('timestep', f'must be positive, got {self.timestep!r}')


def _vec(values):
    return ' '.join(f'{float(v):.10g}' for v in values)


def _rotx_quat(alpha):
    return (np.cos(alpha / 2), np.sin(alpha / 2), 0.0, 0.0)


def dh_body_offset(a, d, alpha):
    """Position (3,) [m] and quaternion (4,) of a modified-DH frame in its parent's frame."""
    pos = np.array([a, -d * np.sin(alpha), d * np.cos(alpha)])
    return pos, np.array(_rotx_quat(alpha))


def _friction(opts, j):
    """Coulomb friction of joint j [Nm]; 0 where the simulator applies Gaz's sigmoid instead."""
    if opts.joints.friction == 'gaz' and j == 6:
        return 0.0
    return fr3.FRICTION[j] * opts.joints.friction_scale


def _drive_attrs(opts, j):
    """Armature, damping and friction of joint j's driven side (the motor: the rotor if elastic)."""
    return (f'armature="{fr3.ARMATURE[j]:.6g}" damping="{fr3.DAMPING[j] * opts.joints.damping_scale:.6g}" '
            f'frictionloss="{_friction(opts, j):.6g}"')


def _link_xml(i, opts, child_pos, indent):
    """Opening tag, joint, inertial and look geom of link i (1-based)."""
    a, d, alpha = fr3.DH[i - 1]
    pos, quat = dh_body_offset(a, d, alpha)
    j = i - 1
    inertia = fr3.LINK_INERTIA[j]
    pad = ' ' * indent
    # An elastic joint's link side carries only the link: armature and losses sit at the motor.
    drive = 'armature="0"' if opts.joints.stiffness[j] > 0 else _drive_attrs(opts, j)
    lines = [
        f'{pad}<body name="fr3_link{i}" pos="{_vec(pos)}" quat="{_vec(quat)}" gravcomp="1">',
        f'{pad}  <joint name="{fr3.JOINT_NAMES[j]}" axis="0 0 1" limited="true" '
        f'range="{fr3.Q_MIN[j]:.6g} {fr3.Q_MAX[j]:.6g}" {drive}/>',
        f'{pad}  <inertial pos="{_vec(fr3.LINK_COM[j])}" mass="{fr3.LINK_MASS[j]:.6g}" '
        f'fullinertia="{_vec(inertia)}"/>',
    ]
    if np.linalg.norm(child_pos) > 1e-6:
        lines.append(f'{pad}  <geom type="capsule" size="0.05" fromto="0 0 0 {_vec(child_pos)}" '
                     f'rgba="0.9 0.9 0.9 1"/>')
    else:
        lines.append(f'{pad}  <geom type="sphere" size="0.06" rgba="0.9 0.9 0.9 1"/>')
    return lines


def _rotor_xml(i, opts, indent):
    """Motor side of elastic joint i (1-based): a body of negligible mass in link i-1 on joint i's
    axis whose hinge carries the armature; written after link i's subtree, so its dof comes after
    the arm's and the strip's."""
    a, d, alpha = fr3.DH[i - 1]
    pos, quat = dh_body_offset(a, d, alpha)
    pad = ' ' * indent
    return [f'{pad}<body name="fr3_rotor{i}" pos="{_vec(pos)}" quat="{_vec(quat)}" gravcomp="1">',
            f'{pad}  <joint name="fr3_rotor{i}" axis="0 0 1" {_drive_attrs(opts, i - 1)}/>',
            f'{pad}  <inertial pos="0 0 0" mass="1e-6" diaginertia="1e-9 1e-9 1e-9"/>',
            f'{pad}</body>']


def _transmission_xml(opts):
    """Fixed tendons rotor - link: the harmonic drive's spring and damper of each elastic joint."""
    lines = []
    for j in opts.joints.elastic_joints:
        lines += [f'    <fixed name="fr3_transmission{j + 1}" stiffness="{opts.joints.stiffness[j]:.10g}" '
                  f'damping="{opts.joints.transmission_damping[j]:.10g}" springlength="0">',
                  f'      <joint joint="fr3_rotor{j + 1}" coef="1"/>',
                  f'      <joint joint="{fr3.JOINT_NAMES[j]}" coef="-1"/>',
                  '    </fixed>']
    return ['  <tendon>'] + lines + ['  </tendon>'] if lines else []


def _actuator_xml(opts, j):
    limit = (f' ctrlrange="{-fr3.TAU_MAX[j]:.6g} {fr3.TAU_MAX[j]:.6g}"' if opts.saturate
             else ' ctrllimited="false"')
    joint = f'fr3_rotor{j + 1}' if opts.joints.stiffness[j] > 0 else fr3.JOINT_NAMES[j]
    if opts.torque_bandwidth_hz <= 0:
        return f'    <motor name="fr3_motor{j + 1}" joint="{joint}"{limit}/>'
    # The joint's torque loop as an exactly discretised first-order lag; actearly applies this tick's
    # filter output, so the lag is the loop's alone and not one extra tick.
    tau = 1.0 / (2.0 * np.pi * opts.torque_bandwidth_hz)
    return (f'    <general name="fr3_motor{j + 1}" joint="{joint}"{limit} dyntype="filterexact" '
            f'dynprm="{tau:.17g}" gainprm="1" actearly="true"/>')


def _strip_xml(strip, indent, declared):
    """Hinge chain(s) along the flange x axis (-x for a middle mount's second half), hinges about
    the flange z axis (joint 7's axis)."""
    seg = strip.length / strip.segments
    mass = strip.density * strip.width * strip.thickness * seg
    b, t = strip.width, strip.thickness
    # Box inertia about the segment centre: x along the strip, y across the thickness, z the width.
    diag = (mass * (b ** 2 + t ** 2) / 12, mass * (seg ** 2 + b ** 2) / 12, mass * (seg ** 2 + t ** 2) / 12)
    stiff, damp = strip.hinge_stiffness(), strip.hinge_damping()
    lines = []
    grav = ' gravcomp="1"' if declared else ''
    n = strip.chain_segments
    for chain in range(strip.chains):
        pad = ' ' * indent
        # The second half is the first turned half a turn about the hinge axis.
        turn = ' quat="0 0 0 1"' if chain == 1 else ''
        for i in range(n):
            k = chain * n + i
            pos = '0 0 0' if i == 0 else f'{seg:.10g} 0 0'
            lines += [
                f'{pad}<body name="strip_seg{k}" pos="{pos}"{turn if i == 0 else ""}{grav}>',
                f'{pad}  <joint name="strip_hinge{k}" axis="0 0 1" stiffness="{stiff[i]:.10g}" '
                f'damping="{damp[i]:.10g}" springref="0"/>',
                f'{pad}  <inertial pos="{seg / 2:.10g} 0 0" mass="{mass:.10g}" diaginertia="{_vec(diag)}"/>',
                f'{pad}  <geom type="box" size="{seg / 2:.10g} {t / 2:.10g} {b / 2:.10g}" '
                f'pos="{seg / 2:.10g} 0 0" rgba="0.8 0.6 0.3 1"/>',
            ]
            pad += '  '
        for _ in range(n):
            pad = pad[:-2]
            lines.append(f'{pad}</body>')
    return lines


def _payload_xml(opts, indent):
    pad = ' ' * indent
    if opts.payload == 'strip':
        return _strip_xml(opts.strip, indent, opts.load.declared)
    if opts.payload == 'rigid':
        load = opts.load
        grav = ' gravcomp="1"' if opts.load.declared else ''
        return [f'{pad}<body name="load"{grav}>',
                f'{pad}  <inertial pos="{_vec(load.com)}" mass="{load.mass:.10g}" '
                f'fullinertia="{_vec(load.inertia)}"/>',
                f'{pad}  <geom type="sphere" size="0.03" pos="{_vec(load.com)}" rgba="0.3 0.3 0.8 1"/>',
                f'{pad}</body>']
    return []


def fr3_mjcf(opts):
    """MJCF text of the FR3 with the payload of ``opts``.

    Parameters
    ----------
    opts : ModelOptions

    Returns
    -------
    str
        A complete ``<mujoco>`` document: bodies ``fr3_link1..7``, ``flange`` (site ``flange``),
        joints ``fr3_joint1..7`` (then ``strip_hinge*`` for the strip, then ``fr3_rotor*`` of the
        elastic joints, last joint first), motors ``fr3_motor1..7``.
    """
    lines = ['<mujoco model="fr3">',
             '  <compiler angle="radian" autolimits="true"/>',
             f'  <option timestep="{opts.timestep:.10g}" integrator="{opts.integrator}">',
             '    <flag contact="disable"/>',
             '  </option>',
             '  <default><geom contype="0" conaffinity="0"/></default>',
             '  <worldbody>',
             '    <body name="fr3_link0">',
             '      <geom type="cylinder" size="0.1 0.08" pos="0 0 0.08" rgba="0.9 0.9 0.9 1"/>']
    closers = []
    indent = 6
    for i in range(1, 8):
        child = (dh_body_offset(*fr3.DH[i])[0] if i < 7 else np.array([0.0, 0.0, fr3.FLANGE_D]))
        lines += _link_xml(i, opts, child, indent)
        closers.append(' ' * indent + '</body>')
        indent += 2
    lines += [f'{" " * indent}<body name="flange" pos="0 0 {fr3.FLANGE_D}">',
              f'{" " * indent}  <site name="flange" size="0.01"/>']
    lines += _payload_xml(opts, indent + 2)
    lines.append(f'{" " * indent}</body>')
    for i in range(7, 0, -1):
        lines.append(closers[i - 1])
        if opts.joints.stiffness[i - 1] > 0:
            lines += _rotor_xml(i, opts, len(closers[i - 1]) - len('</body>'))
    lines += ['    </body>', '  </worldbody>']
    lines += _transmission_xml(opts)
    lines += ['  <actuator>'] + [_actuator_xml(opts, j) for j in range(7)]
    lines += ['  </actuator>', '</mujoco>']
    return '\n'.join(lines)
