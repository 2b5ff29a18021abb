"""Reference profiles of the evaluation, as functions of a time vector t (N,) [s].

(The probe's multisine excitation is designed in :mod:`.excitation`.)

Each function returns an (N,) array for a scalar amplitude, or (N, nc) for an (nc,) amplitude
(the same shape on every channel, scaled per channel).
"""
import math

import numpy as np

from ifir_ros.core.errors import InputError

__all__ = ['step', 'sinusoid', 'sum_of_cosines', 'trapezoid']


def _time(t):
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or not np.all(np.isfinite(t)):
        raise InputError('t', 'expected a finite 1-D time vector')
    return t


def _scale(base, amplitude):
    """Scale a unit (N,) shape by a scalar -> (N,) or by (nc,) -> (N, nc)."""
    amp = np.asarray(amplitude, dtype=float)
    if amp.ndim > 1 or not np.all(np.isfinite(amp)):
        raise InputError('amplitude', 'expected a finite scalar or (nc,) vector')
    return base * amp if amp.ndim == 0 else np.outer(base, amp)


def _band(w_min, w_max, n):
    if int(n) != n or n < 1:
        raise InputError('n_sines', f'must be an integer >= 1, got {n}')
    if not (0.0 < w_min <= w_max and math.isfinite(w_max)):
        raise InputError('w_min', f'need 0 < w_min <= w_max, got [{w_min}, {w_max}]')
    return np.linspace(w_min, w_max, int(n))


def step(t, amplitude, t0=0.0):
    """Step of height ``amplitude`` at t >= t0."""
    t = _time(t)
    return _scale((t >= t0).astype(float), amplitude)


def sinusoid(t, amplitude, w, phase=0.0):
    """amplitude * sin(w t + phase), w [rad/s]."""
    t = _time(t)
    return _scale(np.sin(w * t + phase), amplitude)


def sum_of_cosines(t, amplitude, w_min, w_max, n=10, seed=0):
    """Random-like profile sum_k cos(w_k t + phi_k), phi_k uniform in [0, 2 pi), scaled so that
    its peak over the given t equals ``amplitude``; w_k uniformly spaced in [w_min, w_max] rad/s.
    """
    t = _time(t)
    w = _band(float(w_min), float(w_max), n)
    phi = np.random.default_rng(seed).uniform(0.0, 2 * np.pi, w.size)
    x = np.cos(np.outer(t, w) + phi).sum(axis=1)
    peak = np.max(np.abs(x)) if x.size else 0.0
    if peak == 0.0:
        raise InputError('t', 'profile is identically zero on t')
    return _scale(x / peak, amplitude)


def _one_trapezoid(tt, t_ramp, t_flat):
    """Unit trapezoid starting at tt = 0: ramp up, flat, ramp down, then 0."""
    up = np.clip(tt / t_ramp, 0.0, 1.0)
    down = np.clip((tt - t_ramp - t_flat) / t_ramp, 0.0, 1.0)
    return up - down


def trapezoid(t, v_max, t_ramp, t_flat, t0=0.0, t_rest=None):
    """Trapezoidal velocity profile: 0 until t0, ramp to v_max in t_ramp, hold t_flat, ramp down.

    Parameters
    ----------
    t : (N,) array_like
        Time [s].
    v_max : float or (nc,) array_like
        Plateau velocity.
    t_ramp, t_flat : float
        Ramp and plateau durations [s] (t_ramp > 0, t_flat >= 0).
    t0 : float
        Start [s].
    t_rest : float, optional
        If given, the profile repeats after resting t_rest seconds, alternating its sign so that
        the net displacement returns to zero every two moves (back-and-forth point-to-point).
    """
    t = _time(t)
    if not t_ramp > 0.0 or not t_flat >= 0.0:
        raise InputError('t_ramp', 'need t_ramp > 0 and t_flat >= 0')
    tt = t - t0
    if t_rest is None:
        return _scale(_one_trapezoid(tt, t_ramp, t_flat), v_max)
    if not t_rest >= 0.0:
        raise InputError('t_rest', f'must be >= 0, got {t_rest}')
    period = 2 * t_ramp + t_flat + t_rest
    k = np.floor(tt / period)
    shape = _one_trapezoid(tt - k * period, t_ramp, t_flat)
    sign = np.where(k % 2 == 0, 1.0, -1.0)
    return _scale(np.where(tt >= 0.0, sign * shape, 0.0), v_max)
