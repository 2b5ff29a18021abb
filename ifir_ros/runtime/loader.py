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
"""
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
import multiprocessing
import os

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


def load_and_check(source, is_text):
    """Read a controller (file path, or YAML text) and recompute its passivity certificate.

    Returns
    -------
    (spec, passive, why)
        ``spec`` None when the file was refused, ``why`` its named error then. Errors come back as
        text: the package's exceptions take (field, message) and would not unpickle.
    """
    from ifir_ros.interface.controller_file import load_controller, load_controller_text
    from ifir_ros.runtime.controller import check_passivity
    try:
        spec = load_controller_text(source) if is_text else load_controller(source)
        passive, why = check_passivity(spec)
    except IfirError as exc:
        return None, False, str(exc)
    return spec, passive, why


class ControllerLoader:
    """One worker process that loads and certifies controller files (see the module docstring)."""

    def __init__(self):
        self._jobs = []
        self._start()

    def _start(self):
        context = multiprocessing.get_context('spawn')
        self._pool = ProcessPoolExecutor(max_workers=1, mp_context=context,
                                         initializer=_lower_priority)
        self.worker_pid = self._pool.submit(_warm_up)

    @property
    def busy(self):
        """Whether a submitted load has not been taken by `poll` yet."""
        return bool(self._jobs)

    def submit(self, source, tag, is_text=False):
        """Start loading ``source`` (a path, or YAML text with ``is_text``); returns at once."""
        try:
            future = self._pool.submit(load_and_check, source, is_text)
        except BrokenProcessPool:  # the worker died (e.g. killed): start a new one
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._start()
            future = self._pool.submit(load_and_check, source, is_text)
        self._jobs.append((tag, future))

    def poll(self):
        """The finished loads, in submission order, as `LoadResult` (never blocks)."""
        done = []
        while self._jobs and self._jobs[0][1].done():
            tag, future = self._jobs.pop(0)
            done.append(self._result(tag, future))
        return done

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
        workers = dict(getattr(self._pool, '_processes', None) or {})
        for process in workers.values():
            process.terminate()
        self._pool.shutdown(wait=True, cancel_futures=True)

