"""Probe data: the recorded plant input and output velocity of a probing experiment, validated."""
import math
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from ifir_ros.core.errors import InputError
from ifir_ros.core.validation import first_nonfinite

__all__ = ['ProbeData']


@dataclass
class ProbeData:
    """Recorded probe experiment.

    Attributes
    ----------
    u : (N, nc) ndarray
        Plant input (torque [Nm] or force [N]).
    y : (N, nc) ndarray
        Measured output velocity (rad/s or m/s) at the same instants.
    ts : float
        Sample period [s].
    segments : (S,) int64 ndarray or None
        Start index of each separate experiment.
    meta : dict
        Free-form metadata (stored as JSON).
    q, dq, tau_cmd : (N, nj) ndarray or None
        The arm's joint record at the same instants, all three or none: the joint positions [rad]
        and velocities [rad/s] the probe measured and the joint torques it commanded, without
        gravity [Nm]. A Cartesian record's u and y pass through the arm; the prediction's arm model
        (``core/prediction/arm_model.py``) is identified from these.
    """

    u: np.ndarray
    y: np.ndarray
    ts: float
    segments: Optional[np.ndarray] = None
    meta: dict = field(default_factory=dict)
    q: Optional[np.ndarray] = None
    dq: Optional[np.ndarray] = None
    tau_cmd: Optional[np.ndarray] = None

    def __post_init__(self):
        self.u, self.y, self.ts, self.segments = _validate_probe(
            self.u, self.y, self.ts, self.segments)
        if not isinstance(self.meta, dict):
            raise InputError('meta', 'expected a dict')
        self.q, self.dq, self.tau_cmd = _validate_joint_record(
            {'q': self.q, 'dq': self.dq, 'tau_cmd': self.tau_cmd}, self.u.shape[0])

    @property
    def has_joint_record(self):
        """bool: whether q, dq and tau_cmd are present."""
        return self.q is not None

    @property
    def n(self):
        """int: number of samples N."""
        return self.u.shape[0]

    @property
    def nc(self):
        """int: number of channels."""
        return self.u.shape[1]


# Bounds on a probe record. The sample period spans every robot state rate (FR3: 1 kHz) with wide
# margins: below 1 us the decimation factor to a controller period is astronomically large (1e-300 s
# gives 5e297), above 1 s no velocity loop is sampled. Two samples are the least a record of one
# input and one output can hold; training asks for far more (4 (order + 1) at the controller rate).
MIN_TS = 1e-6
MAX_TS = 1.0
MIN_SAMPLES = 2
# 2^25 values of u (and of y): 256 MiB each as float64, an hour at 1 kHz on 7 joints (25.2 M).
MAX_VALUES = 1 << 25
_REAL_KINDS = 'iuf'


def _probe_signal(name, value):
    raw = np.asarray(value)
    if raw.dtype.kind not in _REAL_KINDS:
        raise InputError(name, f'expected real numbers, got dtype {raw.dtype} ({_kind_text(raw.dtype)})')
    if raw.size > MAX_VALUES:
        raise InputError(name, f'{raw.size} values exceed the limit of {MAX_VALUES}')
    arr = raw.astype(float, copy=False)
    if arr.ndim == 1:
        arr = arr.reshape(-1, 1)
    if arr.ndim != 2:
        raise InputError(name, f'expected (N, nc) or (N,), got ndim {arr.ndim}')
    if arr.shape[0] == 0 or arr.shape[1] == 0:
        raise InputError(name, f'empty array {arr.shape}')
    if arr.shape[0] < MIN_SAMPLES:
        raise InputError(name, f'{arr.shape[0]} sample(s): a record needs at least {MIN_SAMPLES}')
    first_nonfinite(name, arr)
    return arr


def _kind_text(dtype):
    """Why a dtype is refused, in words (complex data would silently lose its imaginary part)."""
    if dtype.fields is not None:
        return 'structured'
    return {'c': 'complex', 'M': 'datetime', 'm': 'timedelta', 'U': 'text', 'S': 'bytes',
            'O': 'objects', 'b': 'boolean', 'V': 'raw bytes'}.get(dtype.kind, dtype.kind)


def _ts_text(ts):
    """A refused sample period in a few words (an array of a million values is not printed)."""
    if ts.size == 1:
        return f'{ts.dtype} of shape {ts.shape}: {ts.reshape(-1)[0]!r:.40}'
    return f'{ts.dtype} array of shape {ts.shape}'


def _validate_joint_record(arrays, n):
    """q, dq, tau_cmd validated as (n, nj) arrays of one nj, or three Nones."""
    given = [name for name, value in arrays.items() if value is not None]
    if not given:
        return None, None, None
    missing = [name for name in arrays if name not in given]
    if missing:
        raise InputError(missing[0], f'missing: the joint record holds q, dq and tau_cmd together '
                                     f'(given: {", ".join(given)})')
    out = [_probe_signal(name, value) for name, value in arrays.items()]
    for name, arr in zip(arrays, out):
        if arr.shape != out[0].shape:
            raise InputError(name, f'shape {arr.shape} differs from q {out[0].shape}')
        if arr.shape[0] != n:
            raise InputError(name, f'length {arr.shape[0]} differs from u length {n}')
    return tuple(out)


def _validate_probe(u, y, ts, segments):
    u = _probe_signal('u', u)
    y = _probe_signal('y', y)
    if y.shape[0] != u.shape[0]:
        raise InputError('y', f'length {y.shape[0]} differs from u length {u.shape[0]}')
    if y.shape[1] != u.shape[1]:
        raise InputError('y', f'{y.shape[1]} channels, u has {u.shape[1]}')
    ts_raw = np.asarray(ts)
    # A (1,) or (1, 1) array holding one value is that period: tools that store every number as a
    # matrix (MATLAB, scipy.io.savemat) write the scalar so, and one value has one meaning.
    if ts_raw.size != 1 or ts_raw.ndim > 2 or ts_raw.dtype.kind not in _REAL_KINDS:
        raise InputError('ts', f'must be a real scalar, got {_ts_text(ts_raw)}')
    ts_arr = ts_raw.astype(float).reshape(())
    if not (math.isfinite(float(ts_arr)) and float(ts_arr) > 0.0):
        raise InputError('ts', f'must be a finite scalar > 0, got {float(ts_arr)!r}')
    if not MIN_TS <= float(ts_arr) <= MAX_TS:
        raise InputError('ts', f'{float(ts_arr):g} s is outside [{MIN_TS:g}, {MAX_TS:g}] s')
    if segments is not None:
        seg = np.asarray(segments)
        if seg.ndim != 1 or seg.size == 0 or not np.issubdtype(seg.dtype, np.integer):
            raise InputError('segments', 'expected a non-empty 1-D integer array')
        seg = seg.astype(np.int64)
        if np.any(np.diff(seg) <= 0):
            raise InputError('segments', 'not strictly increasing')
        if seg[0] < 0 or seg[-1] >= u.shape[0]:
            raise InputError('segments', f'out of range [0, {u.shape[0]})')
        segments = seg
    return u, y, float(ts_arr), segments
