"""What a controller file describes (iFIR or PID), and the streaming controller built from it."""
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from ifir_ros.core.errors import InputError
from ifir_ros.core.controllers.ifir import IFIRController
from ifir_ros.core.controllers.pid import PIDController
from ifir_ros.core.vrft.smoothness import band_frequencies

__all__ = ['ControllerSpec', 'make_controller', 'frequency_response', 'band_gains']


@dataclass
class ControllerSpec:
    """Contents of a controller .yaml (docs/interfaces.md).

    Attributes
    ----------
    kind : str
        'ifir' or 'pid'.
    ts : float
        Sample period [s].
    nc : int
        Channels.
    order : int or None
        FIR length m (ifir).
    H : (m, nc, nc) ndarray or None
    Gamma : (nc, nc) ndarray or None
        Symmetric positive semidefinite (ifir).
    kp, ki, kd : (nc, nc) ndarray or None
        PID gains.
    derivative_filter_tau : float
        PID derivative filter [s] (0: none).
    u_clamp : [lo, hi] or None
    reference_model, passivity, training : dict
        Kept as read; passivity is not re-certified here.
    """

    kind: str
    ts: float
    nc: int
    order: Optional[int] = None
    H: Optional[np.ndarray] = None
    Gamma: Optional[np.ndarray] = None
    kp: Optional[np.ndarray] = None
    ki: Optional[np.ndarray] = None
    kd: Optional[np.ndarray] = None
    derivative_filter_tau: float = 0.0
    u_clamp: Optional[list] = None
    reference_model: dict = field(default_factory=dict)
    passivity: dict = field(default_factory=dict)
    training: dict = field(default_factory=dict)


def make_controller(spec):
    """Build the streaming controller a spec describes.

    Returns
    -------
    IFIRController or PIDController
    """
    if spec.kind == 'ifir':
        return IFIRController(spec.H, spec.Gamma, spec.ts)
    if spec.kind == 'pid':
        return PIDController(spec.kp, spec.ki, spec.kd, spec.ts,
                             derivative_filter_tau=spec.derivative_filter_tau,
                             u_clamp=spec.u_clamp)
    raise InputError('kind', f"unknown controller kind {spec.kind!r} (expected 'ifir' or 'pid')")


def frequency_response(spec, w):
    """C(e^{j w ts}) of the controller a spec describes, in closed form.

    iFIR: sum_k H_k z^k + ts Gamma / (1 - z); PID: Kp + ts Ki / (1 - z) + Kd (1 - z) /
    ((tau_f + ts) - tau_f z), with z = e^{-j w ts} (one sample's delay), as the streaming
    controllers compute them (the integral includes the current sample; the derivative is the
    backward difference through the filter tau_f).

    Parameters
    ----------
    spec : ControllerSpec
    w : (K,) array_like
        Frequencies [rad/s], in (0, pi / ts].

    Returns
    -------
    (K, nc, nc) complex ndarray
    """
    w = np.asarray(w, float).reshape(-1)
    z = np.exp(-1j * w * spec.ts)[:, None, None]
    if spec.kind == 'ifir':
        H = np.asarray(spec.H, float)
        taps = np.einsum('wk,kij->wij', z[:, 0, 0][:, None] ** np.arange(H.shape[0]), H)
        return taps + spec.ts * np.asarray(spec.Gamma, float) / (1.0 - z)
    tau = float(spec.derivative_filter_tau or 0.0)
    return (np.asarray(spec.kp, float) + spec.ts * np.asarray(spec.ki, float) / (1.0 - z)
            + np.asarray(spec.kd, float) * (1.0 - z) / ((tau + spec.ts) - tau * z))


def band_gains(spec, w_lo, w_hi=None):
    """(RMS, peak) over [w_lo, w_hi] of |C|_F, on the band grid the fit's price uses
    (``vrft.smoothness.band_frequencies``): the controller's gain above the loop's band, the torque
    it makes of measurement noise there. ``w_hi`` defaults to pi / ts and is at most that (a PID
    at 1 kHz is judged on a 200 Hz iFIR's band by giving that iFIR's pi / ts).

    Returns
    -------
    (float, float), or None when w_lo >= w_hi.
    """
    w_hi = np.pi / spec.ts if w_hi is None else min(float(w_hi), np.pi / spec.ts)
    if w_lo >= w_hi:
        return None
    response = frequency_response(spec, band_frequencies(w_lo, w_hi))
    gain = np.sqrt(np.sum(np.abs(response) ** 2, axis=(1, 2)))
    return float(np.sqrt(np.mean(gain ** 2))), float(np.max(gain))
