"""The controller's tick statistics: achieved rate, period jitter and state latency over a window."""
import numpy as np

__all__ = ['TickStatistics']


class TickStatistics:
    """Ring buffers of the last ``window`` tick periods and latencies [s].

    Parameters
    ----------
    window : int
        Ticks kept.

    Attributes
    ----------
    last_t : float or None
        Time of the last tick [s] (None before the first).
    """

    def __init__(self, window):
        self.periods = np.full(window, np.nan)
        self.latencies = np.full(window, np.nan)
        self.count = 0
        self.last_t = None

    def add(self, t, latency):
        """Record a tick at time t [s] whose newest state is ``latency`` [s] old (nan: none)."""
        k = self.count % self.periods.size
        self.periods[k] = np.nan if self.last_t is None else t - self.last_t
        self.latencies[k] = latency
        self.last_t = t
        self.count += 1

    def summary(self, nominal_period):
        """Dict of the window's statistics.

        Keys: ``rate_hz`` (1 / mean period), ``jitter_p99`` [s] (p99 of |period - nominal_period|),
        ``latency_mean`` and ``latency_p99`` [s]; nan where the window holds no value yet.
        """
        periods = self.periods[np.isfinite(self.periods)]
        lat = self.latencies[np.isfinite(self.latencies)]
        rate = 1.0 / periods.mean() if periods.size and periods.mean() > 0 else float('nan')
        jitter = (np.percentile(np.abs(periods - nominal_period), 99) if periods.size
                  else float('nan'))
        return {
            'rate_hz': float(rate),
            'jitter_p99': float(jitter),
            'latency_mean': float(lat.mean()) if lat.size else float('nan'),
            'latency_p99': float(np.percentile(lat, 99)) if lat.size else float('nan'),
        }
