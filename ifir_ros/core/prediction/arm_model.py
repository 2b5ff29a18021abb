"""Rigid arm model of a Cartesian probe record, and the Cartesian velocity loop run on it.

A Cartesian controller's force F reaches the flange through the arm: the joints get J_v^T F plus
the pose task (``core/robot/pose_task.py``), each joint's Coulomb friction holds it until its torque
breaks away, and the orientation and the null space move with the flange. A model of the flange
alone cannot hold that: on the landed Cartesian probes the rigid impedance of ``core/prediction/channel.py``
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
terms are second order at the probe's speeds. A record that cannot identify it (at rest, without a
command, with segments shorter than the filter's transient and the delays, exciting too few joint
directions, or whose motion does not follow its command) is refused by name rather than given a mass
matrix that is zero or singular; dq and the command are scaled to unit peak first, so that any
finite record's squares stay within the floats.

``simulate_cartesian_loop`` runs a trained controller on it with the controller node's Cartesian
law (``core/controllers/law.py``) and timing; each step is exact for the friction as a set-valued
force (a joint at rest stays there while the torque that would move it is within F_c), which a
smooth tanh term is not.
"""
from dataclasses import dataclass

import numpy as np
from scipy import signal

from ifir_ros.core.robot import kinematics as default_kinematics
from ifir_ros.core.errors import InputError
from ifir_ros.core.vrft.gram import segment_starts
from ifir_ros.core.controllers.law import CartesianOutput
from ifir_ros.core.prediction.channel import DIVERGENCE_FACTOR, model_law

__all__ = ['ArmModel', 'identify_arm', 'step_arm', 'step_inverse', 'simulate_cartesian_loop']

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
# A record identifies the arm when its motion accelerates the joints in at least EXCITED_DIRECTIONS
# independent directions, each with at least EXCITATION of the strongest direction's energy, and the
# identified model explains at least EXPLAINED of the filtered command's energy. A Cartesian probe of
# the simulated FR3 (cartesian_mimo_mr1, 30 s without payload and the full 60 s) excites five
# directions above 0.04 and two at 1e-3 and 2e-3 (joint 7 and the null space), and its model
# explains 0.977-0.978; one joint moving among six whose dq is sensor noise (5e-4 rad/s) excites one
# direction (the rest at 5e-6), and a record at rest whose dq is that noise explains 0.0075-0.010.
# Three directions are those J_v^T F drives.
EXCITED_DIRECTIONS = 3
EXCITATION = 1e-4
EXPLAINED = 0.5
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

    Raises
    ------
    InputError
        When the record cannot identify the arm: its segments too short for the filter's transient
        and the delay grid, at rest, without a command, exciting too few joint directions, or with
        a command its motion does not follow (the model would have no mass to simulate).
    """
    if not data.has_joint_record:
        return None
    if data.dq.shape[1] != 7:
        raise InputError('dq', f'the arm model needs 7 joints, the record has {data.dq.shape[1]}')
    delays = _delay_grid(delays)
    if not (np.isfinite(corner) and 0.0 < corner < np.pi / data.ts):
        raise InputError('corner', f'{corner!r} rad/s is not within (0, pi / ts)')
    skip = _settle_samples(data.ts, delays)
    spans = _usable_segments(data, skip)
    # Both sides scaled to unit peak, so that no square of a record's value can overflow or
    # underflow; _arm_model scales theta back.
    dq_scale, tau_scale = _peak(data.dq, spans, 'dq'), _peak(data.tau_cmd, spans, 'tau_cmd')
    gram, moments, energy, excitation = _normal_equations(data, corner, delays, spans, skip,
                                                          dq_scale, tau_scale)
    _check_excitation(excitation)
    cost, k, theta = _best_delay(gram, moments, energy, delays)
    _check_explained(cost, energy[delays.index(k)])
    return _arm_model(theta, k, data.ts, tau_scale / dq_scale, tau_scale)


def _delay_grid(delays):
    """The delays as a non-empty list of whole ticks >= 0."""
    out = list(delays)
    whole = all(isinstance(k, (int, np.integer)) and not isinstance(k, bool) and k >= 0 for k in out)
    if not out or not whole:
        raise InputError('delays', f'expected a non-empty list of whole ticks >= 0, got {out!r}')
    return [int(k) for k in out]


def _settle_samples(ts, delays):
    """Samples skipped at a segment's start: the filter's transient, and the longest delay's past."""
    return max(int(np.ceil(FILTER_SETTLE / ts)), max(delays) + 1)


def _usable_segments(data, skip):
    """(start, end) of each segment longer than ``skip`` + 1 samples; refuses a record without
    one, or with no more equations than the 42 unknowns."""
    starts = segment_starts(data.segments, data.n)
    spans = [(a, b) for a, b in zip(starts, list(starts[1:]) + [data.n]) if b - a > skip + 1]
    field = 'segments' if len(starts) > 1 else 'dq'
    longest = max(b - a for a, b in zip(starts, list(starts[1:]) + [data.n]))
    if not spans:
        raise InputError(field, f'no segment is longer than {skip + 1} samples (the longest holds '
                                f'{longest}): each skips {skip}, the state-variable filter\'s '
                                f'transient and the past of the longest delay tried')
    rows = 7 * sum(b - a - skip for a, b in spans)
    if rows <= 42:
        raise InputError(field, f'{rows} equations after the filter settles: the least squares needs '
                                f'more than its 42 unknowns')
    return spans


def _peak(x, spans, field):
    """The largest |x| over the segments the regression uses; refuses a record without it."""
    peak = max(float(np.max(np.abs(x[a:b]))) for a, b in spans)
    if peak == 0.0:
        raise InputError(field, 'the record is at rest (dq is zero throughout)' if field == 'dq' else
                         'the command is zero throughout: nothing drives the arm')
    return peak


def _check_excitation(excitation):
    """Refuses a motion that accelerates the joints in fewer than EXCITED_DIRECTIONS directions."""
    lam = np.linalg.eigvalsh(excitation)
    excited = int(np.sum(lam > EXCITATION * lam[-1]))
    if lam[-1] <= 0.0 or excited < EXCITED_DIRECTIONS:
        raise InputError('dq', f'the motion accelerates the joints in {excited} independent '
                               f'direction(s), the mass matrix needs at least {EXCITED_DIRECTIONS} '
                               f'(each above {EXCITATION:g} of the strongest)')


def _best_delay(gram, moments, energy, delays):
    """(residual, delay, theta) of the delay of least residual."""
    best = None
    for k, b, yy in zip(delays, moments, energy):
        theta = np.linalg.lstsq(gram, b, rcond=None)[0]
        cost = yy - 2 * theta @ b + theta @ gram @ theta
        if best is None or cost < best[0]:
            best = (cost, k, theta)
    return best


def _check_explained(cost, energy):
    """Refuses a model that explains less than EXPLAINED of the filtered command's energy."""
    explained = 1.0 - cost / energy if energy > 0.0 else 0.0
    if not explained >= EXPLAINED:
        raise InputError('tau_cmd', f'the motion does not follow the command: the arm model explains '
                                    f'{100 * explained:.1f} % of its energy, at least '
                                    f'{100 * EXPLAINED:g} % identifies the arm')


def _arm_model(theta, delay, ts, rate_scale, tau_scale):
    """The ArmModel of the scaled least-squares solution, refused when it leaves the floats or its
    mass matrix has no positive eigenvalue for the floor to hold the others to.

    ``theta`` solves the model with dq and the command divided by their peaks: M and D come back
    multiplied by ``rate_scale`` (the command's peak over dq's), F_c by ``tau_scale``.
    """
    M = np.zeros((7, 7))
    M[_UPPER] = theta[:28]
    M = (M + np.triu(M, 1).T) * rate_scale
    damping = np.maximum(theta[28:35], 0.0) * rate_scale
    friction = np.maximum(theta[35:42], 0.0) * tau_scale
    if not all(np.all(np.isfinite(v)) for v in (M, damping, friction)):
        raise InputError('dq', f'the command is {rate_scale:.3g} times the motion: the arm model '
                               f'leaves the float range')
    M = _mass_floor(M)
    try:
        np.linalg.cholesky(M)
    except np.linalg.LinAlgError:
        raise InputError('tau_cmd', 'the command does not accelerate the arm: the identified mass '
                                    'matrix has no positive eigenvalue') from None
    return ArmModel(M=M, damping=damping, friction=friction, delay=int(delay), ts=float(ts))


def _normal_equations(data, corner, delays, spans, skip, dq_scale=1.0, tau_scale=1.0):
    """Phi^T Phi, and Phi^T y and y^T y per delay, of the filtered inverse dynamic model, and the
    filtered acceleration's covariance.

    The regressor Phi holds, per sample and joint i, the filtered acceleration in M's row i, the
    filtered velocity and sign of joint i; the target is joint i's filtered command k + 1 ticks
    earlier. dq is divided by ``dq_scale`` and the command by ``tau_scale``.
    Summed segment by segment (``spans``: start, end), each from its ``skip``-th sample on, so no
    regression crosses a segment boundary.
    """
    ts = data.ts
    low = signal.bilinear([corner ** 2], [1.0, 2 * corner, corner ** 2], 1 / ts)
    slope = signal.bilinear([corner ** 2, 0.0], [1.0, 2 * corner, corner ** 2], 1 / ts)
    gram = np.zeros((42, 42))
    moments = np.zeros((len(delays), 42))
    energy = np.zeros(len(delays))
    excitation = np.zeros((7, 7))
    for a, b in spans:
        dq = data.dq[a:b] / dq_scale
        vel = signal.lfilter(*low, dq, axis=0)
        acc = signal.lfilter(*slope, dq, axis=0)
        sgn = signal.lfilter(*low, np.sign(dq), axis=0)
        tau = signal.lfilter(*low, data.tau_cmd[a:b] / tau_scale, axis=0)
        excitation += acc[skip:].T @ acc[skip:]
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
    return gram, moments, energy, excitation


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
    projected Gauss-Seidel. ``inverse`` is (M + ts D)^-1 when the caller holds it (``step_inverse``,
    which refuses a model whose M + ts D is not positive definite).
    """
    W = step_inverse(model) if inverse is None else inverse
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
        exact = _held_impulse(W, free, p, held)
        if exact is not None and np.all(np.abs(exact) <= cap[held]):
            p[held] = exact
            out = free - W @ p
            out[held] = 0.0
            return out
    return free - W @ p


def step_inverse(model):
    """(M + ts D)^-1 of ``model``, which step_arm applies every period.

    Raises
    ------
    InputError
        When M + ts D is not symmetric positive definite (``identify_arm`` never returns such a
        model; one built by hand may be).
    """
    A = model.M + model.ts * np.diag(model.damping)
    try:
        np.linalg.cholesky((A + A.T) / 2)
    except np.linalg.LinAlgError:
        raise InputError('M', 'M + ts D is not positive definite: the arm would have no mass in '
                              'some direction') from None
    return np.linalg.inv(A)


def _held_impulse(W, free, p, held):
    """The impulses that hold the ``held`` joints exactly at rest, or None when the solve is singular.

    W is positive definite, and so is its principal block; a block that rounding leaves singular
    keeps the iteration's impulses.
    """
    sliding = ~held
    try:
        return np.linalg.solve(W[np.ix_(held, held)], free[held] - W[np.ix_(held, sliding)] @ p[sliding])
    except np.linalg.LinAlgError:
        return None


def simulate_cartesian_loop(model, spec, r, q0, gains, kinematics=default_kinematics, command=None):
    """Flange velocity J_v(q) dq of the arm under a Cartesian velocity controller, from rest at q0.

    The controller runs with the runtime's `VelocityLaw` and `CartesianOutput`: every k-th period
    (k = its period over the model's; a PID every period, its gains being rate-free) on the mean
    joint velocity since its last tick through J_v at the current q; it commands J_v^T u plus the
    pose task holding q0's orientation, held until its next tick, and the arm feels it ``delay``
    periods later.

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
    command : (N, 7) ndarray, optional
        Filled with the joint torque the controller commands at each period [Nm] (held between
        its ticks, before the delay).

    Returns
    -------
    y : (N, 3) ndarray, or None when the loop diverges.
    """
    r = np.asarray(r, float)
    if r.ndim != 2 or r.shape[1] != 3 or spec.nc != 3:
        raise InputError('spec', f'the arm model runs a 3-channel Cartesian controller (nc {spec.nc}, '
                                 f'r {r.shape})')
    law, every = model_law(spec, model.ts, 7)
    cartesian = CartesianOutput(kinematics, q0, gains)
    inverse = step_inverse(model)
    q, dq = np.array(q0, float), np.zeros(7)
    pending = np.zeros((model.delay + 1, 7))       # ring of the commands on their way
    n = r.shape[0]
    y = np.zeros((n, 3))
    tau = np.zeros(7)
    limit = DIVERGENCE_FACTOR * max(float(np.max(np.abs(r))), 1e-12)
    for t in range(n):
        J = cartesian.jacobian(q)
        y[t] = cartesian.output(J, dq)
        if not np.abs(y[t]).max() <= limit:   # also a NaN or inf
            return None
        law.sample(dq)
        if t % every == 0:
            u, _ = law.step(r[t], cartesian.output(J, law.end_period()))
            tau = cartesian.torque(u, J, q, dq)
        if command is not None:
            command[t] = tau
        # The command of tick t acts from tick t + delay to the next one.
        pending[t % len(pending)] = tau
        dq = step_arm(model, dq, pending[(t + 1) % len(pending)], inverse)
        q = q + model.ts * dq
    return y
