"""Normal equations of the VRFT least-squares fit of an iFIR controller.

Regressor (DESIGN.md): phi(t) = [e(t), e(t-1), ..., e(t-m+1), ts*s(t)] (each block nc long),
s(t) = sum of e from the segment start to t. Output i obeys u_i(t) ~ phi(t)' theta_i with
theta_i = [H_0[i,:], ..., H_{m-1}[i,:], Gamma[i,:]]. The cost (1/n) sum_t |u(t) - C(e)(t)|^2 is
(1/n) sum_i (theta_i' R theta_i - 2 b_i' theta_i + uu_i).
"""
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Gram:
    """Sufficient statistics of the iFIR least-squares problem.

    Attributes
    ----------
    R : (p, p) ndarray, p = (m+1)*nc. Sum over used rows of phi phi'.
    b : (nc, p) ndarray. Row i is sum of phi u_i.
    uu : (nc,) ndarray. Sum of u_i^2.
    n : int. Number of regressor rows used.
    nc, m : int. Channels and FIR order.
    ts : float. Sample period [s].
    """

    R: np.ndarray
    b: np.ndarray
    uu: np.ndarray
    n: int
    nc: int
    m: int
    ts: float

    @property
    def n_params(self):
        return (self.m + 1) * self.nc

    def cost(self, theta):
        """Mean squared fit error for theta of shape (nc, p)."""
        theta = np.asarray(theta, dtype=float).reshape(self.nc, self.n_params)
        quad = np.einsum('ip,pq,iq->', theta, self.R, theta)
        return float((quad - 2.0 * np.sum(self.b * theta) + np.sum(self.uu)) / self.n)

    def condition_number(self):
        """2-norm condition number of R (inf when singular)."""
        w = np.linalg.eigvalsh(self.R)
        return float(w[-1] / w[0]) if w[0] > 0 else float('inf')


def regressor_rows(e, m, ts, segments=None, valid=None):
    """Dense regressor Phi (n, (m+1)nc) and the row indices t it uses. Reference implementation.

    Used by tests and benchmarks only; training uses the correlation-based ``ifir_gram``.
    """
    e = np.asarray(e, dtype=float)
    if e.ndim == 1:
        e = e[:, None]
    n_samples, nc = e.shape
    starts = _segment_starts(segments, n_samples)
    valid = np.ones(n_samples, bool) if valid is None else np.asarray(valid, bool)
    rows, times = [], []
    for s0, s1 in zip(starts, list(starts[1:]) + [n_samples]):
        seg = e[s0:s1]
        integ = ts * np.cumsum(seg, axis=0)
        for t in range(m - 1, s1 - s0):
            if not valid[s0 + t - m + 1:s0 + t + 1].all():
                continue
            lags = seg[t - np.arange(m)]          # (m, nc): e(t), e(t-1), ...
            rows.append(np.concatenate([lags.ravel(), integ[t]]))
            times.append(s0 + t)
    if not rows:
        return np.zeros((0, (m + 1) * nc)), np.zeros(0, int)
    return np.array(rows), np.array(times)


def dense_gram(e, u, m, ts, segments=None, valid=None):
    """Gram from the dense regressor (O(N m^2)): the independent reference for ``ifir_gram``."""
    u = np.asarray(u, dtype=float)
    if u.ndim == 1:
        u = u[:, None]
    phi, t = regressor_rows(e, m, ts, segments, valid)
    ut = u[t]
    return Gram(R=phi.T @ phi, b=ut.T @ phi, uu=np.sum(ut ** 2, axis=0), n=len(t),
                nc=u.shape[1], m=m, ts=float(ts))


def _segment_starts(segments, n_samples):
    if segments is None or len(segments) == 0:
        return [0]
    starts = sorted(int(s) for s in segments)
    if starts[0] != 0:
        starts = [0] + starts
    return starts
