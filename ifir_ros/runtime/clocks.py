"""Clock rules of the node graph, pure (no rclpy), shared by the nodes and the lockstep runner.

Inputs are the times of what arrives (state stamps, reference stamps, wall-clock instants, commands);
outputs are decisions: tick now or not, advance the simulator or wait.

* `LockstepClock` (controller, ``lockstep``): the controller ticks on the state whose tick index
  completes a period, in simulated time; a repeated state does not count twice. With
  ``reference_gated`` the tick waits until a reference stamped at or after the tick's time has
  arrived; an unstamped reference (stamp 0 or none) counts for exactly one tick, the next one.
* `RealtimeClock` (controller, ``realtime``): ticks at the rate on the first state at or after each
  deadline, phase-locked to the 1 kHz state stream so a command uses a fresh state; a wall timer
  ticks alone when states are late, which keeps the rate when the state stream stops.
* `next_boundary`: where the bridge's published time continues after a reset.

This is the controller's side of the lockstep protocol (DESIGN.md); the bridge's side, one command
advancing the simulator ``lockstep_period_ticks`` ticks, is `BridgeCore.ready_to_advance`.
"""
import math

import numpy as np

from ifir_ros.core.errors import InputError

__all__ = ['SIM_DT', 'period_ticks', 'next_boundary', 'LockstepClock', 'RealtimeClock']

SIM_DT = 0.001   # [s] simulator step: one bridge tick, one joint state
_STAMP_TOL = 1e-9   # [s] a reference stamped this much before the tick still covers it


def period_ticks(ts, dt=SIM_DT):
    """Simulator ticks per controller period ``ts`` [s]; InputError('rate_hz') unless an integer >= 1."""
    ticks = int(round(ts / dt))
    if ticks < 1 or abs(ticks * dt - ts) > 1e-9:
        raise InputError('rate_hz', f'1 kHz / rate_hz must be an integer, got {1.0 / ts:g}')
    return ticks


def next_boundary(t, ticks, dt=SIM_DT):
    """First period boundary (a multiple of ``ticks * dt``) strictly after the state time ``t`` [s]."""
    period = ticks * dt
    return float(np.ceil((t + dt) / period - 1e-9) * period)


class LockstepClock:
    """Controller tick decisions in simulated time (see the module docstring).

    Parameters
    ----------
    ticks : int
        Simulator ticks per controller period (>= 1).
    reference_gated : bool
        Tick only once a reference for the tick's time has arrived.
    origin : float
        [s] simulated time of a period boundary (the first state of a run).
    dt : float
        [s] simulator step.
    """

    def __init__(self, ticks, reference_gated=False, origin=0.0, dt=SIM_DT):
        if int(ticks) < 1:
            raise InputError('period_ticks', f'must be >= 1, got {ticks}')
        self.ticks = int(ticks)
        self.reference_gated = bool(reference_gated)
        self.origin = float(origin)
        self.dt = float(dt)
        self.last_state_t = None
        self.pending = None        # time of the boundary state waiting for its tick
        self._ref_t = None         # newest reference time; inf for an unstamped one
        self._ref_unstamped = False

    def admit_state(self, t):
        """Whether the state at ``t`` is new (later than the last one); records it when it is."""
        if self.last_state_t is not None and t <= self.last_state_t:
            return False
        self.last_state_t = t
        return True

    def is_boundary(self, t):
        """Whether the state at ``t`` completes a controller period."""
        return int(round((t - self.origin) / self.dt)) % self.ticks == 0

    def state_used(self, t):
        """The runtime took the state at ``t``: a boundary state now waits for its tick."""
        if self.is_boundary(t):
            self.pending = t

    def reference_time(self, stamp):
        """Time of a reference on the controller's clock: its stamp [s], or for an unstamped one
        (``None`` or 0) the last state's time, so it stands as the reference of the next tick."""
        if not stamp:
            return self.last_state_t or 0.0
        return float(stamp)

    def reference_accepted(self, stamp):
        """The runtime took a reference with this stamp [s] (``None`` or 0: unstamped)."""
        self._ref_unstamped = not stamp
        self._ref_t = math.inf if self._ref_unstamped else float(stamp)

    def take_tick(self):
        """Time of the tick to compute now, or None (no boundary waiting, or its reference not in)."""
        t = self.pending
        if t is None:
            return None
        if self.reference_gated and (self._ref_t is None or self._ref_t < t - _STAMP_TOL):
            return None
        self.pending = None
        if self._ref_unstamped:
            self._ref_t = None   # an unstamped reference covers exactly one tick
        return t


class RealtimeClock:
    """Controller tick decisions on the wall clock (see the module docstring).

    Parameters
    ----------
    period : float
        [s] controller period.
    early : float
        A state this many periods before the deadline still takes the tick.
    late : float
        The fallback timer ticks alone when no state came this many periods after the deadline.
    """

    TIMER_DIVISOR = 2   # the fallback timer polls at period / TIMER_DIVISOR

    def __init__(self, period, early=0.1, late=0.5):
        if not np.isfinite(period) or period <= 0:
            raise InputError('rate_hz', f'controller period must be > 0, got {period}')
        self.period = float(period)
        self.early = float(early)
        self.late = float(late)
        self.next_tick = -math.inf

    @property
    def timer_period(self):
        """[s] how often the node's fallback timer calls `timer_due`."""
        return self.period / self.TIMER_DIVISOR

    def state_due(self, t):
        """A state arrived at wall time ``t`` [s]: whether it takes a tick (then the tick is booked)."""
        if t >= self.next_tick - self.early * self.period:
            self._book(t)
            return True
        return False

    def timer_due(self, now):
        """The fallback timer fired at ``now`` [s]: whether to tick without a fresh state."""
        if now >= self.next_tick + self.late * self.period:
            self._book(now)
            return True
        return False

    def _book(self, t):
        # The next deadline keeps the rate but never comes sooner than (1 - early) periods after
        # this tick, so a late tick does not bring on a burst of catch-up ticks.
        self.next_tick = max(self.next_tick + self.period, t + (1.0 - self.early) * self.period)

