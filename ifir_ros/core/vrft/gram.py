"""Normal equations of the VRFT least-squares fit of an iFIR controller.

Regressor (DESIGN.md): phi(t) = [e(t), e(t-1), ..., e(t-m+1), ts*s(t)] (each block nc long),
s(t) = sum of e from the segment start to t. Output i obeys u_i(t) ~ phi(t)' theta_i with
theta_i = [H_0[i,:], ..., H_{m-1}[i,:], Gamma[i,:]]. The cost (1/n) sum_t |u(t) - C(e)(t)|^2 is
(1/n) sum_i (theta_i' R theta_i - 2 b_i' theta_i + uu_i).
"""
from dataclasses import dataclass

import numpy as np
from scipy import fft as sp_fft

from ifir_ros.core.errors import InputError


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
    starts = segment_starts(segments, n_samples)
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


def segment_starts(segments, n_samples):
    """Sorted start indices of the data segments, always beginning with 0.

    Parameters
    ----------
    segments : sequence of int or None. Start indices of concatenated records (None or empty: one).
    n_samples : int. Length of the record (the starts do not depend on it).

    Returns
    -------
    list of int
    """
    if segments is None or len(segments) == 0:
        return [0]
    starts = sorted(int(s) for s in segments)
    if starts[0] != 0:
        starts = [0] + starts
    return starts


def ifir_gram(e, u, m, ts, segments=None, valid=None):
    """Gram of the iFIR fit from correlations, equal to ``dense_gram`` (O(N log N + m^2 nc^2)).

    The first block row sum_t e(t) e(t-j)' comes from one FFT correlation per run of usable rows;
    block (k, k+j) follows along its diagonal, since shifting the row window back by one sample adds
    the product one row before the first and drops the one at the last row (a cumulative sum per
    diagonal). The integral and u columns are FFT correlations too. Rows excluded by ``valid`` or by
    segment starts split the data into contiguous runs that are summed exactly.

    Parameters
    ----------
    e : (N,) or (N, nc) array_like
        Virtual error.
    u : (N,) or (N, nc) array_like
        Plant input.
    m : int
        FIR order.
    ts : float
        Sample period [s].
    segments : (S,) int array_like, optional
        Start indices of separate experiments.
    valid : (N,) bool array_like, optional
        Usable samples of e; a row counts only if its whole lag window is valid.

    Returns
    -------
    Gram
    """
    e, u, m = _check_gram_inputs(e, u, m)
    acc = _accumulate(e, e, u, m, ts, _usable_runs(e.shape[0], m, segments, valid))
    return Gram(R=acc['R'], b=acc['b'], uu=acc['uu'], n=acc['n'], nc=e.shape[1], m=m, ts=float(ts))


def cross_gram_matrix(e1, e2, m, ts, segments=None, valid=None):
    """Phi1' Phi2 (p, p) of the regressors of two virtual errors, by correlations (for IV).

    Same row selection as ``ifir_gram``; ``valid`` must cover both records.
    """
    e1, _, m = _check_gram_inputs(e1, None, m)
    e2, _, _ = _check_gram_inputs(e2, None, m)
    if e1.shape != e2.shape:
        raise InputError('e2', f'shape {e2.shape} differs from e1 {e1.shape}')
    return _accumulate(e1, e2, None, m, ts, _usable_runs(e1.shape[0], m, segments, valid))['R']


def _check_gram_inputs(e, u, m):
    e = np.asarray(e, dtype=float)
    e = e[:, None] if e.ndim == 1 else e
    if e.ndim != 2:
        raise InputError('e', f'expected (N,) or (N, nc), got shape {e.shape}')
    if isinstance(m, bool) or int(m) != m or m < 1:
        raise InputError('order', f'must be a positive integer, got {m!r}')
    if u is not None:
        u = np.asarray(u, dtype=float)
        u = u[:, None] if u.ndim == 1 else u
        if u.shape[0] != e.shape[0] or u.shape[1] != e.shape[1]:
            raise InputError('u', f'shape {u.shape} does not match e {e.shape}')
    return e, u, int(m)


def _usable_runs(n_samples, m, segments, valid):
    """(segment start, segment end, first row, last row) of each contiguous run of usable
    regressor rows."""
    if valid is None:
        valid = np.ones(n_samples, bool)
    else:
        valid = np.asarray(valid, bool)
        if valid.shape != (n_samples,):
            raise InputError('valid', f'expected shape ({n_samples},), got {valid.shape}')
    starts = segment_starts(segments, n_samples)
    runs = []
    for s0, s1 in zip(starts, list(starts[1:]) + [n_samples]):
        if s1 - s0 < m:
            continue
        bad = np.concatenate([[0], np.cumsum(~valid[s0:s1])])
        rows = np.arange(m - 1, s1 - s0)
        ok = bad[rows + 1] - bad[rows + 1 - m] == 0        # whole window e(t-m+1..t) valid
        edges = np.diff(np.concatenate([[0], ok.astype(np.int8), [0]]))
        for a, b in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)):
            runs.append((s0, s1, s0 + rows[a], s0 + rows[b - 1]))
    return runs


def _lag_corr(rows, x, m):
    """C[k, a, q] = sum_t rows[t, a] x[t + m-1-k, q], k < m, by FFT; len(x) = len(rows) + m - 1."""
    n_fft = sp_fft.next_fast_len(x.shape[0])
    fr = sp_fft.rfft(rows, n_fft, axis=0)
    fx = sp_fft.rfft(x, n_fft, axis=0)
    # circular correlation has no wrap-around: t + lag <= len(x) - 1 < n_fft
    c = sp_fft.irfft(np.conj(fr)[:, :, None] * fx[:, None, :], n_fft, axis=0)
    return c[m - 1::-1]


def _upper_diagonals(x1, x2, m):
    """D[k, j] = sum_rows x1(t-k) x2(t-k-j)' (nc, nc), exact for k + j <= m-1.

    x1, x2: (L, nc) local records, rows are local indices m-1 .. L-1. Entries with k + j > m-1
    are not meaningful (they are dropped by ``_assemble_blocks``).
    """
    n_len, nc = x1.shape
    d = np.empty((m, m, nc, nc))
    d[0] = _lag_corr(x1[m - 1:], x2, m)                 # k = 0: one FFT correlation per lag j
    if m == 1:
        return d
    # Shifting the row window back by i adds row m-1-i and drops row n_len-i. The second factor
    # x2(row - j) is a Hankel array in i + j: a strided view, no gather. Zero padding covers the
    # k + j > m-1 entries, which are never used.
    head = np.concatenate([x2[m - 2::-1], np.zeros((m, nc))])          # head[s] = x2[m-2-s]
    tail = x2[n_len - 1::-1][:2 * m]                                    # tail[s] = x2[n_len-1-s]
    tail = np.concatenate([tail, np.zeros((2 * m - len(tail), nc))])
    h_view = np.lib.stride_tricks.sliding_window_view(head, m, axis=0)[:m - 1]   # [i-1, q, j]
    t_view = np.lib.stride_tricks.sliding_window_view(tail, m, axis=0)[:m - 1]
    x1_head = x1[m - 2::-1][:m - 1]                                     # x1[m-1-i], i = 1..m-1
    x1_tail = x1[n_len - 1::-1][:m - 1]                                 # x1[n_len-i]
    step = d[1:]
    np.multiply(x1_head[:, None, :, None], h_view.transpose(0, 2, 1)[:, :, None, :], out=step)
    step -= x1_tail[:, None, :, None] * t_view.transpose(0, 2, 1)[:, :, None, :]
    np.cumsum(d, axis=0, out=d)
    return d


def _skewed_upper(d, m):
    """(m, m, nc, nc) array U with U[k, k+j] = d[k, j] for k + j <= m-1, zero below the diagonal."""
    nc = d.shape[-1]
    z = np.zeros((m, 2 * m, nc, nc))
    st = z.strides
    view = np.lib.stride_tricks.as_strided(z, shape=(m, m, nc, nc),
                                           strides=(st[0] + st[1], st[1], st[2], st[3]))
    view[...] = d                                        # entries k + j > m-1 land in columns >= m
    return z[:, :m]


def _assemble_blocks(d12, d21, m):
    """B (m*nc, m*nc) with block (k, l) = sum x1(t-k) x2(t-l)' from both diagonal sets."""
    nc = d12.shape[-1]
    upper = _skewed_upper(d12, m)
    d21 = d21.copy()
    d21[:, 0] = 0.0                                      # the diagonal blocks come from d12
    lower = _skewed_upper(d21, m).transpose(1, 0, 3, 2)  # block (k+j, k) = d21[k, j]'
    return (upper + lower).transpose(0, 2, 1, 3).reshape(m * nc, m * nc)


def _accumulate(e1, e2, u, m, ts, runs):
    """Sums over the rows of ``runs`` (:func:`_usable_runs`): R = Phi1'Phi2, b = u'Phi2, uu, n
    (u may be None)."""
    nc = e1.shape[1]
    p = (m + 1) * nc
    R = np.zeros((p, p))
    b = np.zeros((nc, p))
    uu = np.zeros(nc)
    n_rows = 0
    same = e1 is e2
    integ = {}
    d12_sum = np.zeros((m, m, nc, nc))           # the block assembly is linear: sum runs first
    d21_sum = d12_sum if same else np.zeros((m, m, nc, nc))
    for s0, s1, t0, t1 in runs:
        if s0 not in integ:                               # integral summed from the segment start
            integ[s0] = (ts * np.cumsum(e1[s0:s1], axis=0),
                         None if same else ts * np.cumsum(e2[s0:s1], axis=0))
        i1, i2 = integ[s0]
        i2 = i1 if same else i2
        x1, x2 = e1[t0 - m + 1:t1 + 1], e2[t0 - m + 1:t1 + 1]
        s1r, s2r = i1[t0 - s0:t1 - s0 + 1], i2[t0 - s0:t1 - s0 + 1]
        d12_sum += _upper_diagonals(x1, x2, m)
        if not same:
            d21_sum += _upper_diagonals(x2, x1, m)
        # sum e1(t-k) s2(t)' and sum s1(t) e2(t-l)'
        c_s2 = _lag_corr(s2r, x1, m)                      # [k, a, q] = sum s2_a e1_q(t-k)
        R[:m * nc, m * nc:] += c_s2.transpose(0, 2, 1).reshape(m * nc, nc)
        c_s1 = c_s2 if same else _lag_corr(s1r, x2, m)
        R[m * nc:, :m * nc] += c_s1.transpose(1, 0, 2).reshape(nc, m * nc)
        R[m * nc:, m * nc:] += s1r.T @ s2r
        if u is not None:
            ur = u[t0:t1 + 1]
            b[:, :m * nc] += _lag_corr(ur, x2, m).transpose(1, 0, 2).reshape(nc, m * nc)
            b[:, m * nc:] += ur.T @ s2r
            uu += np.sum(ur ** 2, axis=0)
        n_rows += t1 - t0 + 1
    R[:m * nc, :m * nc] = _assemble_blocks(d12_sum, d21_sum, m)
    return {'R': R, 'b': b, 'uu': uu, 'n': n_rows}
