"""What a controller file describes (iFIR or PID), and the streaming controller built from it."""
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from ifir_ros.core.errors import InputError
from ifir_ros.core.controllers.ifir import IFIRController
from ifir_ros.core.controllers.pid import PIDController

__all__ = ['ControllerSpec', 'make_controller']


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
