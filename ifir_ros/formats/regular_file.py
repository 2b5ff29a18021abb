"""Reading files a user names without ever blocking on them or reading without bound.

A path from a parameter or a command line may name a FIFO with no writer (``open`` waits for one
for ever), a device such as ``/dev/zero`` (a read never ends) or a directory. Every reader of the
package's own files (controller, plant and parameter files, probe records and bags) refuses those
by the field that named them, and reads at most a stated number of bytes.
"""
import os
import stat

from ifir_ros.core.errors import InputError

__all__ = ['check_regular_file', 'read_regular_file']


def check_regular_file(path, field, limit=None):
    """Refuse, without opening it, a path that is not a regular file of at most ``limit`` bytes.

    Parameters
    ----------
    path : str or os.PathLike
    field : str
        The name the error carries (the parameter or option that named the path).
    limit : int, optional
        Largest size [bytes] the file may report.

    Raises
    ------
    InputError
        ``field`` for a missing path, one that is not a regular file (symlinks are followed), or one
        larger than ``limit``.
    """
    try:
        info = os.stat(os.fspath(path))
    except FileNotFoundError:
        raise InputError(field, f'no such file: {path}') from None
    except OSError as exc:
        raise InputError(field, f'cannot read {path}: {exc.strerror}') from None
    _check(info, path, field, limit)


def read_regular_file(path, field, limit):
    """The bytes of the regular file ``path``, at most ``limit`` of them.

    Opened non-blocking (a FIFO with no writer opens at once instead of waiting for one) and checked
    on the open descriptor, so a path swapped after a check is caught too; the read stops one byte
    past the limit, whatever size the file reported (files under ``/proc`` report 0).

    Raises
    ------
    InputError
        ``field``, as `check_regular_file`, and for a file that holds more than ``limit`` bytes.
    """
    try:
        fd = os.open(os.fspath(path), os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    except FileNotFoundError:
        raise InputError(field, f'no such file: {path}') from None
    except OSError as exc:
        raise InputError(field, f'cannot read {path}: {exc.strerror}') from None
    try:
        _check(os.fstat(fd), path, field, limit)
        os.set_blocking(fd, True)
        with os.fdopen(fd, 'rb', closefd=False) as f:
            data = f.read(limit + 1)
    except OSError as exc:
        raise InputError(field, f'cannot read {path}: {exc.strerror}') from None
    finally:
        os.close(fd)
    if len(data) > limit:
        raise InputError(field, f'{path} holds more than {limit} bytes')
    return data


def _check(info, path, field, limit):
    if not stat.S_ISREG(info.st_mode):
        raise InputError(field, f'{path} is {_kind(info.st_mode)}, not a regular file')
    if limit is not None and info.st_size > limit:
        raise InputError(field, f'{path} is {info.st_size} bytes (limit {limit})')


def _kind(mode):
    for test, name in ((stat.S_ISFIFO, 'a FIFO'), (stat.S_ISCHR, 'a character device'),
                       (stat.S_ISBLK, 'a block device'), (stat.S_ISDIR, 'a directory'),
                       (stat.S_ISSOCK, 'a socket')):
        if test(mode):
            return name
    return 'a special file'
