"""Probe data files (.npz, the layout of docs/interfaces.md), read and written with validation."""
import json
import os
import zipfile

import numpy as np

from ifir_ros.core.errors import InputError
from ifir_ros.core.probe_data import MAX_VALUES, ProbeData
from ifir_ros.formats.atomic import atomic_write
from ifir_ros.formats.regular_file import check_regular_file

__all__ = ['save_probe_data', 'load_probe_data']

# meta is a small JSON object (the probe writes < 2 KiB); 1 MiB of text bounds the parse.
MAX_META_CHARS = 1 << 20
# Any member's stored .npy: MAX_VALUES float64 values plus its header.
MAX_MEMBER_BYTES = 8 * MAX_VALUES + 4096
# The layout has 8 keys; an archive of more members is no probe file (each member's header is read).
MAX_MEMBERS = 64


def save_probe_data(path, data):
    """Write ``data`` (ProbeData) to ``path`` as an uncompressed .npz, atomically."""
    arrays = {'u': data.u, 'y': data.y, 'ts': np.float64(data.ts),
              'meta': np.array(json.dumps(data.meta))}
    if data.segments is not None:
        arrays['segments'] = np.asarray(data.segments, dtype=np.int64)
    if data.has_joint_record:
        arrays.update(q=data.q, dq=data.dq, tau_cmd=data.tau_cmd)
    atomic_write(path, lambda f: np.savez(f, **arrays))


def load_probe_data(path):
    """Read and validate a probe .npz.

    Returns
    -------
    ProbeData

    Raises
    ------
    InputError
        ``data`` for a missing, truncated or corrupt file; ``u``/``y``/``ts`` for a missing key;
        ``y[i, j]`` for the first non-finite value; ``segments``, ``meta``, ``q``, ``dq`` and
        ``tau_cmd`` likewise (the last three all present or all absent).
    """
    check_regular_file(path, 'data')   # a FIFO without a writer would block its reader for ever
    _check_members(path)
    try:
        with np.load(os.fspath(path), allow_pickle=False) as z:
            content = {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise InputError('data', f'no such file: {path}') from None
    except (zipfile.BadZipFile, EOFError, OSError, ValueError, KeyError, MemoryError) as exc:
        raise InputError('data', f'truncated or corrupt file {path}: {_one_line(exc)}') from None
    for key in ('u', 'y', 'ts'):
        if key not in content:
            raise InputError(key, f'missing key in {path}')
    meta = {}
    if 'meta' in content:
        meta = _parse_meta(content['meta'])
        if not isinstance(meta, dict):
            raise InputError('meta', 'JSON is not an object')
    return ProbeData(content['u'], content['y'], content['ts'], content.get('segments'), meta,
                     q=content.get('q'), dq=content.get('dq'), tau_cmd=content.get('tau_cmd'))


def _one_line(exc):
    return ' '.join(str(exc).split())[:300]


def _check_members(path):
    """Refuse, before any array is allocated, members whose header asks for too much memory.

    Each ``.npy`` member's header (dtype, shape) is read from the zip without its data, so a file
    claiming shape (1e9, 1) is refused by its size, not by a MemoryError.
    """
    try:
        with zipfile.ZipFile(os.fspath(path)) as archive:
            if len(archive.infolist()) > MAX_MEMBERS:
                raise InputError('data', f'{path} holds {len(archive.infolist())} members, more '
                                         f'than the {MAX_MEMBERS} a probe file may')
            for info in archive.infolist():
                key = info.filename[:-4] if info.filename.endswith('.npy') else info.filename
                if info.file_size > MAX_MEMBER_BYTES:
                    raise InputError(key, f'{info.file_size} bytes exceed the limit of {MAX_MEMBER_BYTES}')
                with archive.open(info) as member:
                    shape, dtype = _npy_header(member)
                if dtype.hasobject:
                    raise InputError(key, f'dtype {dtype} holds Python objects: a probe file holds '
                                          'numbers and text only (pickles are never loaded)')
                count = int(np.prod(shape, dtype=object)) if shape else 1
                if count > MAX_VALUES or count * dtype.itemsize > 8 * MAX_VALUES:
                    raise InputError(key, f'shape {shape} of {dtype} holds {count} values, above the '
                                          f'limit of {MAX_VALUES} float64 values')
    except InputError:
        raise
    except FileNotFoundError:
        raise InputError('data', f'no such file: {path}') from None
    except (zipfile.BadZipFile, EOFError, OSError, ValueError, KeyError) as exc:
        raise InputError('data', f'truncated or corrupt file {path}: {_one_line(exc)}') from None


def _npy_header(member):
    version = np.lib.format.read_magic(member)
    if version == (1, 0):
        shape, _, dtype = np.lib.format.read_array_header_1_0(member)
    elif version == (2, 0):
        shape, _, dtype = np.lib.format.read_array_header_2_0(member)
    else:
        raise ValueError(f'unsupported .npy version {version}')
    return shape, dtype


def _parse_meta(value):
    if value.dtype.kind != 'U' or value.ndim != 0:
        raise InputError('meta', f'expected a JSON string, got dtype {value.dtype} shape {value.shape}')
    text = str(value)
    if len(text) > MAX_META_CHARS:
        raise InputError('meta', f'{len(text)} characters exceed the limit of {MAX_META_CHARS}')
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError('meta', f'not JSON: {exc}') from None
    except RecursionError:
        raise InputError('meta', 'JSON nests too deeply') from None
