"""Controller files (.yaml, the layout of docs/interfaces.md), read and written with validation.

Writes are atomic; every validation error is an InputError naming the offending key. A controller
is read only from a regular file, and never more than `MAX_FILE_BYTES` of it: a FIFO without a
writer would block the reader forever, and ``/dev/zero`` would never end.
"""
import math

import numpy as np
import yaml

from ifir_ros.core.controllers.spec import ControllerSpec, make_controller
from ifir_ros.core.errors import InputError
from ifir_ros.core.validation import first_nonfinite
from ifir_ros.formats.atomic import atomic_write
from ifir_ros.formats.regular_file import check_regular_file, read_regular_file

__all__ = ['save_controller', 'load_controller', 'load_controller_text', 'controller_from_file',
           'check_controller_path', 'check_update_size', 'update_text', 'load_controller_message',
           'MAX_ORDER', 'MAX_NC', 'MAX_GRID', 'MAX_FILE_BYTES', 'MAX_UPDATE_BYTES']

# Size limits of a controller file, checked before anything is allocated from it. The order is the
# trainer schema's maximum; seven channels are the FR3's joints; the grid is twice the trainer's
# largest certificate grid (the controller node re-certifies at min(max(grid, 2^16), 2^21)).
MAX_ORDER = 20000
MAX_NC = 7
MAX_GRID = 1 << 21
MAX_FILE_BYTES = 256 << 20
# A controller/update message (its serialized size). The largest controller the trainer can make
# within its Gram memory limit ((order + 1) x channels <= 9459, e.g. 1350 taps on 7 joints) is a
# 1.7 MB file, the order-4000 3x3 file of the tests 0.93 MB. rclpy takes a message whole, holding
# the GIL, before anything can look at it (about 1.5 ms of CPU per MiB): in realtime the loader's
# worker process takes it (never the control process), and the bound keeps what it decodes and
# certifies to what the trainer can make.
MAX_UPDATE_BYTES = 4 << 20
_PASSIVITY_NUMBERS = ('min_eig_F', 'bound', 'eps', 'gamma_min_eig')


class _FlowList(list):
    """A list dumped in YAML flow style ([..]) so matrices stay compact."""


class _Dumper(yaml.SafeDumper):
    pass


_Dumper.add_representer(
    _FlowList, lambda d, v: d.represent_sequence('tag:yaml.org,2002:seq', v, flow_style=True))


def _flow(arr):
    """Nested _FlowList of Python floats (repr round-trips float64 exactly)."""
    arr = np.asarray(arr, dtype=float)
    if arr.ndim == 0:
        return float(arr)
    return _FlowList(_flow(a) for a in arr)


def _plain(value):
    """Convert numpy scalars/arrays inside the free-form dicts to YAML-safe Python values."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    return value


def save_controller(path, spec):
    """Write ``spec`` (ControllerSpec) as YAML in the docs/interfaces.md layout, atomically.

    The spec is validated first (the same checks as :func:`load_controller`).
    """
    doc = _spec_to_dict(spec)
    _validate_controller_dict(doc)
    text = yaml.dump(doc, Dumper=_Dumper, sort_keys=False, width=100)
    atomic_write(path, lambda f: f.write(text.encode('utf-8')))


def _spec_to_dict(spec):
    doc = {'kind': spec.kind, 'ts': float(spec.ts), 'nc': int(spec.nc)}
    if spec.kind == 'ifir':
        H = np.asarray(spec.H, dtype=float)
        doc['order'] = int(spec.order if spec.order is not None else H.shape[0])
        doc['H'] = _flow(H)
        doc['Gamma'] = _flow(spec.Gamma)
    elif spec.kind == 'pid':
        for name in ('kp', 'ki', 'kd'):
            doc[name] = _flow(getattr(spec, name))
        doc['derivative_filter_tau'] = float(spec.derivative_filter_tau)
        if spec.u_clamp is not None:
            doc['u_clamp'] = _flow(spec.u_clamp)
    else:
        raise InputError('kind', f"unknown controller kind {spec.kind!r} (expected 'ifir' or 'pid')")
    doc['reference_model'] = _plain(dict(spec.reference_model or {}))
    doc['passivity'] = _plain(dict(spec.passivity or {}))
    doc['training'] = _plain(dict(spec.training or {}))
    return doc


def load_controller(path):
    """Read and validate a controller .yaml.

    Returns
    -------
    ControllerSpec

    Raises
    ------
    InputError
        ``controller`` for a missing, unreadable or non-mapping file, one that is not a regular
        file (FIFO, device, directory) or one larger than `MAX_FILE_BYTES`; otherwise the
        offending key, e.g. ``H[3]: expected 1x1``, ``Gamma: not symmetric``, ``kind``, ``ts``.

    Notes
    -----
    Gamma must be symmetric positive semidefinite unless ``passivity.certified`` is false (an
    explicitly non-passive controller such as the unconstrained baseline).
    """
    data = read_regular_file(path, 'controller', MAX_FILE_BYTES)
    try:
        doc = yaml.safe_load(data.decode('utf-8'))
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise InputError('controller', f'cannot parse {path}: {_one_line(exc)}') from None
    return _validate_controller_dict(doc)


def check_controller_path(path, field='controller'):
    """Refuse, without opening it, a path that cannot hold a controller file.

    Parameters
    ----------
    path : str or os.PathLike
    field : str
        The name the error carries (e.g. the parameter that names the path).

    Raises
    ------
    InputError
        ``field`` for a missing path, one that is not a regular file (a FIFO, a device such as
        ``/dev/zero``, a directory), or a file larger than `MAX_FILE_BYTES`.
    """
    check_regular_file(path, field, MAX_FILE_BYTES)


def load_controller_text(text):
    """`load_controller` for YAML text (the ``controller/update`` payload)."""
    if not isinstance(text, str):
        raise InputError('controller', f'expected YAML text, got {type(text).__name__}')
    if len(text) > MAX_FILE_BYTES:
        raise InputError('controller', f'{len(text)} characters (limit {MAX_FILE_BYTES})')
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise InputError('controller', f'cannot parse: {_one_line(exc)}') from None
    return _validate_controller_dict(doc)


def check_update_size(n_bytes):
    """Refuse a ``controller/update`` message of more than `MAX_UPDATE_BYTES` (serialized size).

    Raises
    ------
    InputError
        ``controller/update``, with the size and the limit.
    """
    if n_bytes > MAX_UPDATE_BYTES:
        raise InputError('controller/update', f'message of {n_bytes} bytes refused (limit '
                         f'{MAX_UPDATE_BYTES} bytes)')


def update_text(data):
    """The YAML text of a serialized ``std_msgs/String`` (the ``controller/update`` payload).

    The message as the middleware delivers it to a raw subscription (CDR: a 4-byte encapsulation
    header whose second byte gives the byte order, then a uint32 length that counts the
    terminating NUL, then the characters). Decoded here rather than by rclpy: a raw subscription
    lets the size be checked before anything is decoded, and the loader's worker and the lockstep
    node decode alike.

    Raises
    ------
    InputError
        ``controller/update`` for a message over the size bound or not a well-formed String.
    """
    check_update_size(len(data))
    if len(data) < 8 or data[0] != 0 or data[1] not in (0, 1):
        raise InputError('controller/update', 'not a serialized std_msgs/String (CDR header)')
    n = int.from_bytes(data[4:8], 'little' if data[1] else 'big')
    if n < 1 or 8 + n > len(data) or data[8 + n - 1] != 0:
        raise InputError('controller/update', f'not a serialized std_msgs/String (length {n} '
                         f'in {len(data)} bytes)')
    try:
        return bytes(data[8:8 + n - 1]).decode('utf-8')
    except UnicodeDecodeError as exc:
        raise InputError('controller/update', f'not UTF-8 text: {_one_line(exc)}') from None


def load_controller_message(data):
    """`load_controller_text` of a serialized ``controller/update`` message (see `update_text`)."""
    return load_controller_text(update_text(data))


def _one_line(exc):
    return ' '.join(str(exc).split())


def _require(doc, key):
    if key not in doc or doc[key] is None:
        raise InputError(key, 'missing key')
    return doc[key]


def _matrix(value, name, nc):
    """(nc, nc) finite float array from nested lists, naming ``name`` on a bad shape/value."""
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(name, f'expected {nc}x{nc} numbers') from None
    if arr.shape != (nc, nc):
        raise InputError(name, f'expected {nc}x{nc}')
    first_nonfinite(name, arr)
    return arr


def _positive_int(doc, key, limit):
    value = _require(doc, key)
    if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= limit:
        raise InputError(key, f'must be an integer in [1, {limit}], got {value!r}')
    return value


def _is_number(value):
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _validate_passivity(block):
    """The ``passivity`` block: certified a bool, grid an integer in [0, MAX_GRID], numbers numbers."""
    for key in block:
        if not isinstance(key, str):
            raise InputError('passivity', f'key {key!r} is not a string')
    certified = block.get('certified')
    if certified is not None and not isinstance(certified, bool):
        raise InputError('passivity.certified', f'must be true or false, got {certified!r}')
    grid = block.get('grid')
    if grid is not None and (isinstance(grid, bool) or not isinstance(grid, int)
                             or not 0 <= grid <= MAX_GRID):
        raise InputError('passivity.grid', f'must be an integer in [0, {MAX_GRID}], got {grid!r}')
    for key in _PASSIVITY_NUMBERS:
        value = block.get(key)
        if value is not None and not _is_number(value):
            raise InputError(f'passivity.{key}', f'must be a number, got {value!r}')


def _validate_reference_model(block):
    kind = block.get('kind')
    if kind is not None and kind not in ('first_order', 'second_order', 'tf'):
        raise InputError('reference_model.kind', f'expected first_order, second_order or tf, '
                         f'got {kind!r}')
    for key in ('tau', 'wn', 'zeta'):
        value = block.get(key)
        if value is not None and not (_is_number(value) and math.isfinite(value) and value > 0):
            raise InputError(f'reference_model.{key}', f'must be a finite number > 0, got {value!r}')
    for key in ('num', 'den'):
        value = block.get(key)
        if value is not None and not (isinstance(value, list) and value and all(
                _is_number(c) and math.isfinite(c) for c in value)):
            raise InputError(f'reference_model.{key}', f'must be a list of finite numbers, '
                             f'got {value!r}')


def _validate_gamma(gamma):
    scale = max(float(np.max(np.abs(gamma))), np.finfo(float).tiny)
    if np.max(np.abs(gamma - gamma.T)) > 1e-9 * scale:
        raise InputError('Gamma', 'not symmetric')
    min_eig = float(np.linalg.eigvalsh(0.5 * (gamma + gamma.T))[0])
    if min_eig < -1e-9 * scale:
        raise InputError('Gamma', f'not positive semidefinite (min eigenvalue {min_eig:.3g})')


def _dict_field(doc, key):
    value = doc.get(key) or {}
    if not isinstance(value, dict):
        raise InputError(key, 'expected a mapping')
    return value


def _validate_controller_dict(doc):
    if not isinstance(doc, dict):
        raise InputError('controller', 'file is not a YAML mapping')
    kind = _require(doc, 'kind')
    if kind not in ('ifir', 'pid'):
        raise InputError('kind', f"unknown controller kind {kind!r} (expected 'ifir' or 'pid')")
    ts = _require(doc, 'ts')
    if isinstance(ts, bool) or not isinstance(ts, (int, float)) or not (math.isfinite(ts) and ts > 0):
        raise InputError('ts', f'must be a finite number > 0, got {ts!r}')
    nc = _positive_int(doc, 'nc', MAX_NC)
    passivity = _dict_field(doc, 'passivity')
    _validate_passivity(passivity)
    reference_model = _dict_field(doc, 'reference_model')
    _validate_reference_model(reference_model)
    spec = ControllerSpec(kind=kind, ts=float(ts), nc=nc, reference_model=reference_model,
                          passivity=passivity, training=_dict_field(doc, 'training'))
    if kind == 'ifir':
        _fill_ifir(doc, spec)
    else:
        _fill_pid(doc, spec)
    return spec


def _fill_ifir(doc, spec):
    order = _positive_int(doc, 'order', MAX_ORDER)
    H = _require(doc, 'H')
    if not isinstance(H, list) or len(H) != order:
        n = len(H) if isinstance(H, list) else 'not a list'
        raise InputError('H', f'expected {order} matrices (order), got {n}')
    spec.order = order
    spec.H = np.stack([_matrix(h, f'H[{k}]', spec.nc) for k, h in enumerate(H)])
    spec.Gamma = _matrix(_require(doc, 'Gamma'), 'Gamma', spec.nc)
    # A file that declares itself non-passive (the unconstrained baseline, whose least-squares
    # Gamma is a general matrix) is loaded as written; every other file must have the
    # symmetric PSD Gamma of docs/interfaces.md. Passivity itself is certified elsewhere.
    if spec.passivity.get('certified', True) is not False:
        _validate_gamma(spec.Gamma)


def _fill_pid(doc, spec):
    spec.kp, spec.ki, spec.kd = (_matrix(_require(doc, k), k, spec.nc) for k in ('kp', 'ki', 'kd'))
    tau = doc.get('derivative_filter_tau', 0.0) or 0.0
    if isinstance(tau, bool) or not isinstance(tau, (int, float)) or not (math.isfinite(tau) and tau >= 0):
        raise InputError('derivative_filter_tau', f'must be a finite number >= 0, got {tau!r}')
    spec.derivative_filter_tau = float(tau)
    clamp = doc.get('u_clamp')
    if clamp is not None:
        ok = isinstance(clamp, list) and len(clamp) == 2 and all(
            isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c)
            for c in clamp)
        if not ok or clamp[0] >= clamp[1]:
            raise InputError('u_clamp', f'expected [lo, hi] with lo < hi, got {clamp!r}')
        spec.u_clamp = [float(clamp[0]), float(clamp[1])]


def controller_from_file(path):
    """load_controller + make_controller: the controller a .yaml file describes."""
    return make_controller(load_controller(path))
