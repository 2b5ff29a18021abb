"""What the robot reports of its joint state: noise, quantisation, differentiation and filtering of dq.

The FR3's dq is the derivative of the measured position, filtered; libfranka publishes no figure for
either, so each is a parameter (:class:`sim_bridge.params.NoiseParams`).
"""
import copy

import numpy as np

from sim_bridge.pipeline import lowpass_gain

BLOCK = 256


class JointSensor:
    """Turns the true (q, dq) of one tick into the reported one.

    Its memory (the last measured position, the filter state, the block of noise draws and the row
    reached in it) lives in arrays that are only ever updated in place, so that the compiled readout
    (:mod:`sim_bridge.readout`) can work on the same buffers.

    Parameters
    ----------
    noise : NoiseParams
        Noise, quantisation, differentiation and filter settings.
    dt : float
        Tick [s].
    seed : int
        Seed of the noise generator.
    """

    def __init__(self, noise, dt, seed):
        self.dt = dt
        self.q_noise, self.q_res = bool(noise.q_noise_std), float(noise.q_resolution)
        self.dq_noise = bool(noise.dq_noise_std)
        self.dq_from_q = bool(noise.dq_from_position)
        self.noise_free = noise.noise_free
        self.filter_gain = lowpass_gain(dt, noise.dq_filter_hz) if noise.dq_filter_hz > 0 else 0.0
        self._rng = np.random.default_rng(seed)
        # Draws come in blocks (one generator call per BLOCK ticks instead of one per tick); a block
        # holds the same numbers as successive standard_normal(7) calls. Row BLOCK: none left.
        self.block = np.zeros((BLOCK, 7))
        self.row = np.full(1, BLOCK, dtype=np.int64)
        # With one noise source the block is drawn already scaled (the same products, one ufunc less
        # per tick); with both, each draw is scaled where it is used.
        q_std, dq_std = float(noise.q_noise_std), float(noise.dq_noise_std)
        one_source = not (q_std and dq_std and not self.dq_from_q)
        self._block_scale = (q_std or dq_std) if one_source else 1.0
        self.q_gain = q_std / self._block_scale if q_std else 0.0
        self.dq_gain = dq_std / self._block_scale if dq_std else 0.0
        self.q_prev = np.zeros(7)
        self.dq_filtered = np.zeros(7)

    def refill(self):
        """Draw the next block of noise in place and start at its first row."""
        self._rng.standard_normal(out=self.block)
        if self._block_scale != 1.0:
            self.block *= self._block_scale
        self.row[0] = 0

    def _normal(self):
        """(7,) standard normal draws, times ``_block_scale``."""
        if self.row[0] == BLOCK:
            self.refill()
        self.row[0] += 1
        return self.block[self.row[0] - 1]

    def restart(self, q_true, dq_true):
        """Start from a state set from outside: the difference and the filter see no jump."""
        self._measure_q(q_true, self.q_prev)
        self.dq_filtered[:] = dq_true

    def _measure_q(self, q_true, q):
        """The reported position of ``q_true`` [rad], written into ``q``."""
        np.copyto(q, q_true)
        if self.noise_free:
            return
        if self.q_noise:
            q += self._normal() * self.q_gain
        if self.q_res:
            np.rint(q / self.q_res, out=q)
            q *= self.q_res

    def measure(self, q_true, dq_true, out):
        """Write the reported q and dq [rad, rad/s] into ``out[:7]`` and ``out[7:14]``."""
        q, dq = out[:7], out[7:14]
        self._measure_q(q_true, q)
        if self.noise_free:
            np.copyto(dq, dq_true)
        else:
            if self.dq_from_q:
                np.subtract(q, self.q_prev, out=dq)
                dq /= self.dt
            elif self.dq_noise:
                np.add(dq_true, self._normal() * self.dq_gain, out=dq)
            else:
                np.copyto(dq, dq_true)
            np.copyto(self.q_prev, q)
        if self.filter_gain:
            # y_k = y_{k-1} + b (x_k - y_{k-1}).
            dq -= self.dq_filtered
            dq *= self.filter_gain
            dq += self.dq_filtered
            np.copyto(self.dq_filtered, dq)

    def get_state(self):
        """Everything needed to replay: generator state, noise block, last position, filter memory."""
        return (copy.deepcopy(self._rng.bit_generator.state), self.block.copy(), int(self.row[0]),
                self.q_prev.copy(), self.dq_filtered.copy())

    def set_state(self, state):
        """Restore from :meth:`get_state`."""
        rng, block, row, q_prev, filtered = state
        self._rng.bit_generator.state = copy.deepcopy(rng)
        self.block[:] = block
        self.row[0] = row
        self.q_prev[:] = q_prev
        self.dq_filtered[:] = filtered
