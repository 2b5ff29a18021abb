"""Several probe records as one training set: one controller across payloads and poses.

The VRFT cost of a set of K records is the weighted sum of each record's mean cost,
J = sum_k w_k J_k, with weights that sum to one (default 1/K: every condition counts the same,
however long its record). All the fit builds from a record (resampling, virtual error, prefilter,
the Gram matrix or its instrument, the PID's regressors) is linear in (u, y) within one segment, and
no regressor crosses a segment start. So scaling record k by sqrt(w_k n / n_k), n_k its samples and
n their sum, and joining the records as segments of one record gives that cost: its Gram matrix
is the sum of the records' Grams, each weighted. Theorem 1's constraints do not see the data, so
the controller is certified as for one record.
"""
import numpy as np

from ifir_ros.core.errors import InputError
from ifir_ros.core.probe_data import ProbeData

__all__ = ['condition_weights', 'join_records']


def condition_weights(records, weights=None):
    """The weights w_k of ``records``, normalised to sum to one (default: equal).

    Raises
    ------
    InputError
        ``weights`` of another length than ``records``, or not all finite and > 0.
    """
    if weights is None:
        return np.full(len(records), 1.0 / len(records))
    w = np.asarray(weights, float)
    if w.shape != (len(records),) or not np.all(np.isfinite(w)) or np.any(w <= 0):
        raise InputError('weights', f'expected {len(records)} finite weights > 0, got {list(np.ravel(w))}')
    return w / w.sum()


def join_records(records, weights=None):
    """One `ProbeData` whose VRFT cost is the weighted sum of ``records``' (module docstring).

    Parameters
    ----------
    records : sequence of ProbeData
        At one sample period, with one channel count; a single record is returned as it is.
    weights : sequence of float, optional
        Each record's share of the cost (`condition_weights`).

    Returns
    -------
    ProbeData
        The scaled records one after the other, each record's segments kept and each record a
        segment of its own; ``meta`` is the first record's (without ``excitation`` unless every
        record has the same) with ``conditions``, every record's meta, samples and weight. No
        joint record (each record's arm is its own).

    Raises
    ------
    InputError
        ``data`` when the records differ in sample period or channels.
    """
    records = list(records)
    if not records:
        raise InputError('data', 'no record given')
    if len(records) == 1:
        return records[0]
    first = records[0]
    for i, record in enumerate(records[1:], start=2):
        if record.nc != first.nc:
            raise InputError('data', f'record {i} has {record.nc} channels, record 1 {first.nc}')
        if abs(record.ts - first.ts) > 1e-12 * first.ts:
            raise InputError('data', f'record {i} is sampled at {record.ts} s, record 1 at {first.ts} s')
    w = condition_weights(records, weights)
    n = sum(r.n for r in records)
    scales = np.sqrt(w * n / np.array([r.n for r in records]))
    starts, offset = set(), 0
    for record in records:   # each record starts a segment, and keeps its own
        own = {0} | ({int(s) for s in record.segments} if record.segments is not None else set())
        starts |= {offset + s for s in own}
        offset += record.n
    meta = dict(first.meta)
    # The join has an excitation only where every record has the same one (the period instrument
    # pairs samples one period apart, ``vrft.iv``); each record's stays in ``conditions``.
    if any(r.meta.get('excitation') != first.meta.get('excitation') for r in records):
        meta.pop('excitation', None)
    meta['conditions'] = [{'meta': r.meta, 'samples': int(r.n), 'weight': float(wk)}
                          for r, wk in zip(records, w)]
    return ProbeData(u=np.concatenate([s * r.u for s, r in zip(scales, records)]),
                     y=np.concatenate([s * r.y for s, r in zip(scales, records)]),
                     ts=first.ts, segments=np.array(sorted(starts), np.int64), meta=meta)
