"""Where a record's input has power: its excited band, named by the metadata or read off its spectrum.

A probe record names its lines (``meta.excitation.frequencies_rad_s``); a record made elsewhere
(another probe, a bag, a hand-built ``.npz``) names none. For those the band is estimated from the
input u alone, as an identification engineer reads an input spectrum:

- Per segment (windows never cross a boundary) and per channel, Welch's estimate of u's power
  spectral density at the record's own period ``ts``: non-overlapping windows of ``WINDOW_SECONDS``
  (or the shortest segment), each with its linear trend removed (an offset or a ramp carries no
  band), a 4-term Blackman-Harris window (sidelobes 92 dB down, so a strong line does not leak
  into the bins beside it as excitation), the windows of all segments averaged.
- The noise floor of a channel is the median of its spectrum over the band (0, pi/ts]: the lines
  of a multisine or a band-limited input hold a small share of the bins, so the median is the
  floor between them. The floor is taken as white: a noise floor coloured by more than
  ``MIN_FACTOR`` across the band would count as excitation where it stands above its median.
- A bin is excited where it stands ``factor`` above that floor, ``factor`` the larger of
  ``MIN_FACTOR`` and the level a noise bin exceeds with probability ``FALSE_ALARM`` over all bins
  (an averaged periodogram of K windows is the floor times chi^2(2K) / 2K), and no more than
  ``DYNAMIC_RANGE`` below the channel's strongest bin (a noise-free record has no floor, and a
  closed-loop probe's distortion and fed-back noise must not count as excitation).
- A channel's edge is its highest excited bin, moved down to the strongest bin of the main lobe
  there: a multisine's top line, to the bin resolution; a band-limited noise's frequency where its
  power falls to ``factor`` times the floor or to ``DYNAMIC_RANGE`` times its peak, whichever
  comes first. The record's
  edge is the lowest channel edge (every channel must be excited up to it); a channel with no
  excited bin, as a record of the floor alone, a trend alone without noise (``ROUNDOFF_SHARE``) or
  segments too short for a window, gives the record no band (``edge_rad_s`` None, with the reason).

y is not used: in a closed-loop probe y's power above the input's band is the plant's answer to
measurement noise fed back, and the question here is where the experiment put power in.
"""
from dataclasses import dataclass

import numpy as np
from scipy import signal, stats

from ifir_ros.core.errors import InputError
from ifir_ros.core.vrft.gram import segment_starts

# Welch window length [s]: 0.05 Hz (0.31 rad/s) bins, fine enough to place a line below or above
# twice a reference model's pole; shorter segments shorten it.
WINDOW_SECONDS = 20.0
# Fewest samples per Welch window; shorter segments are left out of the estimate.
MIN_WINDOW_SAMPLES = 64
WINDOW = 'blackmanharris'
# Half-width of that window's main lobe [bins]: a line's power spreads this far either side.
MAIN_LOBE_BINS = 4
# Least factor above the floor an excited bin stands (10 dB).
MIN_FACTOR = 10.0
# Probability that some noise bin of a channel's spectrum passes the threshold.
FALSE_ALARM = 1e-3
# An excited bin is at most this far below the channel's strongest bin (a power ratio, 30 dB: a
# thirtieth of its amplitude). A closed-loop probe's input also holds the plant's friction
# distortion and the loop's answer to measurement noise between and above its lines: on the
# package's broadband joint probe (lines to 100 rad/s) those bins stand 10^4.6 above the floor and
# 10^-4.3 below the strongest line at 110-150 rad/s, and a noise-free record has no floor at all.
# The Blackman-Harris window's leakage stays 92 dB down.
DYNAMIC_RANGE = 1e-3
# A channel whose spectrum holds less than this share of its mean square is a trend alone (a
# constant or a ramp, removed to round-off), whose leftover bins are no band: (1e4 x eps)^2.
ROUNDOFF_SHARE = (1e4 * np.finfo(float).eps) ** 2


@dataclass(frozen=True)
class ExcitedBand:
    """The band a record excites: its upper edge [rad/s] and where that was read.

    ``source`` is ``'metadata'`` (the record's own lines) or ``'spectrum'`` (``input_band``);
    ``edge_rad_s`` is None when the spectrum shows no excited bin on some channel, or the record
    is too short for one, and ``reason`` then says which. The spectrum's per-channel figures are
    kept for the report (empty for the metadata).
    """

    edge_rad_s: object
    source: str
    channel_edges: tuple = ()
    resolution_rad_s: float = None
    factor: float = None
    reason: str = ''

    def to_dict(self):
        """The JSON entry of ``training.json`` (``eps.band``)."""
        out = {'source': self.source, 'edge_rad_s': self.edge_rad_s}
        if self.source == 'spectrum':
            out.update(channel_edges_rad_s=list(self.channel_edges),
                       resolution_rad_s=self.resolution_rad_s, threshold_factor=self.factor)
        if self.edge_rad_s is None:
            out['reason'] = self.reason
        return out


def record_band(data):
    """The excited band of a ProbeData: its metadata's lines where it names them, else its spectrum."""
    lines = (data.meta.get('excitation') or {}).get('frequencies_rad_s')
    if lines:
        return ExcitedBand(edge_rad_s=float(max(lines)), source='metadata')
    return input_band(data.u, data.ts, data.segments)


def input_spectrum(u, ts, segments=None, window_seconds=WINDOW_SECONDS):
    """Welch's power spectral density of u per channel, the windows of every segment averaged.

    Parameters
    ----------
    u : (N, nc) array_like
    ts : float
        Sample period [s] of u.
    segments : (S,) array_like of int, optional
        Segment start indices; no window crosses a boundary.
    window_seconds : float
        Longest window [s].

    Returns
    -------
    (w, psd, windows) : ((K,) rad/s, (K, nc) per Hz, int) with ``windows`` the number averaged.

    Raises
    ------
    InputError
        If no segment holds ``MIN_WINDOW_SAMPLES`` samples.
    """
    u = _columns(u)
    bounds = _segment_bounds(len(u), segments)
    if not bounds:
        raise InputError('data', f'no segment holds {MIN_WINDOW_SAMPLES} samples for an input spectrum')
    nperseg = min(int(round(window_seconds / ts)), min(b - a for a, b in bounds))
    total, windows = 0.0, 0
    for a, b in bounds:
        count = (b - a) // nperseg
        f, psd = signal.welch(u[a:a + count * nperseg], fs=1.0 / ts, window=WINDOW, nperseg=nperseg,
                              noverlap=0, detrend='linear', axis=0)
        total = total + count * psd
        windows += count
    return 2.0 * np.pi * f, total / windows, windows


def input_band(u, ts, segments=None, window_seconds=WINDOW_SECONDS):
    """The excited band of u from its spectrum against its noise floor (the module's rule).

    Returns
    -------
    ExcitedBand
        ``source`` 'spectrum'; ``edge_rad_s`` the lowest channel edge, None when a channel has no
        excited bin.
    """
    u = _columns(u)
    if not _segment_bounds(len(u), segments):
        return ExcitedBand(edge_rad_s=None, source='spectrum', channel_edges=(None,) * u.shape[1],
                           reason=f'no segment holds {MIN_WINDOW_SAMPLES} samples for a spectrum')
    w, psd, windows = input_spectrum(u, ts, segments, window_seconds)
    w, psd = w[1:], psd[1:]                       # DC is the trend's, removed per window
    factor = threshold_factor(windows, w.size)
    mean_square = np.mean(u ** 2, axis=0)
    edges = []
    for column, square in zip(psd.T, mean_square):
        floor = np.median(column)
        excited = (column > factor * floor) & (column >= DYNAMIC_RANGE * column.max())
        if np.sum(column) * (w[0] / (2 * np.pi)) <= ROUNDOFF_SHARE * square:
            excited[:] = False
        edges.append(float(w[_peak_below(column, np.flatnonzero(excited)[-1])]) if excited.any() else None)
    edge = None if any(e is None for e in edges) else min(edges)
    return ExcitedBand(edge_rad_s=edge, source='spectrum', channel_edges=tuple(edges),
                       resolution_rad_s=float(w[0]), factor=float(factor),
                       reason='' if edge is not None else 'no bin of a channel stands above its noise floor')


def _columns(u):
    u = np.asarray(u, float)
    return u[:, None] if u.ndim == 1 else u


def _segment_bounds(n, segments):
    """[(start, end)] of the segments long enough for a Welch window."""
    starts = list(segment_starts(segments, n))
    return [(a, b) for a, b in zip(starts, starts[1:] + [n]) if b - a >= MIN_WINDOW_SAMPLES]


def _peak_below(column, last):
    """The strongest bin within one main lobe below bin ``last``: the top line itself rather than
    the upper flank of its main lobe (on a falling continuum, up to ``MAIN_LOBE_BINS`` lower)."""
    first = max(0, last - MAIN_LOBE_BINS)
    return first + int(np.argmax(column[first:last + 1]))


def threshold_factor(windows, bins, false_alarm=FALSE_ALARM):
    """How far above the median floor a bin must stand: ``MIN_FACTOR``, or more where few windows
    are averaged (a noise bin of K windows is the floor times chi^2(2K) / 2K; the median of the
    same law is the floor's estimate)."""
    dof = 2 * int(windows)
    level = stats.chi2.isf(false_alarm / max(int(bins), 1), dof) / stats.chi2.median(dof)
    return max(MIN_FACTOR, float(level))
