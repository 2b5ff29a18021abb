"""What the simulated FR3 reads off after each integration step: the limit scan, the true and the
measured state and the joint torque, written into two buffers that the simulator turns into its
:class:`SimState`.

:class:`Readout` is the reference implementation. When the compiled extension
``sim_bridge._tick`` was built (``pip install``), :func:`make_readout` returns its
``ReadoutKernel`` instead: the same arithmetic in the same order on the same buffers, bit-identical
(``test/test_sim_kernels.py``), at a fraction of the cost of numpy calls on 7-element arrays.
"""
import math

import numpy as np

try:
    from sim_bridge import _tick
except ImportError:      # a source tree without the extension built: the reference runs
    _tick = None

# Layout of ``out``: seven 7-vectors in this order (``_tick.c`` writes the same).
Q_TRUE, DQ_TRUE, TAU, TAU_CMD, Q, DQ, TAU_J = (slice(7 * k, 7 * k + 7) for k in range(7))

# What run() returns.
DIVERGED = -1       # the state is not finite; nothing was measured
WITHIN = 0          # measured; no limit is passed (or the robot is already in error)
BEYOND = 1          # measured; some normalised position or velocity is outside +-1: see ``limits``
NEED_NOISE = -2     # (compiled only) the noise block runs out this tick: nothing was done, run
                    # ``reference.run`` instead, which refills the block at the draw that needs it


class Readout:
    """The limit scan, the measurement and the joint torque of one tick.

    Parameters
    ----------
    views : dict
        MuJoCo buffers, taken once: ``qpos7``, ``qvel7`` (the arm's), ``qvel_all`` (every dof),
        ``force7`` (the applied torque), ``gravcomp7``, ``qfrc_spring``, ``qfrc_damper``; and
        ``cmd``, the held command.
    limit_scale, limit_offset : (14,) ndarray
        (q, dq) * scale - offset is within +-1 inside the position and velocity limits.
    sensor : JointSensor
        What the robot reports of the joint state.
    elastic : sequence of int
        Elastic joints, whose link-side torque sensor reads the transmission's spring and damper.

    Attributes
    ----------
    limits : (14,) ndarray
        The normalised positions, then velocities, of the last run.
    out : (49,) ndarray
        Seven 7-vectors of the last run (the slices ``Q_TRUE`` ... ``TAU_J``): the true q and dq,
        the applied torque, the held command, the reported q and dq, the joint torque tau_J.
    """

    def __init__(self, views, limit_scale, limit_offset, sensor, elastic):
        self.views, self.sensor = views, sensor
        self.elastic = np.asarray(list(elastic), dtype=np.int64)
        self.limit_scale, self.limit_offset = limit_scale, limit_offset
        self.limits, self.out = np.zeros(14), np.zeros(49)
        self.reference = self

    def run(self, check_all, error_active):
        """Scan the limits, then measure; returns DIVERGED, WITHIN or BEYOND.

        ``check_all``: also require every dof's velocity to be finite (with the arm frozen the
        payload can diverge alone). ``error_active``: the robot is already in error, so no limit is
        reported as passed.
        """
        v, out = self.views, self.out
        true_state = out[Q_TRUE.start:DQ_TRUE.stop]
        np.concatenate((v['qpos7'], v['qvel7']), out=true_state)
        np.multiply(true_state, self.limit_scale, out=self.limits)
        self.limits -= self.limit_offset
        scaled = self.limits.tolist()
        total = sum(scaled, 0.0)
        if check_all:
            total += sum(v['qvel_all'].tolist(), 0.0)
        if not math.isfinite(total):
            return DIVERGED
        out[TAU], out[TAU_CMD] = v['force7'], v['cmd']
        self.sensor.measure(v['qpos7'], v['qvel7'], out[Q.start:DQ.stop])
        tau_j = out[TAU_J]
        np.add(v['force7'], v['gravcomp7'], out=tau_j)
        for j in self.elastic.tolist():
            # The link-side torque sensor: the transmission's spring and damper, plus gravity.
            tau_j[j] = v['qfrc_spring'].item(j) + v['qfrc_damper'].item(j) + v['gravcomp7'].item(j)
        return BEYOND if not error_active and (max(scaled) > 1.0 or min(scaled) < -1.0) else WITHIN


def make_readout(views, limit_scale, limit_offset, sensor, elastic, compiled=True):
    """The compiled readout when it is built and ``compiled``, else the reference :class:`Readout`.

    The compiled one works on the reference's own buffers (``limits``, ``out`` and the sensor's
    memory), so the simulator reads both the same way.
    """
    ref = Readout(views, limit_scale, limit_offset, sensor, elastic)
    if not compiled or _tick is None:
        return ref
    s = sensor
    kernel = _tick.ReadoutKernel(
        views['qpos7'], views['qvel7'], views['qvel_all'], views['force7'], views['gravcomp7'],
        views['qfrc_spring'], views['qfrc_damper'], views['cmd'], limit_scale, limit_offset, ref.limits, ref.out,
        s.q_prev, s.dq_filtered, s.block, s.row, ref.elastic,
        s.noise_free, s.q_noise, s.dq_from_q, s.dq_noise, s.q_gain, s.q_res, s.dq_gain, s.filter_gain, s.dt)
    return CompiledReadout(kernel, ref)


class CompiledReadout:
    """:class:`Readout`'s interface around ``_tick.ReadoutKernel``: ``run``, ``limits``, ``out``,
    and the ``reference`` that owns the buffers the kernel points into."""

    def __init__(self, kernel, reference):
        self.run = kernel.run
        self.limits, self.out = reference.limits, reference.out
        self.reference = reference
