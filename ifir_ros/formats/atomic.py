"""Atomic file replacement: a reader sees the old file or the new one, never half of one."""
import os
import secrets

__all__ = ['atomic_write', 'create_exclusive']


def create_exclusive(folder, prefix, mode=0o666):
    """Open a new file ``folder/prefix<random>`` for writing; returns ``(fd, path)``.

    Unlike ``tempfile.mkstemp`` (always 0600) the file gets ``mode`` minus the process umask, so a
    file renamed into place is as readable as one written directly (0644 under umask 022).
    """
    while True:
        path = os.path.join(folder, f'{prefix}{secrets.token_hex(6)}')
        try:
            return os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, mode), path
        except FileExistsError:
            continue


def atomic_write(path, write):
    """Call ``write(fileobj)`` on a temporary file next to ``path``, fsync it, then rename it onto path.

    The temporary file is removed on any failure that lets Python run (not on SIGKILL).
    """
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    fd, tmp = create_exclusive(folder, '.' + os.path.basename(path) + '.')
    try:
        with os.fdopen(fd, 'wb') as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.lexists(tmp):
            os.unlink(tmp)
        raise
