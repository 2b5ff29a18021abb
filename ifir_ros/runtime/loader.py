# loader.py - controller files read and certified in a worker process, off the control path
"""Controller loading off the control path.

Reading a controller file (a YAML parse in Python: seconds for an order-20000 file) and re-checking
its passivity certificate (up to 2^21 grid points: close to a second) would stall a 200 Hz loop for
as long. `ControllerLoader` runs both in one worker process, spawned and warmed up when the node
starts, at a lower scheduling priority than the node. The node keeps commanding the controller in
force and, at a tick, takes the finished result with `ControllerLoader.poll` and swaps atomically.

A process rather than a thread: the parse holds the GIL, and so would every Python callback of the
node wait on it. The worker is spawned (not forked): the node's middleware threads must not be
duplicated into it.

A load that takes longer than the loader's ``timeout`` (from the moment the worker could start it)
is refused: `poll` kills the worker, starts a new one, and hands the loads queued behind it to the
new worker. A source is a file path, YAML text, or a serialized ``controller/update`` message
(decoded in the worker, so that the control thread never decodes its text).
"""
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
import multiprocessing
import os
import threading
import time

from ifir_ros.core.errors import IfirError

__all__ = ['LoadResult', 'ControllerLoader', 'load_and_check', 'WORKER_NICENESS']

# The worker yields the CPU to the node processes of the graph (a 2-core machine runs them all).
WORKER_NICENESS = 10


@dataclass
class LoadResult:
    """A finished load: the spec and its passivity verdict, or the reason it was refused.

    Attributes
    ----------
    tag : object
        What the caller handed to `ControllerLoader.submit` (e.g. which parameter asked).
    spec : ControllerSpec or None
        None when the file was refused.
    passive : bool
        The certificate recomputed from the coefficients.
    why : str
        Why the certificate fails ('' when it holds), or why the file was refused.
    """

    tag: object
    spec: object
    passive: bool
    why: str


def _lower_priority():
    import signal
    from ifir_ros.runtime.record_writer import die_with_parent
    from ifir_ros.runtime.scheduling import normal_scheduling
    signal.signal(signal.SIGINT, signal.SIG_IGN)   # the node's Ctrl-C is the node's to handle
    die_with_parent(signal.SIGKILL)   # nothing to save: a killed node's loads die with it
    normal_scheduling(WORKER_NICENESS)


def _warm_up():
    """Import what a load needs, so the first real load costs only the load."""
    import ifir_ros.interface.controller_file  # noqa: F401
    import ifir_ros.core.verify  # noqa: F401
    return os.getpid()


_KINDS = ('path', 'text', 'message')


def load_and_check(source, kind='path'):
    """Read a controller and recompute its passivity certificate.

    Parameters
    ----------
    source : str or bytes
        A file path (``kind='path'``), YAML text (``'text'``) or a serialized ``std_msgs/String``
        (``'message'``, see `ifir_ros.interface.controller_file.update_text`).
    kind : str

    Returns
    -------
    (spec, passive, why)
        ``spec`` None when the file was refused, ``why`` its named error then. Errors come back as
        text: the package's exceptions take (field, message) and would not unpickle.
    """
    from ifir_ros.interface import controller_file
    from ifir_ros.runtime.controller import check_passivity
    read = {'path': controller_file.load_controller, 'text': controller_file.load_controller_text,
            'message': controller_file.load_controller_message}[kind]
    try:
        spec = read(source)
        passive, why = check_passivity(spec)
    except IfirError as exc:
        return None, False, str(exc)
    return spec, passive, why


class _Job:
    """A submitted load: what it reads, its future (None until sent to a worker), and when the
    worker could start it (None until then)."""

    def __init__(self, tag, source, kind):
        self.tag, self.source, self.kind = tag, source, kind
        self.future = None
        self.started = None


class ControllerLoader:
    """One worker process that loads and certifies controller files (see the module docstring).

    Parameters
    ----------
    timeout : float or None
        [s] A load still running this long after the worker could start it is refused and the
        worker replaced (None: no limit).

    Notes
    -----
    Starting a worker costs tens of ms in the calling thread (the pool's process spawn), so only
    the first one starts in the constructor; a replacement starts in a short-lived thread, and
    the loads submitted meanwhile are sent to it once it is up.
    """

    def __init__(self, timeout=None):
        self.timeout = timeout
        self.timed_out = 0
        self._jobs = []
        self._lock = threading.Lock()
        self._pool = None
        self._generation = 0
        self._starter = None
        self._start(0)

    def _start(self, generation):
        """Start a worker; it replaces the current one unless a newer restart superseded it."""
        context = multiprocessing.get_context('spawn')
        pool = ProcessPoolExecutor(max_workers=1, mp_context=context, initializer=_lower_priority)
        warm = pool.submit(_warm_up)
        with self._lock:
            current = generation == self._generation
            if current:
                self._pool, self.worker_pid = pool, warm
                for job in self._jobs:
                    if job.future is None:
                        self._send(job)
        if not current:
            self._kill(pool)
            pool.shutdown(wait=False, cancel_futures=True)

    @property
    def busy(self):
        """Whether a submitted load has not been taken by `poll` yet."""
        return bool(self._jobs)

    def submit(self, source, tag, kind='path'):
        """Start loading ``source`` (see `load_and_check` for ``kind``); returns at once."""
        if kind not in _KINDS:
            raise ValueError(f'kind must be one of {_KINDS}, got {kind!r}')
        job = _Job(tag, source, kind)
        with self._lock:
            self._jobs.append(job)
            try:
                if self._pool is not None:
                    self._send(job)
                broken = False
            except BrokenProcessPool:  # the worker died (e.g. killed): start a new one
                broken = True
        if broken:
            self._restart()

    def _send(self, job):
        job.future = self._pool.submit(load_and_check, job.source, job.kind)

    def poll(self, now=None):
        """The finished loads, in submission order, as `LoadResult` (never blocks).

        A load past the timeout comes back refused, and the worker is replaced; the loads behind
        it go to the new one.
        """
        now = time.monotonic() if now is None else now
        done = []
        overdue = None
        with self._lock:   # a restarting worker's thread walks the same queue
            while self._jobs and self._jobs[0].future is not None and self._jobs[0].future.done():
                job = self._jobs.pop(0)
                done.append(self._result(job.tag, job.future))
            self._head_started(now)
            if self._jobs and self._overdue(self._jobs[0], now):
                overdue = self._jobs.pop(0)
        if overdue is not None:
            self.timed_out += 1
            self._restart()
            done.append(LoadResult(overdue.tag, None, False, f'load timed out after '
                                   f'{self.timeout:g} s (the loader worker was killed and '
                                   'restarted)'))
        return done

    def _head_started(self, now):
        """Start the head load's clock once the worker is up and has it (warm-up excluded)."""
        if self._jobs and self._jobs[0].started is None and self._jobs[0].future is not None:
            if self.worker_pid.done():
                self._jobs[0].started = now

    def _overdue(self, job, now):
        return (self.timeout is not None and job.started is not None and not job.future.done()
                and now - job.started > self.timeout)

    def _restart(self):
        """Kill the worker now and start a new one in a thread (the queued loads are resent)."""
        with self._lock:
            pool, self._pool = self._pool, None
            self._generation += 1
            for job in self._jobs:
                job.future = job.started = None
        if pool is not None:
            self._kill(pool)
            pool.shutdown(wait=False, cancel_futures=True)
        self._starter = threading.Thread(target=self._start, args=(self._generation,),
                                         name='loader_restart', daemon=True)
        self._starter.start()

    @staticmethod
    def _kill(pool):
        for process in dict(getattr(pool, '_processes', None) or {}).values():
            process.kill()

    @staticmethod
    def _result(tag, future):
        try:
            spec, passive, why = future.result()
        except Exception as exc:  # noqa: BLE001 - a dead worker or an unpicklable result
            return LoadResult(tag, None, False, f'loader failed: {type(exc).__name__}: {exc}')
        return LoadResult(tag, spec, passive, why)

    def close(self):
        """Stop the worker now (pending loads are dropped).

        The worker is terminated rather than waited for (a large load may take seconds), then the
        pool is shut down with ``wait=True``: a pool left running at interpreter exit has its exit
        hook write to a pipe that is already closed, which prints a traceback.
        """
        with self._lock:
            pool, self._pool = self._pool, None
            self._generation += 1   # a worker still starting stops itself
        if pool is not None:
            self._kill(pool)
            pool.shutdown(wait=True, cancel_futures=True)

