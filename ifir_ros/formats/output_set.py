"""The output set of a training run: controller files and ``training.json``, replaced as one.

Layout of ``OUT_DIR`` (readers open ``OUT_DIR/ifir.yaml`` etc. as before; the names are symlinks)::

    .ifir_sets/<id>/ifir.yaml ...   one complete set per directory, written and fsynced first
    .ifir_current -> .ifir_sets/<id>            the current set: one symlink, flipped by rename(2)
    ifir.yaml -> .ifir_current/ifir.yaml        one stable link per file of the current set

A new set is written into a fresh ``.ifir_sets/<id>`` (files and directory fsynced), then
``.ifir_current`` is replaced by a symlink to it in one ``rename``: every path below it resolves to
the old set before that instant and to the new set after it, never to a mix. Then the stable links
of the new set's files are made, links of files the new set lacks (a stale
``ifir_unconstrained.yaml``) are removed (they already resolve to nothing), and the old set
directories go. A failure that lets Python run removes the new set's directory and leaves the old
set in place; a SIGKILL can leave a hidden set directory or temporary link, which the next write
removes. Files and directories are created with the process umask (0644 / 0755 under umask 022).
Output files of an earlier layout (plain files) are replaced by links in the same run.
"""
import json
import os
import secrets
import shutil

import numpy as np

from ifir_ros.core.errors import InputError
from ifir_ros.formats.atomic import create_exclusive
from ifir_ros.formats.controller_file import save_controller

__all__ = ['write_outputs', 'check_out_dir', 'SET_NAMES', 'SETS_DIR', 'CURRENT_LINK']

SET_NAMES = ('ifir.yaml', 'pid.yaml', 'ifir_unconstrained.yaml', 'training.json')
SETS_DIR = '.ifir_sets'
CURRENT_LINK = '.ifir_current'
_TMP_MARK = '.tmp-'


def write_outputs(result, out_dir):
    """Write the controller files of ``result`` and ``training.json`` into ``out_dir`` as one set.

    Returns
    -------
    dict
        ``{name: path}`` of the files written (``ifir``, ``pid``, ... and ``training``).

    Raises
    ------
    InputError
        ``out`` when ``out_dir`` is empty, not a directory, not writable, full, or holds a directory
        where a file of the set goes; nothing of the old set is changed then.
    """
    out_dir = _prepare_out_dir(out_dir)
    files = {name: f'{name}.yaml' for name in result.specs}
    files['training'] = 'training.json'
    try:
        staged = _stage(result, out_dir)
        _flip(out_dir, staged, set(files.values()))
    except OSError as exc:
        raise InputError('out', f'cannot write the output set in {out_dir}: '
                                f'{exc.strerror or exc}') from None
    return {name: os.path.join(out_dir, fname) for name, fname in files.items()}


def check_out_dir(out_dir):
    """Refuse, without creating anything, an ``out_dir`` that write_outputs could not use.

    Run before a long training so that a bad ``--out`` fails in a second, not after the solve.
    """
    out_dir = os.fspath(out_dir)
    if not out_dir:
        raise InputError('out', 'empty path')
    probe = os.path.abspath(out_dir)
    while not os.path.lexists(probe):
        probe = os.path.dirname(probe)
    if not os.path.isdir(probe):
        raise InputError('out', f'{probe} is a file, not a directory')
    if not os.access(probe, os.W_OK | os.X_OK):
        raise InputError('out', f'{probe} is not writable')
    _check_set_names(out_dir)


def _check_set_names(out_dir):
    for name in SET_NAMES:
        path = os.path.join(out_dir, name)
        if os.path.isdir(path) and not os.path.islink(path):
            raise InputError('out', f'{path} is a directory where the output file {name} goes')


def _prepare_out_dir(out_dir):
    out_dir = os.fspath(out_dir)
    if not out_dir:
        raise InputError('out', 'empty path')
    try:
        os.makedirs(out_dir, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        raise InputError('out', f'{out_dir} or a parent of it is a file, not a directory') from None
    except OSError as exc:
        raise InputError('out', f'cannot create {out_dir}: {exc.strerror or exc}') from None
    if not os.path.isdir(out_dir):
        raise InputError('out', f'{out_dir} is not a directory')
    _check_set_names(out_dir)
    return out_dir


def _stage(result, out_dir):
    """Write the whole set into a new directory under SETS_DIR; returns its name there."""
    sets = os.path.join(out_dir, SETS_DIR)
    os.makedirs(sets, exist_ok=True)
    while True:
        name = secrets.token_hex(6)
        try:
            os.mkdir(os.path.join(sets, name))     # 0777 minus the umask, unlike mkdtemp's 0700
            break
        except FileExistsError:
            continue
    folder = os.path.join(sets, name)
    try:
        for spec_name, spec in result.specs.items():
            save_controller(os.path.join(folder, f'{spec_name}.yaml'), spec)
        text = json.dumps(result.report, indent=2, default=_json_default).encode('utf-8')
        fd, tmp = create_exclusive(folder, '.training.json' + _TMP_MARK)
        with os.fdopen(fd, 'wb') as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, os.path.join(folder, 'training.json'))
        _fsync_dir(folder)
        _fsync_dir(sets)
    except BaseException:
        shutil.rmtree(folder, ignore_errors=True)
        raise
    return name


def _flip(out_dir, staged, names):
    """Point CURRENT_LINK at the staged set, then align the stable links and drop the old sets."""
    _replace_link(out_dir, CURRENT_LINK, os.path.join(SETS_DIR, staged))
    for name in names:
        target = os.path.join(CURRENT_LINK, name)
        path = os.path.join(out_dir, name)
        if not (os.path.islink(path) and os.readlink(path) == target):
            _replace_link(out_dir, name, target)
    for name in SET_NAMES:
        if name not in names and os.path.lexists(os.path.join(out_dir, name)):
            os.unlink(os.path.join(out_dir, name))
    _fsync_dir(out_dir)
    _remove_debris(out_dir, staged)


def _replace_link(out_dir, name, target):
    tmp = os.path.join(out_dir, f'.{name}{_TMP_MARK}{secrets.token_hex(6)}')
    os.symlink(target, tmp)
    try:
        os.replace(tmp, os.path.join(out_dir, name))
    except BaseException:
        os.unlink(tmp)
        raise


def _remove_debris(out_dir, keep):
    """Old set directories and temporary links a killed run left behind."""
    sets = os.path.join(out_dir, SETS_DIR)
    for entry in os.listdir(sets):
        if entry != keep:
            shutil.rmtree(os.path.join(sets, entry), ignore_errors=True)
    for entry in os.listdir(out_dir):
        if entry.startswith('.') and _TMP_MARK in entry and os.path.islink(os.path.join(out_dir, entry)):
            os.unlink(os.path.join(out_dir, entry))


def _fsync_dir(path):
    fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _json_default(obj):
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f'{type(obj).__name__} is not JSON serialisable')
