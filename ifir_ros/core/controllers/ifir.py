"""iFIR controller: an FIR filter in parallel with a backward-Euler integrator (paper, Definition 1).

u(t) = sum_{k<m} H[k] e(t-k) + ts * Gamma * sum_{j<=t} e(j).

The integral includes e(t) (backward Euler, ts / (1 - z^-1)): its real part on the unit circle is
+ts/2, which keeps the integrator passive; the forward-Euler form would not be.
"""
import math
from dataclasses import dataclass

import numpy as np

from ifir_ros.core.errors import InputError
from ifir_ros.core.validation import finite_array, sample_time

__all__ = ['IFIRState', 'IFIRController', 'ifir_filter', 'as_coefficients']


@dataclass
class IFIRState:
    """Snapshot of an :class:`IFIRController`.

    Attributes
    ----------
    window : (m, nc) ndarray
        The last m errors, newest first: ``window[k] = e(t-k)``.
    z : (nc,) ndarray
        Integrator output ``ts * Gamma * sum_{j<=t} e(j)`` (same units as u).
    """

    window: np.ndarray
    z: np.ndarray


def as_coefficients(H, Gamma):
    """Validate iFIR coefficients and bring them to matrix form.

    Parameters
    ----------
    H : array_like, (m, nc, nc) or (m,) for SISO
        FIR coefficients H[k][i][j].
    Gamma : array_like, (nc, nc), or scalar for SISO
        Integral gain.

    Returns
    -------
    H : (m, nc, nc) ndarray
    Gamma : (nc, nc) ndarray

    Raises
    ------
    InputError
        On wrong shapes, m < 1 or non-finite values (field ``H`` or ``Gamma``).
    """
    H = finite_array(H, 'H')
    if H.ndim == 1:
        H = H.reshape(-1, 1, 1)
    if H.ndim != 3 or H.shape[1] != H.shape[2]:
        raise InputError('H', f'expected shape (m, nc, nc) or (m,), got {H.shape}')
    if H.shape[0] < 1:
        raise InputError('H', 'order m must be >= 1')
    nc = H.shape[1]
    if nc < 1:
        raise InputError('H', 'nc must be >= 1')
    Gamma = finite_array(Gamma, 'Gamma')
    if Gamma.ndim == 0 and nc == 1:
        Gamma = Gamma.reshape(1, 1)
    if Gamma.shape != (nc, nc):
        raise InputError('Gamma', f'expected shape ({nc}, {nc}), got {Gamma.shape}')
    return H, Gamma


class IFIRController:
    """Streaming iFIR controller with O(m nc^2) steps and bumpless coefficient swaps.

    Parameters
    ----------
    H : array_like, (m, nc, nc) or (m,)
        FIR coefficients; ``H[k]`` multiplies e(t-k).
    Gamma : array_like, (nc, nc) or scalar
        Integral gain [u units per (e units * s)].
    ts : float
        Sample period [s].

    Notes
    -----
    The error history sits in a buffer of length 2m, each sample written at ``idx`` and
    ``idx + m``, so that ``buf[idx:idx+m]`` is always the contiguous window, newest first; the
    FIR output is then one matvec with H laid out as an (nc, m*nc) matrix in window order.
    """

    def __init__(self, H, Gamma, ts):
        self._ts = sample_time(ts)
        self._set_coefficients(*as_coefficients(H, Gamma))
        self._buf = np.zeros((2 * self.order, self.nc))
        self._idx = 0
        self._z = np.zeros(self.nc)
        self._dz = np.zeros(self.nc)

    def _set_coefficients(self, H, Gamma):
        self._H = H
        self._Gamma = Gamma
        m, nc, _ = H.shape
        # Hmat[i, k*nc + j] = H[k][i][j], matching window.reshape(-1)[k*nc + j] = e_j(t-k).
        self._Hmat = np.ascontiguousarray(H.transpose(1, 0, 2).reshape(nc, m * nc))
        self._tsGamma = np.ascontiguousarray(self._ts * Gamma)

    # -- properties ------------------------------------------------------------------------
    @property
    def nc(self):
        """int: number of channels."""
        return self._H.shape[1]

    @property
    def order(self):
        """int: FIR length m."""
        return self._H.shape[0]

    @property
    def ts(self):
        """float: sample period [s]."""
        return self._ts

    @property
    def H(self):
        """(m, nc, nc) ndarray: copy of the FIR coefficients."""
        return self._H.copy()

    @property
    def Gamma(self):
        """(nc, nc) ndarray: copy of the integral gain."""
        return self._Gamma.copy()

    # -- streaming -------------------------------------------------------------------------
    def _window(self):
        return self._buf[self._idx:self._idx + self.order]

    def _check_error(self, e):
        if np.ndim(e) == 0:
            if self.nc != 1:
                raise InputError('e', f'scalar error given to a controller with nc={self.nc}')
            value = float(e)
            if not math.isfinite(value):
                raise InputError('e', 'not finite')
            return value
        e = np.asarray(e, dtype=float)
        if e.shape != (self.nc,):
            raise InputError('e', f'expected shape ({self.nc},), got {e.shape}')
        # A scalar sum is finite iff every entry is (barring overflow near 1e308); avoids a
        # per-step boolean array.
        if not math.isfinite(e.sum()):
            raise InputError('e', 'not finite')
        return e

    def step(self, e):
        """Advance one sample.

        Parameters
        ----------
        e : (nc,) array_like or float (nc=1)
            Tracking error r - y at this instant.

        Returns
        -------
        u : (nc,) ndarray
            Controller output for this instant.
        """
        e = self._check_error(e)
        m = self.order
        self._idx = (self._idx - 1) % m
        self._buf[self._idx] = e
        self._buf[self._idx + m] = e
        np.dot(self._tsGamma, self._buf[self._idx], out=self._dz)
        self._z += self._dz
        u = self._Hmat @ self._window().reshape(-1)
        u += self._z
        return u

    def reset(self):
        """Forget the error history and zero the integrator."""
        self._buf[:] = 0.0
        self._idx = 0
        self._z[:] = 0.0

    def get_state(self):
        """Return an :class:`IFIRState` copy of the history and integrator."""
        return IFIRState(window=self._window().copy(), z=self._z.copy())

    def set_state(self, state):
        """Restore a state from :meth:`get_state` (window (m, nc) newest first, z (nc,))."""
        window = finite_array(state.window, 'window')
        z = finite_array(state.z, 'z')
        if window.shape != (self.order, self.nc):
            raise InputError('window', f'expected shape ({self.order}, {self.nc}), got {window.shape}')
        if z.shape != (self.nc,):
            raise InputError('z', f'expected shape ({self.nc},), got {z.shape}')
        self._idx = 0
        self._buf[:self.order] = window
        self._buf[self.order:] = window
        self._z[:] = z

    def last_output(self):
        """(nc,) ndarray: the output the current state produced at the last step (0 after reset)."""
        return self._Hmat @ self._window().reshape(-1) + self._z

    def swap(self, H, Gamma):
        """Replace the coefficients without a jump in the output.

        With the same error history, the new FIR output at the last instant plus the new
        integrator state equals the last output: ``z_new = u_last - FIR_new(history)``. The order
        may change; a longer filter sees zeros before the retained history.

        Parameters
        ----------
        H : array_like, (m', nc, nc) or (m',)
        Gamma : array_like, (nc, nc) or scalar
        """
        H, Gamma = as_coefficients(H, Gamma)
        if H.shape[1] != self.nc:
            raise InputError('H', f'nc changes from {self.nc} to {H.shape[1]}')
        u_last = self.last_output()
        window = self._window().copy()
        m_new = H.shape[0]
        self._set_coefficients(H, Gamma)
        keep = min(m_new, window.shape[0])
        self._buf = np.zeros((2 * m_new, self.nc))
        self._buf[:keep] = window[:keep]
        self._buf[m_new:m_new + keep] = window[:keep]
        self._idx = 0
        self._z[:] = u_last - self._Hmat @ self._window().reshape(-1)

    # -- analysis --------------------------------------------------------------------------
    def frequency_response(self, theta):
        """FIR part's frequency response sum_k H_k exp(-j k theta).

        Parameters
        ----------
        theta : (K,) array_like
            Normalised frequencies [rad/sample] (theta = w * ts).

        Returns
        -------
        (K, nc, nc) complex ndarray
        """
        theta = finite_array(theta, 'theta').reshape(-1)
        phase = np.exp(-1j * np.outer(theta, np.arange(self.order)))
        return np.einsum('tk,kij->tij', phase, self._H)


def ifir_filter(H, Gamma, ts, e):
    """Batch iFIR output from zero initial state (reference for the streaming controller).

    Parameters
    ----------
    H : array_like, (m, nc, nc) or (m,)
    Gamma : array_like, (nc, nc) or scalar
    ts : float
        Sample period [s].
    e : (N, nc) or (N,) array_like
        Error sequence.

    Returns
    -------
    u : ndarray, same shape as e
    """
    from scipy import signal   # here, not at the top: importing it costs the nodes ~2 s of start-up
    H, Gamma = as_coefficients(H, Gamma)
    ts = sample_time(ts)
    e = finite_array(e, 'e')
    squeeze = e.ndim == 1
    e2 = e.reshape(-1, 1) if squeeze else e
    nc = H.shape[1]
    if e2.ndim != 2 or e2.shape[1] != nc:
        raise InputError('e', f'expected shape (N, {nc}), got {e.shape}')
    u = ts * np.cumsum(e2, axis=0) @ Gamma.T
    for i in range(nc):
        for j in range(nc):
            u[:, i] += signal.lfilter(H[:, i, j], [1.0], e2[:, j])
    return u.reshape(-1) if squeeze else u
