"""Tracking metrics of the paper (NRMSE, improvement), the torque a controller asks for, and
DFT-based gain/phase estimation."""
import math

import numpy as np

from ifir_ros.core.errors import InputError
from ifir_ros.core.validation import signal_array

__all__ = ['nrmse', 'improvement_pct', 'torque_figures', 'TORQUE_FIGURE_TS', 'dft_gain_phase', 'bode_points']


def nrmse(y, y_star):
    """Normalised RMS error, paper eq. (nrmse): rms(y - y*) / rms(y*).

    Parameters
    ----------
    y : (N,) or (N, nc) array_like
        Measured closed-loop response.
    y_star : array_like, same shape
        Desired response M_r(r). For (N, nc) all channels are pooled in both sums.

    Returns
    -------
    float
    """
    y = signal_array(y, 'y')
    y_star = signal_array(y_star, 'y_star')
    if y.shape != y_star.shape:
        raise InputError('y', f'shape {y.shape} differs from y_star {y_star.shape}')
    den = np.sqrt(np.mean(y_star ** 2))
    if den == 0.0:
        raise InputError('y_star', 'is identically zero')
    return float(np.sqrt(np.mean((y - y_star) ** 2)) / den)


def improvement_pct(nrmse_pid, nrmse_ifir):
    """100 (NRMSE_PID - NRMSE_iFIR) / NRMSE_PID; positive when iFIR is better."""
    a, b = float(nrmse_pid), float(nrmse_ifir)
    if not (math.isfinite(a) and a > 0.0):
        raise InputError('nrmse_pid', f'must be finite and > 0, got {a}')
    if not math.isfinite(b):
        raise InputError('nrmse_ifir', 'not finite')
    return 100.0 * (a - b) / a


# The period the torque figures sample a command log at [s]: the 200 Hz of the joint iFIR, so a
# 1 kHz PID and a 200 Hz iFIR are judged on the same grid (a command held between ticks would
# otherwise read as a rate of zero, then a jump).
TORQUE_FIGURE_TS = 0.005


def torque_figures(tau, ts):
    """How hard and how rough a torque command is: (RMS about its mean [Nm], RMS rate [Nm/s]).

    Both on the command sampled every `TORQUE_FIGURE_TS`, pooled over the columns as a vector
    norm: the RMS of |tau(t) - mean tau| and of |tau(t) - tau(t - T)| / T. The mean is left out of
    the first (it is the gravity and posture offset the task needs, not the controller's effort).

    Parameters
    ----------
    tau : (N, n) array_like
        The command at period ``ts``, one column per commanded joint.
    ts : float
        Its period [s], dividing `TORQUE_FIGURE_TS` into a whole number.

    Returns
    -------
    (float, float)
    """
    tau = signal_array(tau, 'tau')
    tau = tau.reshape(len(tau), -1)
    step = int(round(TORQUE_FIGURE_TS / ts))
    if step < 1 or abs(step * ts - TORQUE_FIGURE_TS) > 1e-9:
        raise InputError('ts', f'{ts} s does not divide the torque figures\' {TORQUE_FIGURE_TS} s')
    sampled = tau[::step]
    if len(sampled) < 2:
        raise InputError('tau', f'{len(tau)} samples hold fewer than two at {TORQUE_FIGURE_TS} s')
    spread = sampled - sampled.mean(axis=0)
    rate = np.diff(sampled, axis=0) / TORQUE_FIGURE_TS
    return (float(np.sqrt(np.mean(np.sum(spread ** 2, axis=1)))),
            float(np.sqrt(np.mean(np.sum(rate ** 2, axis=1)))))


def dft_gain_phase(r, y, ts, w, settle=0.0):
    """Gain and phase of y relative to r at one frequency by a single-bin DFT.

    The DFT runs over the largest whole number of periods of w available after ``settle``
    seconds (rounded to whole samples), so a stationary sinusoid leaks almost nothing.

    Parameters
    ----------
    r, y : (N,) or (N, nc) array_like
        Reference and response at the same instants; channels are paired (y_i vs r_i).
    ts : float
        Sample period [s].
    w : float
        Frequency [rad/s].
    settle : float, optional
        Seconds to skip first (transient).

    Returns
    -------
    gain : float or (nc,) ndarray
        |Y(w)| / |R(w)|.
    phase : float or (nc,) ndarray
        angle(Y(w) / R(w)) [rad], in (-pi, pi].
    """
    r = signal_array(r, 'r')
    y = signal_array(y, 'y')
    if r.shape != y.shape:
        raise InputError('y', f'shape {y.shape} differs from r {r.shape}')
    ts, w, settle = float(ts), float(w), float(settle)
    if not ts > 0.0:
        raise InputError('ts', 'must be > 0')
    if not w > 0.0:
        raise InputError('w', 'must be > 0')
    n0 = int(math.ceil(settle / ts - 1e-9))
    period = 2 * np.pi / w
    periods = math.floor((r.shape[0] - n0) * ts / period + 1e-9)
    if n0 < 0 or periods < 1:
        raise InputError('settle', 'less than one period of w remains after settle')
    n = min(int(round(periods * period / ts)), r.shape[0] - n0)
    kernel = np.exp(-1j * w * ts * np.arange(n))
    R = kernel @ r[n0:n0 + n]
    Y = kernel @ y[n0:n0 + n]
    if np.any(np.abs(R) == 0.0):
        raise InputError('r', f'has no content at w = {w} rad/s')
    ratio = Y / R
    gain, phase = np.abs(ratio), np.angle(ratio)
    if r.ndim == 1:
        return float(gain), float(phase)
    return gain, phase


def bode_points(experiments, ts, settle=0.0):
    """Sampled Bode diagram from single-frequency experiments.

    Parameters
    ----------
    experiments : iterable of (w, r, y)
        Frequency [rad/s] and the recorded reference and response of each test.
    ts : float
        Sample period [s].
    settle : float, optional
        Seconds skipped at the start of each test.

    Returns
    -------
    w : (K,) ndarray
        Frequencies [rad/s], in the given order.
    gain : (K,) or (K, nc) ndarray
    phase : (K,) or (K, nc) ndarray
        Unwrapped along K [rad].
    """
    ws, gains, phases = [], [], []
    for w, r, y in experiments:
        g, p = dft_gain_phase(r, y, ts, w, settle)
        ws.append(float(w))
        gains.append(g)
        phases.append(p)
    if not ws:
        raise InputError('experiments', 'empty')
    return np.array(ws), np.array(gains), np.unwrap(np.array(phases), axis=0)
