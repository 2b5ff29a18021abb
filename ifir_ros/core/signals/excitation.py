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
"""
import numpy as np

from ifir_ros.core.errors import InputError

__all__ = ['harmonic_lines', 'flat_velocity_weights', 'schroeder_phases', 'crest_factor']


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
