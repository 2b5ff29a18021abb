"""Rigid arm model of a Cartesian probe record, and the Cartesian velocity loop run on it.

A Cartesian controller's force F reaches the flange through the arm: the joints get J_v^T F plus
the pose task (``core/pose_task.py``), each joint's Coulomb friction holds it until its torque
breaks away, and the orientation and the null space move with the flange. A model of the flange
alone cannot hold that: on the landed Cartesian probes the rigid impedance of ``core/prediction.py``
predicted the trapezoids 46-51 % better than the simulation measured them, whose flange stays at
rest for 50-90 ms after each ramp starts and then breaks away.

The model is identified from the record's joint record (``ProbeData.q``, ``dq``, ``tau_cmd``) as
robot identification does it, by linear least squares on the inverse dynamic model with both sides
filtered by the same state-variable filter L(s) = a^2 / (s + a)^2, which also gives the
acceleration without differentiating noise::

    M ddq + D dq + F_c sign(dq) = tau_cmd(t - T)

M is the joint-space mass matrix at the probe's pose (symmetric, its 28 entries free), D the viscous
and F_c the Coulomb friction of each joint, and T the torque path's delay with its filters, in whole
ticks (the delay of least residual on a grid). Gravity is the robot's own compensation, and Coriolis
terms are second order at the probe's speeds.

``simulate_cartesian_loop`` runs a trained controller on it with the controller node's Cartesian
law and timing; each step is exact for the friction as a set-valued force (a joint at rest stays
there while the torque that would move it is within F_c), which a smooth tanh term is not.
"""
from dataclasses import dataclass

import numpy as np
from scipy import signal

from . import kinematics as default_kinematics
from .errors import InputError
from .gram import segment_starts
from .pose_task import pose_task_torque
from .prediction import DIVERGENCE_FACTOR, runtime_controller

__all__ = ['ArmModel', 'identify_arm', 'step_arm', 'simulate_cartesian_loop']

# Corner of the state-variable filter L(s) = a^2 / (s + a)^2 [rad/s]: 10 Hz, above the Cartesian
# loops' crossover (the mass matters there) and below the torque loop and velocity filter (200 Hz),
# whose lag the delay T stands in for.
FILTER_CORNER = 2 * np.pi * 10.0
# Samples skipped at each segment's start while the filter's transient decays [s]: five of its
# time constants 1 / a, rounded up.
FILTER_SETTLE = 0.1
# Delays T tried, in ticks (1 kHz: 0-12 ms, as the impedance's).
DELAYS = range(0, 13)
# M is projected onto the symmetric matrices with every eigenvalue at least this fraction of the
# largest: the probe does not excite every joint direction (joint 7's link and the null space hold
# little inertia), and least squares leaves such directions near zero or negative, where the
# simulated arm would have no mass.
MASS_FLOOR = 0.01
# Samples per block of the regressor (7 x 42 values each, 24 MB a block).
ROW_BLOCK = 10000
# Sweeps of projected Gauss-Seidel for the friction impulses, and the tolerance that ends them
# early (a fraction of the largest impulse bound).
FRICTION_SWEEPS = 50
FRICTION_TOL = 1e-9

_UPPER = np.triu_indices(7)


@dataclass(frozen=True)
class ArmModel:
    """M ddq + D dq + F_c sign(dq) = tau(t - delay ts), joints fr3_joint1..7, period ts.

    Attributes
    ----------
    M : (7, 7) ndarray
        Joint-space mass matrix [kg m^2], symmetric positive definite.
    damping, friction : (7,) ndarray
        Viscous damping [Nm s/rad] and Coulomb friction [Nm] per joint, nonnegative.
    delay : int
        Ticks between a torque command and its effect.
    ts : float
        Sample period [s].
    """

    M: np.ndarray
    damping: np.ndarray
    friction: np.ndarray
    delay: int
    ts: float


def identify_arm(data, corner=FILTER_CORNER, delays=DELAYS):
    """The arm model of a record's joint record, or None when it has none.

    Parameters
    ----------
    data : ProbeData
        With ``q``, ``dq`` and ``tau_cmd`` (7 joints).
    corner : float
        The state-variable filter's corner [rad/s].
    delays : iterable of int
        Delays tried [ticks].

    Returns
    -------
    ArmModel or None
    """
    if not data.has_joint_record:
        return None
    if data.dq.shape[1] != 7:
        raise InputError('dq', f'the arm model needs 7 joints, the record has {data.dq.shape[1]}')
    delays = list(delays)
    gram, moments, energy = _normal_equations(data, corner, delays)
    best = None
    for k, b, yy in zip(delays, moments, energy):
        theta = np.linalg.lstsq(gram, b, rcond=None)[0]
        cost = yy - 2 * theta @ b + theta @ gram @ theta
        if best is None or cost < best[0]:
            best = (cost, k, theta)
    _, k, theta = best
    M = np.zeros((7, 7))
    M[_UPPER] = theta[:28]
    M = M + np.triu(M, 1).T
    return ArmModel(M=_mass_floor(M), damping=np.maximum(theta[28:35], 0.0),
                    friction=np.maximum(theta[35:42], 0.0), delay=int(k), ts=float(data.ts))


def _normal_equations(data, corner, delays):
    """Phi^T Phi, and Phi^T y and y^T y per delay, of the filtered inverse dynamic model.

    The regressor Phi holds, per sample and joint i, the filtered acceleration in M's row i, the
    filtered velocity and sign of joint i; the target is joint i's filtered command k + 1 ticks
    earlier.
    Summed segment by segment, so no regression crosses a segment boundary.
    """
    ts = data.ts
    low = signal.bilinear([corner ** 2], [1.0, 2 * corner, corner ** 2], 1 / ts)
    slope = signal.bilinear([corner ** 2, 0.0], [1.0, 2 * corner, corner ** 2], 1 / ts)
    skip = max(int(np.ceil(FILTER_SETTLE / ts)), max(delays) + 1)
    gram = np.zeros((42, 42))
    moments = np.zeros((len(delays), 42))
    energy = np.zeros(len(delays))
    starts = segment_starts(data.segments, data.n)
    for a, b in zip(starts, list(starts[1:]) + [data.n]):
        if b - a <= skip + 1:
            continue
        dq = data.dq[a:b]
        vel = signal.lfilter(*low, dq, axis=0)
        acc = signal.lfilter(*slope, dq, axis=0)
        sgn = signal.lfilter(*low, np.sign(dq), axis=0)
        tau = signal.lfilter(*low, data.tau_cmd[a:b], axis=0)
        # The regressor is 7 x 42 values per sample: built a block of rows at a time, so a long
        # record's memory stays that of its filtered signals.
        for t0 in range(skip, b - a, ROW_BLOCK):
            rows = slice(t0, min(t0 + ROW_BLOCK, b - a))
            phi = _regressor(acc[rows], vel[rows], sgn[rows])
            gram += phi.T @ phi
            for n, k in enumerate(delays):
                # The velocity's change up to sample t is the torque applied over the period
                # before it: the command of sample t - 1 - k, with a delay of k.
                target = tau[rows.start - k - 1:rows.stop - k - 1].reshape(-1)
                moments[n] += phi.T @ target
                energy[n] += target @ target
    return gram, moments, energy


def _regressor(acc, vel, sgn):
    """(7 N, 42) rows of M q'' + D q' + F_c sgn(q') for N samples: M's 28 upper entries, D, F_c."""
    phi = np.zeros((acc.shape[0], 7, 42))
    for c, (i, j) in enumerate(zip(*_UPPER)):
        phi[:, i, c] += acc[:, j]
        if i != j:
            phi[:, j, c] += acc[:, i]
    joints = np.arange(7)
    phi[:, joints, 28 + joints] = vel
    phi[:, joints, 35 + joints] = sgn
    return phi.reshape(-1, 42)


def _mass_floor(M):
    """M with its eigenvalues raised to at least MASS_FLOOR times the largest."""
    lam, V = np.linalg.eigh((M + M.T) / 2)
    lam = np.maximum(lam, MASS_FLOOR * lam[-1])
    return (V * lam) @ V.T


def step_arm(model, dq, tau, inverse=None):
    """The joint velocity one period after ``dq`` under ``tau`` (7,) [Nm], friction set-valued.

    Implicit in the damping: (M + ts D) dq+ = M dq + ts (tau - f), with the friction impulse
    p = ts f bounded by |p_i| <= ts F_c,i and opposing dq+_i wherever dq+_i is not zero, found by
    projected Gauss-Seidel. ``inverse`` is (M + ts D)^-1 when the caller holds it.
    """
    W = np.linalg.inv(model.M + model.ts * np.diag(model.damping)) if inverse is None else inverse
    free = W @ (model.M @ dq + model.ts * tau)
    cap = model.ts * model.friction
    # Sliding on every joint with the free motion's signs is the common case: accept it when the
    # result keeps them.
    p = cap * np.sign(free)
    out = free - W @ p
    if np.all(np.sign(out) == np.sign(free)) and np.all(out != 0.0):
        return out
    p = np.zeros(7)
    tol = FRICTION_TOL * max(float(cap.max()), 1e-300)
    for _ in range(FRICTION_SWEEPS):
        change = 0.0
        for i in range(7):
            v = free[i] - W[i] @ p
            new = min(max(p[i] + v / W[i, i], -cap[i]), cap[i])
            change = max(change, abs(new - p[i]))
            p[i] = new
        if change <= tol:
            break
    # Polish on the active set: the joints held inside their bound rest exactly, with the impulse
    # that stops them solved for directly rather than left at the iteration's tolerance.
    held = np.abs(p) < cap * (1.0 - 1e-9)
    if np.any(held):
        sliding = ~held
        exact = np.linalg.solve(W[np.ix_(held, held)], free[held] - W[np.ix_(held, sliding)] @ p[sliding])
        if np.all(np.abs(exact) <= cap[held]):
            p[held] = exact
            out = free - W @ p
            out[held] = 0.0
            return out
    return free - W @ p


def simulate_cartesian_loop(model, spec, r, q0, gains, kinematics=default_kinematics):
    """Flange velocity J_v(q) dq of the arm under a Cartesian velocity controller, from rest at q0.

    The controller runs as the controller node does in Cartesian space: every k-th period (k = its
    period over the model's; a PID every period, its gains being rate-free) on the mean joint
    velocity since its last tick through J_v at the current q; it commands J_v^T u plus the pose
    task holding q0's orientation, held until its next tick, and the arm feels it ``delay`` periods
    later.

    Parameters
    ----------
    model : ArmModel
    spec : ControllerSpec
        Three channels.
    r : (N, 3) ndarray
        Reference flange velocity at model.ts [m/s].
    q0 : (7,) ndarray
        Start pose [rad].
    gains : TaskGains
        The controller's pose task.

    Returns
    -------
    y : (N, 3) ndarray, or None when the loop diverges.
    """
    r = np.asarray(r, float)
    if r.ndim != 2 or r.shape[1] != 3 or spec.nc != 3:
        raise InputError('spec', f'the arm model runs a 3-channel Cartesian controller (nc {spec.nc}, '
                                 f'r {r.shape})')
    controller, every = runtime_controller(spec, model.ts)
    inverse = np.linalg.inv(model.M + model.ts * np.diag(model.damping))
    q, dq = np.array(q0, float), np.zeros(7)
    R0 = np.asarray(kinematics.forward_kinematics(q))[:3, :3].copy()
    pending = np.zeros((model.delay + 1, 7))       # ring of the commands on their way
    n = r.shape[0]
    y = np.zeros((n, 3))
    dq_sum, tau = np.zeros(7), np.zeros(7)
    limit = DIVERGENCE_FACTOR * max(float(np.max(np.abs(r))), 1e-12)
    for t in range(n):
        J = np.asarray(kinematics.jacobian(q))
        y[t] = J[:3] @ dq
        if not np.all(np.isfinite(y[t])) or np.max(np.abs(y[t])) > limit:
            return None
        dq_sum += dq
        if t % every == 0:
            R = np.asarray(kinematics.forward_kinematics(q))[:3, :3]
            measured = J[:3] @ (dq_sum / min(every, t + 1))
            dq_sum[:] = 0.0
            u = np.asarray(controller.step(r[t] - measured), float).reshape(3)
            tau = J[:3].T @ u + pose_task_torque(J, R, dq, q, R0, q0, gains)
        # The command of tick t acts from tick t + delay to the next one.
        pending[t % len(pending)] = tau
        dq = step_arm(model, dq, pending[(t + 1) % len(pending)], inverse)
        q = q + model.ts * dq
    return y
