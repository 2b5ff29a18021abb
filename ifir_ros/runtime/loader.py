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

Updates received by the worker: given a ``listener`` (the node's `UpdateListener`, a picklable
callable; this module never imports it, so the runtime layer stays free of rclpy), each worker
runs it in a thread of its own, and so subscribes to ``controller/update`` itself: a message of
megabytes is reassembled and taken in the worker, never in the control process. A message over
`MAX_UPDATE_BYTES` is refused by name undecoded (``LoadResult.too_large``); the rest is decoded
and certified as a ``'message'`` load, and comes back through `poll` tagged ``update_tag``. An
update still running after ``timeout`` is refused and its worker replaced, as a submitted load.

A new worker receives the latched messages again (transient local). The rule: the loader keeps
the keys (writer's timestamp and sequence number) of the updates it handed back, and hands them
to each new worker, which ignores those. An update cut off by another load's timeout was not
handed back, and so the new worker loads it again.
"""
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
import multiprocessing
import os
import queue
import threading
import time
import zlib

from ifir_ros.core.errors import IfirError
from ifir_ros.runtime.os_priority import leave_realtime

__all__ = ['LoadResult', 'ControllerLoader', 'load_and_check', 'check_update', 'WORKER_NICENESS']

# The worker yields the CPU to the node processes of the graph (a 2-core machine runs them all).
WORKER_NICENESS = 10
# [s] How long `ControllerLoader.close` waits for the worker's update listener to shut its rclpy
# context down before the worker is killed (a context killed is reclaimed by its peers' leases).
STOP_WAIT = 2.0
_READ_PERIOD = 0.5    # [s] how often the update reader looks whether its worker was replaced
_HANDLED_KEPT = 64    # update keys handed to a new worker (one per latched writer is enough)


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
    too_large : bool
        An update refused for its size, undecoded.
    """

    tag: object
    spec: object
    passive: bool
    why: str
    too_large: bool = False


def _init_worker(listener=None, events=None, stop=None, handled=()):
    """Worker start: normal priority, then the ``controller/update`` listener if there is one."""
    _lower_priority()
    if listener is not None:
        threading.Thread(target=_serve_updates, args=(listener, events, stop, set(handled)),
                         name='update_listener', daemon=True).start()


def _serve_updates(listener, events, stop, handled):
    """Run ``listener`` in the worker; each new message is checked here and reported on
    ``events`` (('start', key), then ('done', key, spec, passive, why, too_large); or
    ('skipped', key) for one already handled)."""
    def deliver(data, key):
        key = key + (len(data), zlib.crc32(data))
        if key in handled:   # handled by an earlier worker, latched to this one again
            events.put(('skipped', key))
            return
        handled.add(key)
        events.put(('start', key))
        events.put(('done', key) + check_update(data))

    try:
        listener(deliver, stop)
    finally:
        events.put(('stopped',))


def check_update(data):
    """(spec, passive, why, too_large) of a serialized ``controller/update`` message: refused
    undecoded over `MAX_UPDATE_BYTES`, else decoded and certified as `load_and_check` does."""
    from ifir_ros.formats.controller_file import check_update_size
    try:
        check_update_size(len(data))
    except IfirError as exc:
        return None, False, str(exc), True
    return load_and_check(data, 'message') + (False,)


def _lower_priority():
    import signal
    from ifir_ros.runtime.recorder_process import die_with_parent
    from ifir_ros.runtime.os_priority import normal_scheduling
    signal.signal(signal.SIGINT, signal.SIG_IGN)   # the node's Ctrl-C is the node's to handle
    die_with_parent(signal.SIGKILL)   # nothing to save: a killed node's loads die with it
    normal_scheduling(WORKER_NICENESS)


def _warm_up():
    """Import what a load needs, so the first real load costs only the load."""
    import ifir_ros.formats.controller_file  # noqa: F401
    import ifir_ros.runtime.controller_certify  # noqa: F401
    return os.getpid()


_KINDS = ('path', 'text', 'message')


def load_and_check(source, kind='path'):
    """Read a controller and recompute its passivity certificate.

    Parameters
    ----------
    source : str or bytes
        A file path (``kind='path'``), YAML text (``'text'``) or a serialized ``std_msgs/String``
        (``'message'``, see `ifir_ros.formats.controller_file.update_text`).
    kind : str

    Returns
    -------
    (spec, passive, why)
        ``spec`` None when the file was refused, ``why`` its named error then. Errors come back as
        text: the package's exceptions take (field, message) and would not unpickle.
    """
    from ifir_ros.formats import controller_file
    from ifir_ros.runtime.controller_certify import certify_for_loading
    read = {'path': controller_file.load_controller, 'text': controller_file.load_controller_text,
            'message': controller_file.load_controller_message}[kind]
    try:
        spec = read(source)
        passive, why = certify_for_loading(spec)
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
    listener : callable or None
        Picklable; called in each worker as ``listener(deliver, stop)`` to receive the
        ``controller/update`` messages there (see the module docstring). None: no updates.
    update_tag : object
        The ``tag`` of the results of those updates.

    Notes
    -----
    Starting a worker costs tens of ms in the calling thread (the pool's process spawn), so only
    the first one starts in the constructor; a replacement starts in a short-lived thread, and
    the loads submitted meanwhile are sent to it once it is up.
    """

    def __init__(self, timeout=None, listener=None, update_tag='update'):
        self.timeout = timeout
        self.timed_out = 0
        self.replays_skipped = 0   # latched updates a new worker received again and ignored
        self.listener_stopped = None   # after close: whether the listener shut its context down
        self._listener, self._update_tag = listener, update_tag
        self._jobs = []
        self._updates = []          # finished updates, not yet taken by poll
        self._update = None         # [key, started] of the update the worker is on
        self._handled = []          # keys of the updates handed back (the newest _HANDLED_KEPT)
        self._lock = threading.Lock()
        self._pool = None
        self._stop = self._reader = None
        self._generation = 0
        self._starter = None
        self._start(0)

    def _start(self, generation):
        """Start a worker; it replaces the current one unless a newer restart superseded it."""
        context = multiprocessing.get_context('spawn')
        events = stop = None
        if self._listener is not None:
            events, stop = context.Queue(), context.Event()
        with self._lock:
            handled = tuple(self._handled)
        pool = ProcessPoolExecutor(max_workers=1, mp_context=context, initializer=_init_worker,
                                   initargs=(self._listener, events, stop, handled))
        warm = pool.submit(_warm_up)
        with self._lock:
            current = generation == self._generation
            if current:
                self._pool, self.worker_pid = pool, warm
                for job in self._jobs:
                    if job.future is None:
                        self._send(job)
                if events is not None:
                    self._stop = stop
                    self._reader = threading.Thread(target=self._read_events,
                                                    args=(events, generation),
                                                    name='loader_updates', daemon=True)
                    self._reader.start()
        if not current:
            self._kill(pool)
            pool.shutdown(wait=False, cancel_futures=True)

    def _read_events(self, events, generation):
        """Reader thread: take the worker's update events (see `_serve_updates`) until it stops
        or is replaced."""
        while True:
            try:
                event = events.get(timeout=_READ_PERIOD)
            except queue.Empty:
                if generation != self._generation:
                    return
                continue
            except Exception:  # noqa: BLE001 - a worker killed while it wrote
                return
            if event[0] == 'stopped':
                return
            with self._lock:
                if generation != self._generation:
                    return   # its update, if any, is not handled: the new worker gets it again
                if event[0] == 'skipped':
                    self.replays_skipped += 1
                elif event[0] == 'start':
                    self._update = [event[1], None]
                else:
                    _, key, spec, passive, why, too_large = event
                    self._update = None
                    self._remember(key)
                    self._updates.append(LoadResult(self._update_tag, spec, passive, why,
                                                    too_large))

    def _remember(self, key):
        self._handled = (self._handled + [key])[-_HANDLED_KEPT:]

    @property
    def busy(self):
        """Whether a load (submitted, or an update the worker received) has not been taken by
        `poll` yet."""
        return bool(self._jobs or self._updates or self._update)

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
        overdue = []
        with self._lock:   # a restarting worker's thread walks the same queue
            while self._jobs and self._jobs[0].future is not None and self._jobs[0].future.done():
                job = self._jobs.pop(0)
                done.append(self._result(job.tag, job.future))
            done += self._updates
            self._updates = []
            self._head_started(now)
            if self._jobs and self._overdue(self._jobs[0], now):
                overdue.append(self._jobs.pop(0).tag)
            if self._update_overdue(now):
                overdue.append(self._update_tag)
                self._remember(self._update[0])   # a new worker must not load it again
                self._update = None
        if overdue:
            self.timed_out += len(overdue)
            self._restart()
        done += [LoadResult(tag, None, False, f'load timed out after {self.timeout:g} s (the '
                            'loader worker was killed and restarted)') for tag in overdue]
        return done

    def _update_overdue(self, now):
        """Whether the worker's update runs past the timeout (its clock starts at the first poll
        that sees it with the worker warmed up, as a submitted load's does)."""
        if self._update is None or self.timeout is None:
            return False
        if self._update[1] is None and self.worker_pid.done():
            self._update[1] = now
        return self._update[1] is not None and now - self._update[1] > self.timeout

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
            self._update = self._stop = None   # an update cut off is received again (latched)
            for job in self._jobs:
                job.future = job.started = None
        if pool is not None:
            self._kill(pool)
            pool.shutdown(wait=False, cancel_futures=True)
        self._starter = threading.Thread(target=self._start_normally, args=(self._generation,),
                                         name='loader_restart', daemon=True)
        self._starter.start()

    def _start_normally(self, generation):
        """`_start` from a thread at normal scheduling. The restart thread is started by the
        node's realtime control thread, and the worker it spawns (and the new pool's own threads)
        inherit its policy: at SCHED_FIFO the new worker's start-up imports, a second of CPU before
        it can lower itself, would compete with the control loop (a loaded suite run saw the
        bridge abort on a replaced worker)."""
        leave_realtime()
        self._start(generation)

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
        hook write to a pipe that is already closed, which prints a traceback. A listener is
        stopped first (its rclpy context shut down), waited for at most `STOP_WAIT`.
        """
        with self._lock:
            stop, reader = self._stop, self._reader
        if stop is not None:
            stop.set()
            reader.join(STOP_WAIT)
            self.listener_stopped = not reader.is_alive()
        with self._lock:
            pool, self._pool = self._pool, None
            self._generation += 1   # a worker still starting stops itself
        if pool is not None:
            self._kill(pool)
            pool.shutdown(wait=True, cancel_futures=True)

