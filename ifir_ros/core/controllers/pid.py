"""Discrete PID controller exactly as docs/interfaces.md "PID in a controller file".

u(t) = Kp e(t) + ts Ki sum_{j<=t} e(j) + d(t), with
d(t) = Kd (e(t) - e(t-1)) / ts                          when tau_f = 0, else
d(t) = (tau_f d(t-1) + Kd (e(t) - e(t-1))) / (tau_f + ts)  (backward-Euler filtered derivative).
At the first step after a reset e(t-1) is taken equal to e(t): no derivative kick.
"""
import math
from dataclasses import dataclass

import numpy as np

from ifir_ros.core.errors import InputError
from ifir_ros.core.validation import finite_array, sample_time

__all__ = ['PIDState', 'PIDController', 'pid_filter', 'as_gains']


@dataclass
class PIDState:
    """Snapshot of a :class:`PIDController`.

    Attributes
    ----------
    z : (nc,) ndarray
        Integral term ts Ki sum e (output units).
    d : (nc,) ndarray
        Derivative term at the last step (output units).
    e_prev : (nc,) ndarray
        Last error.
    primed : bool
        False right after a reset (the next step uses e_prev = e).
    """

    z: np.ndarray
    d: np.ndarray
    e_prev: np.ndarray
    primed: bool


def as_gains(kp, ki, kd):
    """Bring PID gains to (nc, nc) matrices.

    Scalars are SISO gains, or ``s * I`` when another gain fixes nc > 1.

    Returns
    -------
    kp, ki, kd : (nc, nc) ndarray each

    Raises
    ------
    InputError
        Naming ``kp``, ``ki`` or ``kd`` on a wrong shape or non-finite value.
    """
    gains = {name: finite_array(g, name) for name, g in (('kp', kp), ('ki', ki), ('kd', kd))}
    sizes = {g.shape[0] for g in gains.values() if g.ndim == 2}
    nc = sizes.pop() if len(sizes) == 1 else 1
    if sizes:
        raise InputError('kd', 'gain matrices have different sizes')
    out = []
    for name, g in gains.items():
        if g.ndim == 0:
            g = g * np.eye(nc)
        if g.shape != (nc, nc):
            raise InputError(name, f'expected a scalar or a ({nc}, {nc}) matrix, got {g.shape}')
        out.append(g)
    return tuple(out)


def _check_clamp(u_clamp, nc):
    if u_clamp is None:
        return None
    try:
        lo, hi = u_clamp
    except (TypeError, ValueError):
        raise InputError('u_clamp', 'expected [lo, hi]') from None
    lo = finite_array(lo, 'u_clamp') * np.ones(nc)
    hi = finite_array(hi, 'u_clamp') * np.ones(nc)
    if lo.shape != (nc,) or hi.shape != (nc,):
        raise InputError('u_clamp', f'bounds must be scalars or ({nc},)')
    if np.any(lo >= hi):
        raise InputError('u_clamp', 'needs lo < hi')
    return lo, hi


def _check_tau(tau):
    try:
        tau = float(tau)
    except (TypeError, ValueError):
        raise InputError('derivative_filter_tau', 'not a number') from None
    if not (math.isfinite(tau) and tau >= 0.0):
        raise InputError('derivative_filter_tau', f'must be finite and >= 0, got {tau}')
    return tau


class PIDController:
    """Streaming PID with optional filtered derivative, output clamp and anti-windup.

    Parameters
    ----------
    kp, ki, kd : float or (nc, nc) array_like
        Proportional [u/e], integral [u/(e s)] and derivative [u s/e] gains.
    ts : float
        Sample period [s].
    derivative_filter_tau : float, optional
        Derivative filter time constant tau_f [s]; 0 (default) means a raw difference.
    u_clamp : (lo, hi), optional
        Output limits, scalars or (nc,) each; None (default) means no clamp.
    antiwindup : bool, optional
        Conditional integration (default True): a channel whose clamped output saturates and
        whose integral increment points further into saturation does not integrate that step.
    """

    def __init__(self, kp, ki, kd, ts, derivative_filter_tau=0.0, u_clamp=None, antiwindup=True):
        self._ts = sample_time(ts)
        self._kp, self._ki, self._kd = as_gains(kp, ki, kd)
        self._tau = _check_tau(derivative_filter_tau)
        self._clamp = _check_clamp(u_clamp, self.nc)
        self._antiwindup = bool(antiwindup)
        self.reset()

    @property
    def nc(self):
        """int: number of channels."""
        return self._kp.shape[0]

    @property
    def ts(self):
        """float: sample period [s]."""
        return self._ts

    @property
    def kp(self):
        """(nc, nc) ndarray: copy of Kp."""
        return self._kp.copy()

    @property
    def ki(self):
        """(nc, nc) ndarray: copy of Ki."""
        return self._ki.copy()

    @property
    def kd(self):
        """(nc, nc) ndarray: copy of Kd."""
        return self._kd.copy()

    def reset(self):
        """Zero the integral and derivative states; the next step has no derivative kick."""
        self._z = np.zeros(self.nc)
        self._d = np.zeros(self.nc)
        self._e_prev = np.zeros(self.nc)
        self._primed = False
        self._u_raw = np.zeros(self.nc)

    def _check_error(self, e):
        e = np.asarray(e, dtype=float)
        if e.ndim == 0 and self.nc == 1:
            e = e.reshape(1)
        if e.shape != (self.nc,):
            raise InputError('e', f'expected shape ({self.nc},), got {e.shape}')
        if not math.isfinite(e.sum()):
            raise InputError('e', 'not finite')
        return e

    def _derivative(self, e):
        de = self._kd @ (e - self._e_prev) if self._primed else np.zeros(self.nc)
        if self._tau == 0.0:
            return de / self._ts
        return (self._tau * self._d + de) / (self._tau + self._ts)

    def step(self, e):
        """Advance one sample.

        Parameters
        ----------
        e : (nc,) array_like or float (nc=1)
            Tracking error r - y.

        Returns
        -------
        u : (nc,) ndarray
            Clamped controller output.
        """
        e = self._check_error(e)
        d = self._derivative(e)
        p = self._kp @ e
        dz = self._ts * (self._ki @ e)
        u_raw = p + self._z + dz + d
        if self._clamp is not None and self._antiwindup:
            lo, hi = self._clamp
            # Integrating would deepen the saturation: hold the integral in that channel.
            hold = ((u_raw > hi) & (dz > 0.0)) | ((u_raw < lo) & (dz < 0.0))
            dz[hold] = 0.0
            u_raw = p + self._z + dz + d
        self._z += dz
        self._d = d
        self._e_prev = e.copy()
        self._primed = True
        self._u_raw = u_raw
        if self._clamp is None:
            return u_raw.copy()
        return np.clip(u_raw, *self._clamp)

    def get_state(self):
        """Return a :class:`PIDState` copy."""
        return PIDState(z=self._z.copy(), d=self._d.copy(), e_prev=self._e_prev.copy(),
                        primed=self._primed)

    def set_state(self, state):
        """Restore a state from :meth:`get_state`."""
        vals = {}
        for name in ('z', 'd', 'e_prev'):
            v = finite_array(getattr(state, name), name)
            if v.shape != (self.nc,):
                raise InputError(name, f'expected shape ({self.nc},), got {v.shape}')
            vals[name] = v
        self._z, self._d, self._e_prev = vals['z'], vals['d'], vals['e_prev']
        self._primed = bool(state.primed)
        self._u_raw = self._kp @ self._e_prev + self._z + self._d if self._primed else np.zeros(self.nc)

    def swap(self, kp, ki, kd):
        """Replace the gains bumplessly: the integral absorbs the change of the P term.

        The derivative state is kept, so the unclamped output at the last instant is unchanged:
        ``z_new = u_last - Kp_new e_last - d_last``.
        """
        kp, ki, kd = as_gains(kp, ki, kd)
        if kp.shape[0] != self.nc:
            raise InputError('kp', f'nc changes from {self.nc} to {kp.shape[0]}')
        self._kp, self._ki, self._kd = kp, ki, kd
        if self._primed:
            self._z = self._u_raw - kp @ self._e_prev - self._d


def pid_filter(kp, ki, kd, ts, e, derivative_filter_tau=0.0):
    """Batch PID output from a reset state, without clamp (reference for :class:`PIDController`).

    Parameters
    ----------
    kp, ki, kd : float or (nc, nc) array_like
    ts : float
        Sample period [s].
    e : (N, nc) or (N,) array_like
    derivative_filter_tau : float, optional

    Returns
    -------
    u : ndarray, same shape as e
    """
    from scipy import signal   # here, not at the top: importing it costs the nodes ~2 s of start-up
    kp, ki, kd = as_gains(kp, ki, kd)
    ts = sample_time(ts)
    tau = _check_tau(derivative_filter_tau)
    e = finite_array(e, 'e')
    squeeze = e.ndim == 1
    e2 = e.reshape(-1, 1) if squeeze else e
    if e2.ndim != 2 or e2.shape[1] != kp.shape[0]:
        raise InputError('e', f'expected shape (N, {kp.shape[0]}), got {e.shape}')
    diff = np.diff(e2, axis=0, prepend=e2[:1])   # first difference 0: no kick
    # x(t) = (tau x(t-1) + diff(t)) / (tau + ts); d = Kd x. For tau = 0 this is diff / ts.
    x = signal.lfilter([1.0 / (tau + ts)], [1.0, -tau / (tau + ts)], diff, axis=0)
    u = e2 @ kp.T + ts * np.cumsum(e2, axis=0) @ ki.T + x @ kd.T
    return u.reshape(-1) if squeeze else u
