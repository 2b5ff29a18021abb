"""Broadband probe excitation: quasi-logarithmic harmonic lines, flat-velocity amplitudes, low crest.

The paper's probe puts ten equal lines in [1, 10] rad/s. The iFIR's taps then see nothing of the
band where the closed loop must work (a first-order reference model 1/(tau s + 1) with tau = 0.05 s
has its bandwidth at 20 rad/s). This module designs the lines of a periodic multisine that spans a
wider band, as pure functions of the design parameters:

- `harmonic_lines`: log-spaced target frequencies in [w_min, w_max], each snapped to a whole
  multiple of the base frequency w0 = 2 pi / T, duplicates dropped (a quasi-logarithmic grid: dense
  harmonics at the low end, log-spaced above). Every line completes a whole number of cycles in T,
  so a record of whole periods is exactly periodic (period IV, period averaging, leak-free DFT).
- `flat_velocity_weights`: relative amplitudes A_i proportional to 1/w_i, so each line contributes
  the same velocity amplitude: the low lines keep large displacements (motion well above the
  friction band) and the high lines stay within speed and torque.
- `schroeder_phases`: Schroeder's phase rule for an arbitrary power spectrum, which keeps the crest
  factor low so the limits bound the peak and not one unlucky alignment of the lines.

`MultisineDesign` puts them together, beside the paper's ten equal lines, into the probe's
multisine (`multisine_shape` evaluates it); `icosahedron_axes` are the Cartesian probe's directions.
"""
from dataclasses import dataclass

import numpy as np

from ifir_ros.core.errors import InputError
from ifir_ros.core.validation import positive

__all__ = ['harmonic_lines', 'flat_velocity_weights', 'schroeder_phases', 'crest_factor', 'DESIGNS',
           'MultisineDesign', 'multisine_shape', 'icosahedron_axes']


def harmonic_lines(w_min, w_max, n_lines, period):
    """Quasi-logarithmic harmonic indices of a multisine with period ``period``.

    Parameters
    ----------
    w_min, w_max : float
        Band [rad/s], 0 < w_min <= w_max; w_min must be at least the base frequency 2 pi / period.
    n_lines : int
        Least number of distinct lines wanted (>= 1).
    period : float
        T [s]; the lines are k * 2 pi / T with integer k.

    Returns
    -------
    (n,) ndarray of int
        Increasing harmonic indices k, n >= n_lines: the fewest log-spaced targets in [w_min, w_max]
        whose snapped harmonics are n_lines distinct ones.

    Raises
    ------
    InputError
        If the band holds fewer than n_lines harmonics of 2 pi / T.
    """
    if not (0.0 < w_min <= w_max and np.isfinite(w_max)):
        raise InputError('broadband_w_min', f'need 0 < w_min <= w_max, got [{w_min}, {w_max}]')
    if int(n_lines) != n_lines or n_lines < 1:
        raise InputError('broadband_lines', f'must be an integer >= 1, got {n_lines}')
    w0 = 2.0 * np.pi / period
    k_lo, k_hi = max(int(round(w_min / w0)), 1), int(round(w_max / w0))
    if k_hi - k_lo + 1 < n_lines:
        raise InputError('broadband_lines', f'[{w_min:g}, {w_max:g}] rad/s holds only '
                                            f'{max(k_hi - k_lo + 1, 0)} harmonics of {w0:.4g} rad/s')
    for targets in range(int(n_lines), k_hi - k_lo + 2):
        k = np.unique(np.round(np.geomspace(k_lo, k_hi, targets)).astype(int))
        if k.size >= n_lines:
            return k
    return np.arange(k_lo, k_hi + 1)


def flat_velocity_weights(w):
    """Relative line amplitudes A_i = w_1 / w_i (the lowest line has weight 1; flat velocity)."""
    w = np.asarray(w, dtype=float)
    if w.ndim != 1 or w.size == 0 or np.any(w <= 0) or not np.all(np.isfinite(w)):
        raise InputError('w', 'expected positive finite frequencies')
    return w.min() / w


def schroeder_phases(k, weights):
    """Schroeder's low-crest phases for lines at harmonics k with amplitudes ``weights``.

    phi_i = -2 pi sum_{l < i} (k_i - k_l) p_l, with p_l = A_l^2 / sum A^2 the relative power of
    line l (the rule for an arbitrary amplitude spectrum, written on the harmonic index so that it
    holds for a sparse grid too).

    Parameters
    ----------
    k : (n,) array_like of int
        Increasing harmonic indices.
    weights : (n,) array_like
        Line amplitudes (any scale).

    Returns
    -------
    (n,) ndarray
        Phases [rad] in [0, 2 pi), the first 0.
    """
    k = np.asarray(k, dtype=float)
    a = np.asarray(weights, dtype=float)
    if k.shape != a.shape or k.ndim != 1:
        raise InputError('weights', f'expected one weight per line ({k.size}), got shape {a.shape}')
    p = a ** 2 / np.sum(a ** 2)
    phases = np.array([-2.0 * np.pi * np.sum((k[i] - k[:i]) * p[:i]) for i in range(k.size)])
    return np.mod(phases, 2.0 * np.pi)


def crest_factor(x):
    """Peak over RMS of a sampled signal (axis 0); sqrt(2) for one sine."""
    x = np.asarray(x, dtype=float)
    return np.abs(x).max(axis=0) / np.sqrt(np.mean(x ** 2, axis=0))


DESIGNS = ('paper', 'broadband')
PERIOD_GRID = 0.01   # [s] the multisine period is a multiple of this


@dataclass(frozen=True)
class MultisineDesign:
    """The probe's multisine: its lines, their relative amplitudes and phases, and its period.

    Attributes
    ----------
    design : {'paper', 'broadband'}
        ``paper``: the paper's protocol, ``n_sines`` equal lines uniformly spaced in
        [``w_min``, ``w_max``] rad/s, phases uniformly spaced in [0, pi]. ``broadband``: at least
        ``broadband_lines`` quasi-logarithmic harmonic lines in [``broadband_w_min``,
        ``broadband_w_max``] rad/s (`harmonic_lines`), amplitudes proportional to 1/w (every line
        the same velocity, `flat_velocity_weights`), Schroeder phases of that flat velocity
        spectrum (`schroeder_phases`); the period is 2 pi / broadband_w_min on the 10 ms grid.
    n_sines, w_min, w_max : int, float, float
        The paper design's lines.
    broadband_lines, broadband_w_min, broadband_w_max : int, float, float
        The broadband design's lines.

    Raises
    ------
    InputError
        Naming the field that is out of range, or ``broadband_lines`` when the band holds too few.
    """

    design: str = 'broadband'
    n_sines: int = 10
    w_min: float = 1.0
    w_max: float = 10.0
    broadband_lines: int = 24
    broadband_w_min: float = 1.0
    broadband_w_max: float = 100.0

    def __post_init__(self):
        for key in ('w_min', 'w_max'):
            object.__setattr__(self, key, positive(key, getattr(self, key)))
        if self.w_max < self.w_min:
            raise InputError('w_max', 'must be >= w_min')
        if not isinstance(self.n_sines, (int, np.integer)) or self.n_sines < 1:
            raise InputError('n_sines', 'must be an integer >= 1')
        if self.design not in DESIGNS:
            raise InputError('design', f'expected one of {DESIGNS}, got {self.design!r}')
        if self.design == 'broadband':
            if not isinstance(self.broadband_lines, (int, np.integer)) or self.broadband_lines < 1:
                raise InputError('broadband_lines', 'must be an integer >= 1')
            for key in ('broadband_w_min', 'broadband_w_max'):
                object.__setattr__(self, key, positive(key, getattr(self, key)))
            if self.broadband_w_max < self.broadband_w_min:
                raise InputError('broadband_w_max', 'must be >= broadband_w_min')
            self.harmonics   # raises InputError when the band holds too few lines

    @property
    def period(self):
        """Common period T of the multisine [s], a whole number of 10 ms (so of every sample grid).

        The paper's frequencies, uniformly spaced by dw in [w_min, w_max], repeat every 2 pi/dw
        (6.283 s for 10 sines in [1, 10] rad/s), which is no whole number of samples. Snapping T to
        10 ms makes the excitation exactly periodic at 1 kHz and at the controller rate, so one
        period shifted is an instrument with independent noise (instrumental-variable VRFT). The
        broadband lines are harmonics of 2 pi / T with T = 2 pi / broadband_w_min on the same grid.
        """
        if self.design == 'broadband':
            return max(round(2 * np.pi / self.broadband_w_min / PERIOD_GRID), 1) * PERIOD_GRID
        dw = (self.w_max - self.w_min) / (self.n_sines - 1) if self.n_sines > 1 else self.w_min
        return max(round(2 * np.pi / dw / PERIOD_GRID), 1) * PERIOD_GRID

    @property
    def harmonics(self):
        """(n,) int: each line's number of cycles per period T."""
        if self.design == 'broadband':
            return harmonic_lines(self.broadband_w_min, self.broadband_w_max, self.broadband_lines,
                                  self.period)
        w0 = 2 * np.pi / self.period
        k = np.maximum(np.round(np.linspace(self.w_min, self.w_max, self.n_sines) / w0), 1)
        return k.astype(int)

    @property
    def frequencies(self):
        """(n,) excitation frequencies [rad/s]: the design's grid snapped to 2 pi k/T."""
        return self.harmonics * (2 * np.pi / self.period)

    @property
    def line_weights(self):
        """(n,) relative line amplitudes: 1 (paper) or w_1 / w_i (broadband: flat velocity)."""
        if self.design == 'broadband':
            return flat_velocity_weights(self.frequencies)
        return np.ones(self.n_sines)

    @property
    def phases(self):
        """(n,) phase shifts [rad]: uniform in [0, pi] (paper) or Schroeder's (broadband)."""
        if self.design == 'broadband':
            return schroeder_phases(self.harmonics, self.line_weights * self.frequencies)
        return np.linspace(0.0, np.pi, self.n_sines)

    def channel_phases(self, channel, n_channels):
        """Phases of probed channel ``channel`` of ``n_channels``, distinct so joints do not move
        in unison: the paper's phase order rolled by the channel, or the broadband signal shifted
        by channel/n_channels of a period (a time shift keeps its crest factor)."""
        if self.design == 'broadband':
            return np.mod(self.phases + 2 * np.pi * self.harmonics * channel / n_channels,
                          2 * np.pi)
        return np.roll(self.phases, channel)


def multisine_shape(t, w, phases, weights=1.0):
    """Multisine of relative line amplitudes ``weights`` and its time derivative at times t.

    Parameters
    ----------
    t : (N,) ndarray [s]
    w, phases : (n,) ndarray [rad/s], [rad]
    weights : float or (n,) ndarray
        a_i; 1 gives the unit-amplitude multisine (multiplying by 1 is exact, so the sum is the
        same to the bit).

    Returns
    -------
    s, ds : (N,) ndarray
        sum_i a_i sin(w_i t + phi_i) and sum_i a_i w_i cos(w_i t + phi_i) [1/s].
    """
    arg = np.outer(np.asarray(t, float), w) + phases
    return (np.sin(arg) * weights).sum(axis=1), (np.cos(arg) * (w * weights)).sum(axis=1)


def icosahedron_axes():
    """The six axes of a regular icosahedron: evenly spread unit directions, shape (6, 3)."""
    phi = (1.0 + np.sqrt(5.0)) / 2.0
    axes = np.array([[0, 1, phi], [0, -1, phi], [1, phi, 0], [-1, phi, 0], [phi, 0, 1],
                     [phi, 0, -1]], dtype=float)
    return axes / np.linalg.norm(axes, axis=1, keepdims=True)
