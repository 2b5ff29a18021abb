"""A probe record to the signals of the VRFT fit at one controller period, and the period IV Gram.

Resample the record to the period, take the virtual error e = M_r^-1(y) - y per segment, and apply
the prefilter L to u and e (``vrft.virtual_error`` holds each step); the Gram matrix of the fit is
built from the result, by least squares (``vrft.gram.ifir_gram``) or with one excitation period as
the instrument (`period_iv_gram`).
"""
from dataclasses import dataclass, field
import time

import numpy as np

from ifir_ros.core.errors import InputError
from ifir_ros.core.vrft import virtual_error as vrft

__all__ = ['PreparedSignals', 'prepare_signals', 'period_samples', 'period_iv_gram']


@dataclass(frozen=True)
class PreparedSignals:
    """The fit's signals at one controller period.

    Attributes
    ----------
    u : (N, nc) ndarray
        Plant input, prefiltered when a prefilter is used.
    e : (N, nc) ndarray
        Virtual error, prefiltered likewise.
    valid : (N,) bool ndarray
        Samples the inverse of M_r could produce.
    segments : (S,) int64 ndarray or None
        Segment starts at the controller period.
    timings : dict
        Seconds of the ``resample`` and ``virtual_error`` (with the prefilter) stages.
    """

    u: np.ndarray
    e: np.ndarray
    valid: np.ndarray
    segments: object
    timings: dict = field(default_factory=dict)


def prepare_signals(data, options, model, ts):
    """Resample ``data`` to ``ts``, take its virtual error and apply the prefilter.

    Parameters
    ----------
    data : ProbeData
        The record, at a period ``ts`` is an integer multiple of.
    options : VrftOptions
        ``resample``, ``inverse``, ``fast_pole_tau`` and ``prefilter`` are read.
    model : ReferenceModel
    ts : float
        The controller period [s].

    Returns
    -------
    PreparedSignals
    """
    t0 = time.perf_counter()
    factor = vrft.factor_for(data.ts, ts)
    u, y = vrft.resample(data.u, data.y, factor, method=options.resample, segments=data.segments)
    segments = vrft.resample_segments(data.segments, factor)
    t1 = time.perf_counter()
    e, valid = vrft.virtual_error(y, model, ts, method=options.inverse, segments=segments,
                                  fast_pole=options.fast_pole_tau)
    if options.prefilter == 'campi':
        L = vrft.default_prefilter(model, ts)
        u = vrft.apply_prefilter(u, L, segments)
        e = vrft.apply_prefilter(e, L, segments)
    t2 = time.perf_counter()
    return PreparedSignals(u=u, e=e, valid=valid, segments=segments,
                           timings={'resample': t1 - t0, 'virtual_error': t2 - t1})


def period_samples(data, ts):
    """Samples per period of the probe excitation at ts (period IV needs a whole number)."""
    period = (data.meta.get('excitation') or {}).get('period_s')
    if not period:
        raise InputError('vrft.iv', "'period' needs a periodic excitation: the data's meta has no "
                                    'excitation.period_s')
    samples = period / ts
    if abs(samples - round(samples)) > 1e-6 * samples:
        raise InputError('vrft.iv', f'the excitation period {period} s is not a whole number of samples '
                                    f'at ts = {ts} s')
    return int(round(samples))


def period_iv_gram(prepared, period, order, ts):
    """IV Gram pairing each sample with the same instant one excitation period later.

    Within each segment [a, b): record 1 is e[a:b-P] with its u, the instrument e[a+P:b]. The
    excitation repeats exactly, the measurement noise does not, so the noise that plain least
    squares fits (e.g. the probe's PD reacting to noise, an anti-passive u-e relation) averages out.
    """
    e, u, valid = prepared.e, prepared.u, prepared.valid
    starts = [0] if prepared.segments is None else [int(s) for s in prepared.segments]
    bounds = list(zip(starts, starts[1:] + [len(e)]))
    parts = [(a, b) for a, b in bounds if b - a > period + order]
    if not parts:
        raise InputError('vrft.iv', f'no segment is longer than one excitation period ({period} samples) '
                                    f'plus the order {order}')
    e1 = np.concatenate([e[a:b - period] for a, b in parts])
    e2 = np.concatenate([e[a + period:b] for a, b in parts])
    u1 = np.concatenate([u[a:b - period] for a, b in parts])
    v = np.concatenate([valid[a:b - period] & valid[a + period:b] for a, b in parts])
    seg = np.cumsum([0] + [b - a - period for a, b in parts[:-1]]).astype(np.int64)
    return vrft.iv_gram(e1, e2, u1, order, ts, segments=seg, valid=v)
