"""Checks a training run passes before it allocates anything: rates, segment lengths, memory.

Each failure is an InputError naming the parameter that caused it, raised before the resampler,
the Gram matrix or the solver would fail on it (a segment too short to decimate, a MemoryError).
"""
import numpy as np

from ifir_ros.core.errors import InputError
from ifir_ros.core.vrft.virtual_error import factor_for

__all__ = ['MAX_GRAM_BYTES', 'MIN_Y_RMS', 'gram_bytes', 'check_training_inputs', 'check_record',
           'named_by']

# The Gram stage's working set may use this much memory. The machine that runs the suite has 24 GB
# shared by several processes; 4 GiB allows SISO orders up to 9,400 and 7-channel orders up to 1,340
# (the configurations in config/ use 500 SISO and 200 with 3 channels).
MAX_GRAM_BYTES = 4 << 30

# Float64 arrays of (m + 1)^2 nc^2 values the Gram stage holds at once (gram.py's _accumulate):
# R, the summed lag blocks d12 and d21, one run's d, and its skewed copy z of twice that size.
_GRAM_ARRAYS = 6


def gram_bytes(order, nc):
    """Estimated peak bytes of the Gram stage for FIR order ``order`` on ``nc`` channels."""
    return 8 * _GRAM_ARRAYS * ((order + 1) * nc) ** 2


def check_training_inputs(data, options):
    """Refuse a run whose rates, segments or size cannot work, naming the parameter.

    Parameters
    ----------
    data : ProbeData
    options : TrainingOptions

    Raises
    ------
    InputError
        ``ts`` / ``pid.ts`` / ``pid.fit_ts`` when that period is not an integer multiple of the data
        period; ``segments`` when a segment is shorter than a decimation factor (it would vanish),
        ``data`` when the whole unsegmented record is;
        ``order`` when the Gram matrix would exceed MAX_GRAM_BYTES; ``vrft.fast_pole_tau`` when
        the ``fast_poles`` inverse's pole (None: ts) is not ``reference.FAST_POLE_FACTOR`` times faster
        than the reference model's fastest pole.
    """
    periods = [('ts', options.ts)]
    if 'pid' in options.baselines:
        pid_field = 'pid.fit_ts' if options.pid.fit_ts else 'pid.ts' if options.pid.ts else 'ts'
        periods.append((pid_field, options.pid_fit_ts))
    for name, period in periods:
        factor = _factor(data.ts, period, name)
        _check_segments(data, factor, name)
    if options.vrft.inverse == 'fast_poles':
        _check_fast_pole(options, data.nc)
    need = gram_bytes(options.order, data.nc)
    if need > MAX_GRAM_BYTES:
        raise InputError('order', f'order {options.order} on {data.nc} channel(s) needs about '
                                  f'{need / 2 ** 30:.1f} GiB for the Gram matrix, above the limit of '
                                  f'{MAX_GRAM_BYTES / 2 ** 30:.0f} GiB')


def _check_fast_pole(options, nc):
    model = options.reference_model.model(nc=nc)
    model.check_fast_pole(options.vrft.fast_pole_tau or options.ts, field='vrft.fast_pole_tau')


def _factor(data_ts, period, name):
    try:
        return factor_for(data_ts, period)
    except InputError as exc:
        raise InputError(name, exc.message) from None


def _check_segments(data, factor, name):
    starts = [0] if data.segments is None else [int(s) for s in data.segments]
    ends = starts[1:] + [data.n]
    for i, (a, b) in enumerate(zip(starts, ends)):
        if b - a < factor and data.segments is None:
            raise InputError('data', f'{b - a} sample(s) are fewer than the decimation factor {factor} '
                                     f'to {name}: record longer')
        if b - a < factor:
            raise InputError('segments', f'segment {i} holds {b - a} sample(s), fewer than the '
                                         f'decimation factor {factor} to {name}')


# [rad/s or m/s] Below this rms (about its mean) a channel of y holds no excitation: a braked FR3's
# measured velocity is noise of about 5e-4 rad/s rms, a joint probe excites well above 0.05.
MIN_Y_RMS = 2e-3


def check_record(data):
    """Refuse probe data that must not be trained on.

    Raises
    ------
    InputError
        ``meta.invalid`` when the probe marked the record invalid (e.g. the robot aborted while it
        was recorded): the key's presence marks it, whatever its reason holds (empty, null, not
        text); ``meta.excitation`` and its entries when they are not what the probe writes (a
        mapping; lines: at most `MAX_EXCITATION_LINES` finite frequencies > 0; period_s finite > 0;
        settle_s and taper_s finite >= 0); ``y`` when a channel of y has an rms below `MIN_Y_RMS`
        (not excited).
    """
    if isinstance(data.meta, dict) and 'invalid' in data.meta:
        raise InputError('meta.invalid', f'the record is marked invalid ({_reason(data.meta["invalid"])})')
    _check_excitation(data.meta.get('excitation'))
    y = np.asarray(data.y, dtype=float)
    rms = np.sqrt(np.mean((y - y.mean(axis=0)) ** 2, axis=0))
    flat = [int(c) for c in np.flatnonzero(rms < MIN_Y_RMS)]
    if flat:
        raise InputError('y', f'channel(s) {flat} not excited: rms {rms[flat].tolist()} < '
                         f'{MIN_Y_RMS} (a braked or blocked arm?)')


def named_by(path, check, record):
    """``check(record)``; an InputError it raises names ``path`` before its message (none: as it
    is). Of several records, which one is wrong."""
    try:
        check(record)
    except InputError as exc:
        if path is None:
            raise
        raise InputError(exc.field, f'{path}: {exc.message}') from None


def _reason(value):
    """The text of an invalid mark's reason; a mark without one is still a mark."""
    if isinstance(value, str) and value.strip():
        return value if len(value) <= 200 else value[:200] + '...'
    return f'no reason given: {value!r:.40}'


# The probe's designs have at most 200 lines (its schema's broadband_lines and n_sines bounds); the
# prediction fits two regressors per line over the whole record, so the lines a record may name
# are bounded at twice that.
MAX_EXCITATION_LINES = 400


def _check_excitation(excitation):
    """meta.excitation as the trainer reads it (lines, period, settle and taper times), if present."""
    if excitation is None:
        return
    if not isinstance(excitation, dict):
        raise InputError('meta.excitation', f'expected a mapping, got {type(excitation).__name__}')
    lines = excitation.get('frequencies_rad_s')
    if lines is not None:
        field = 'meta.excitation.frequencies_rad_s'
        if not isinstance(lines, list) or len(lines) > MAX_EXCITATION_LINES:
            raise InputError(field, f'expected a list of at most {MAX_EXCITATION_LINES} frequencies')
        if not all(_number(w) and w > 0 for w in lines):
            raise InputError(field, 'expected finite frequencies > 0 [rad/s]')
    for key, least in (('period_s', 'positive'), ('settle_s', 'nonnegative'), ('taper_s', 'nonnegative')):
        value = excitation.get(key)
        if value is not None and not (_number(value) and (value > 0 if least == 'positive' else value >= 0)):
            raise InputError(f'meta.excitation.{key}', f'expected a finite number '
                                                       f'{"> 0" if least == "positive" else ">= 0"} [s], '
                                                       f'got {value!r:.40}')


def _number(value):
    return (isinstance(value, (int, float)) and not isinstance(value, bool)
            and bool(np.isfinite(value)))
