"""libfranka's torque command pipeline at 1 kHz: delay, low-pass, optional rate limiter, discontinuity check.

Saturation at the torque limits is left to the MuJoCo actuator ``ctrlrange`` (it costs nothing there),
so this module only shapes the command and decides whether it is a discontinuity.
:meth:`TorquePipeline.process` is the reference implementation; when the compiled extension
``sim_bridge._tick`` was built, each pipeline runs its ``PipelineKernel`` instead (the same
arithmetic in the same order on the same buffers, bit-identical: ``test/test_sim_kernels.py``).
"""
import numpy as np

from ifir_ros.core.errors import InputError

from sim_bridge import fr3_data as fr3

try:
    from sim_bridge import _tick
except ImportError:      # a source tree without the extension built: the reference runs
    _tick = None


def lowpass_gain(dt, cutoff_hz):
    """libfranka's first-order filter gain a = dt / (dt + 1 / (2 pi fc)) (dimensionless)."""
    return dt / (dt + 1.0 / (2.0 * np.pi * cutoff_hz))


class TorquePipeline:
    """Shapes the held command into the torque sent to the joints, one tick at a time.

    Parameters
    ----------
    dt : float
        Tick [s] (1e-3).
    lowpass : bool
        Apply the first-order filter tau = a tau_cmd + (1 - a) tau_prev.
    cutoff_hz : float
        Filter cutoff [Hz], libfranka's default 100.
    rate_limit : bool
        Clamp the change per tick to ``rate_max * dt``.
    rate_max : float
        Torque rate limit [Nm/s], shared by the limiter and the discontinuity check.
    delay_ticks : int
        Ticks a command waits before it enters the filter (0: none).
    out : (7,) ndarray, optional
        Buffer that holds the sent torque (the simulator passes MuJoCo's ``ctrl`` so that the filter
        memory and the actuator input are one array and no copy is needed per tick).
    compiled : bool
        Run the compiled kernel when it is built (the default); False keeps the reference.
    """

    def __init__(self, dt, lowpass=True, cutoff_hz=100.0, rate_limit=False,
                 rate_max=fr3.TAU_RATE_MAX, out=None, delay_ticks=0, compiled=True):
        if not np.isfinite(cutoff_hz) or cutoff_hz <= 0:
            raise InputError('cutoff_hz', f'must be positive, got {cutoff_hz!r}')
        if not np.isfinite(rate_max) or rate_max <= 0:
            raise InputError('rate_max', f'must be positive, got {rate_max!r}')
        self.lowpass = bool(lowpass)
        self.rate_limit = bool(rate_limit)
        self.gain = lowpass_gain(dt, cutoff_hz)
        self.max_delta = rate_max * dt
        # A hair of tolerance so that a command exactly at the limit (what the limiter outputs) passes.
        self._jump_threshold = self.max_delta * (1.0 + 1e-9)
        self.last = np.zeros(7) if out is None else out
        self._tmp = np.zeros(7)
        if int(delay_ticks) != delay_ticks or delay_ticks < 0:
            raise InputError('delay_ticks', f'must be an integer >= 0, got {delay_ticks!r}')
        # Ring of the commands still in flight; slot _slot holds the oldest, due this tick.
        self._ring = np.zeros((int(delay_ticks), 7))
        self._rows = list(self._ring)      # row views, taken once
        self._slot = np.zeros(1, dtype=np.int64)
        if compiled and _tick is not None:
            self.process = _tick.PipelineKernel(self.last, self._tmp, self._ring, self._slot, self.gain,
                                                self.lowpass, self.rate_limit, self.max_delta,
                                                self._jump_threshold).process

    def reset(self):
        """Forget the last sent torque and the commands in flight (after a recovery the robot starts
        from zero)."""
        self.last[:] = 0.0
        self._ring[:] = 0.0
        self._slot[0] = 0

    def process(self, cmd):
        """Turn the held command into the sent torque, left in :attr:`last` [Nm] (before saturation).

        Parameters
        ----------
        cmd : (7,) ndarray
            Held command [Nm].

        Returns
        -------
        bool
            True when the sent torque jumps by more than the rate limit (a discontinuity).
        """
        tmp = self._tmp
        last = self.last
        if self._rows:
            slot = self._slot.item(0)
            due = self._rows[slot]
            np.subtract(due, last, out=tmp)
            np.copyto(due, cmd)
            self._slot[0] = (slot + 1) % len(self._rows)
        else:
            np.subtract(cmd, last, out=tmp)
        if self.lowpass:
            tmp *= self.gain
        # tolist + builtin max/min is several times cheaper than ndarray reductions on 7 elements.
        deltas = tmp.tolist()
        high, low = max(deltas), min(deltas)
        if self.rate_limit:
            # The limiter rarely binds, so it is applied only when it does; what it passes is never
            # a discontinuity.
            if high > self.max_delta or low < -self.max_delta:
                np.clip(tmp, -self.max_delta, self.max_delta, out=tmp)
            jump = False
        else:
            jump = high > self._jump_threshold or low < -self._jump_threshold
        last += tmp
        return jump

    def get_state(self):
        """Copy of the filter memory and the commands in flight."""
        return self.last.copy(), self._ring.copy(), self._slot.item(0)

    def set_state(self, state):
        """Restore the filter memory and the commands in flight from :meth:`get_state`."""
        last, ring, slot = state
        self.last[:] = last
        self._ring[:] = ring
        self._slot[0] = slot
