"""VRFT data path: resampling, virtual error, prefilter, segments, instrumental variables.

Pipeline (Campi, Lecchini, Savaresi 2002; paper Sec. IV): 1 kHz records (u, y) -> resample to the
controller rate with one anti-alias operation applied to both u and y -> virtual error
e = M_r^{-1}(y) - y per segment -> optional prefilter L on both u and e -> Gram (``gram.ifir_gram``)
or, against measurement noise, the instrumental-variable Gram ``iv_gram``.
"""
import numpy as np
from scipy import signal

from ifir_ros.core.errors import InputError
from ifir_ros.core.vrft.gram import Gram, cross_gram_matrix, ifir_gram, segment_starts

__all__ = ['resample', 'factor_for', 'resample_segments', 'anti_alias_fir', 'virtual_error',
           'apply_prefilter', 'default_prefilter', 'iv_gram']


# ---------------------------------------------------------------------- resampling
def factor_for(ts_in, ts_out):
    """Integer decimation factor D = ts_out / ts_in; InputError('ts') if it is not an integer."""
    if not (np.isfinite(ts_in) and ts_in > 0):
        raise InputError('data.ts', f'must be finite and > 0, got {ts_in!r}')
    if not (np.isfinite(ts_out) and ts_out > 0):
        raise InputError('ts', f'must be finite and > 0, got {ts_out!r}')
    ratio = ts_out / ts_in
    factor = int(round(ratio))
    if factor < 1 or abs(ratio - factor) > 1e-9 * ratio:
        raise InputError('ts', f'controller period {ts_out} s is not an integer multiple of the '
                         f'data period {ts_in} s (ratio {ratio:.6g})')
    return factor


def anti_alias_fir(factor):
    """Linear-phase low-pass: 20 D + 1 taps, Hamming, cutoff at the new Nyquist (scipy decimate)."""
    return signal.firwin(20 * factor + 1, 1.0 / factor, window='hamming')


def resample(u, y, factor, method='mean', segments=None):
    """Decimate u and y by an integer factor D (DESIGN.md "Resampling"), per segment.

    Parameters
    ----------
    u, y : (N,) or (N, nc) array_like
        Input and output at the data rate.
    factor : int
        D >= 1.
    method : {'mean', 'fir'}
        'mean': y_s[n] = mean(y[nD-D+1 .. nD]) (the D latest samples, what the controller averages
        between ticks; samples before a segment start are taken equal to its first sample) and
        u_s[n] = mean(u[nD .. nD+D-1]) (what acts until the next tick). 'fir': the SAME zero-phase
        FIR ``anti_alias_fir(D)`` on u and y (edges extended by their end values), then every D-th
        sample; one common filter keeps the u -> y relation of the plant.
    segments : (S,) int array_like, optional
        Segment starts at the data rate; each segment is resampled separately (no window crosses
        a boundary). The new starts are ``resample_segments(segments, D)``.

    Returns
    -------
    u_s, y_s : ndarray
        Each segment of length L gives L // D samples.
    """
    u, y = _pair(u, y)
    if isinstance(factor, bool) or int(factor) != factor or factor < 1:
        raise InputError('factor', f'must be a positive integer, got {factor!r}')
    factor = int(factor)
    if method not in ('mean', 'fir'):
        raise InputError('method', f"must be 'mean' or 'fir', got {method!r}")
    starts = segment_starts(segments, u.shape[0])
    ends = list(starts[1:]) + [u.shape[0]]
    parts = [_resample_one(u[a:b], y[a:b], factor, method) for a, b in zip(starts, ends)]
    return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])


def _resample_one(u, y, factor, method):
    if factor == 1:  # nothing to decimate: no anti-alias filter either
        return u.copy(), y.copy()
    n_out = u.shape[0] // factor
    if method == 'mean':
        u_s = u[:n_out * factor].reshape(n_out, factor, -1).mean(axis=1)
        y_pad = np.concatenate([np.repeat(y[:1], factor - 1, axis=0), y])
        y_s = y_pad[:n_out * factor].reshape(n_out, factor, -1).mean(axis=1)
        return u_s, y_s
    taps = anti_alias_fir(factor)
    half = len(taps) // 2
    filt = [signal.fftconvolve(np.pad(x, ((half, half), (0, 0)), mode='edge'), taps[:, None],
                               mode='valid', axes=0) for x in (u, y)]
    return filt[0][:n_out * factor:factor], filt[1][:n_out * factor:factor]


def resample_segments(segments, factor):
    """Segment starts after ``resample``: start i = sum over earlier segments of (length // D)."""
    if segments is None or len(segments) == 0:
        return None
    starts = segment_starts(segments, max(int(s) for s in segments) + 1)
    lengths = np.diff(starts)
    return np.concatenate([[0], np.cumsum(lengths // int(factor))]).astype(np.int64)


# ---------------------------------------------------------------------- virtual error
def virtual_error(y, model, ts, method='exact', segments=None, fast_pole=None, initial_rest=True):
    """e = M_r^{-1}(y) - y per segment, and the mask of usable samples.

    Parameters
    ----------
    y : (N,) or (N, nc) array_like
        Output at the controller rate [rad/s or m/s].
    model : ReferenceModel
    ts : float
        Controller period [s].
    method, fast_pole, initial_rest
        See ``ReferenceModel.inverse``.
    segments : (S,) int array_like, optional
        Segment starts; the inverse never uses samples of another segment.

    Returns
    -------
    e : ndarray, same shape as y
        Virtual error; 0 on samples the inverse cannot produce.
    valid : (N,) bool ndarray
    """
    y = np.asarray(y, dtype=float)
    if y.ndim not in (1, 2) or y.shape[0] == 0:
        raise InputError('y', f'expected a non-empty (N,) or (N, nc) array, got shape {y.shape}')
    e = np.zeros_like(y)
    valid = np.zeros(y.shape[0], bool)
    starts = segment_starts(segments, y.shape[0])
    for a, b in zip(starts, list(starts[1:]) + [y.shape[0]]):
        r, ok = model.inverse(y[a:b], ts, method=method, fast_pole=fast_pole,
                              initial_rest=initial_rest)
        seg_e = r - y[a:b]
        # Trailing samples need future data: no value. Leading invalid samples keep their
        # estimate (it feeds the integral s(t), summed from the segment start).
        last = np.flatnonzero(ok)[-1] + 1 if ok.any() else 0
        seg_e[last:] = 0.0
        e[a:b] = seg_e
        valid[a:b] = ok
    return e, valid


# ---------------------------------------------------------------------- prefilter
def apply_prefilter(x, L, segments=None):
    """Filter x by L = (b, a) per segment from zero state; L None returns a copy.

    Apply the same L to u and to e: L(u - C e) = L u - C (L e) for a linear controller C, so
    filtering the two signals is filtering the fit residual.
    """
    x = np.asarray(x, dtype=float)
    if L is None:
        return x.copy()
    try:
        b, a = (np.atleast_1d(np.asarray(c, dtype=float)) for c in L)
    except (TypeError, ValueError):
        raise InputError('prefilter', 'must be None or a pair (b, a) of coefficients') from None
    if a.size == 0 or a[0] == 0 or not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise InputError('prefilter', 'a[0] must be nonzero and coefficients finite')
    if len(a) > 1 and np.any(np.abs(np.roots(a)) >= 1):
        raise InputError('prefilter', 'unstable prefilter (poles on or outside the unit circle)')
    out = np.empty_like(x)
    starts = segment_starts(segments, x.shape[0])
    for s, t in zip(starts, list(starts[1:]) + [x.shape[0]]):
        out[s:t] = signal.lfilter(b, a, x[s:t], axis=0)
    return out


def default_prefilter(model, ts):
    """Campi's L = M_r (1 - M_r) (white input), discrete (b, a) at ts."""
    bm, am = model.discretize(ts)
    return np.convolve(bm, am - bm), np.convolve(am, am)   # q^-1 coefficients: keep leading zeros


# ---------------------------------------------------------------------- instrumental variables
def iv_gram(e1, e2, u, m, ts, segments=None, valid=None):
    """Instrumental-variable Gram from two virtual errors of the same input u.

    e1, e2 come from two experiments (or two periods of a repeated excitation) with the same u and
    independent measurement noise. R = 0.5 (Phi1'Phi2 + Phi2'Phi1), b = u'Phi2. Because the noises
    are independent, E[Phi1'Phi2] = Phi0'Phi0 and E[Phi2'u] = Phi0'u (Phi0 noise free), so the cost
    theta'R theta - 2 b'theta is unbiased, while Phi1'Phi1 carries the noise variance (the bias
    of plain least squares). The symmetrised R can be indefinite for finite data; it is projected on
    the PSD cone (negative eigenvalues set to 0) because the QP solvers need a convex cost.

    Parameters
    ----------
    e1, e2 : (N,) or (N, nc) array_like
    u : (N,) or (N, nc) array_like
    m : int
    ts : float
    segments : (S,) int array_like, optional
    valid : (N,) bool array_like, optional
        Usable samples of both records (AND of their masks).

    Returns
    -------
    Gram
    """
    r12 = cross_gram_matrix(e1, e2, m, ts, segments, valid)
    instrument = ifir_gram(e2, u, m, ts, segments, valid)
    sym = 0.5 * (r12 + r12.T)
    w, v = np.linalg.eigh(sym)
    if w[0] < 0:
        sym = (v * np.maximum(w, 0.0)) @ v.T
        sym = 0.5 * (sym + sym.T)
    return Gram(R=sym, b=instrument.b, uu=instrument.uu, n=instrument.n, nc=instrument.nc,
                m=instrument.m, ts=instrument.ts)


def _as2d(x):
    return x[:, None] if x.ndim == 1 else x


def _pair(u, y):
    u = np.asarray(u, dtype=float)
    y = np.asarray(y, dtype=float)
    if u.shape != y.shape or u.ndim not in (1, 2):
        raise InputError('u', f'u {u.shape} and y {y.shape} must share one (N,) or (N, nc) shape')
    for name, x in (('u', u), ('y', y)):
        if not np.all(np.isfinite(x)):
            raise InputError(name, 'contains non-finite values')
    return _as2d(u), _as2d(y)
