"""Probe recording off the control path.

`ProbeRecorder` writes a closed MCAP file, the bag's metadata and the ``.npz`` once per roll
(1 s of samples): pure-Python serialisation of 3000 messages and two file writes, tens to hundreds
of milliseconds, and over a second for the first roll (imports). Done in the probe's 1 kHz state
callback, that stalls the probe past the robot's 20 ms communication timeout.

`RecordWriter` runs the recorder in a spawned writer process. The node hands it samples in
batches through a pipe (a few microseconds per sample) and never waits for it: when more than
``max_pending`` batches are unwritten the new batch is dropped and counted in ``lost``, so a slow
disk costs data, never the robot. The end of the record (``close``) is asynchronous too; `poll`
says when the files are complete.
"""
import ctypes
import multiprocessing
import os
import queue
import signal

from ifir_ros.runtime.os_priority import normal_scheduling

__all__ = ['RecordWriter', 'die_with_parent']

_PR_SET_PDEATHSIG = 1
_DRAIN_SECONDS = 15    # [s] after the node's death, for the samples already in the pipe
_START_TIMEOUT = 60.0  # [s] for the writer to start (imports) before the node gives up


class _NodeGone(BaseException):
    """The node that owns this helper process died (SIGKILL included)."""


class _Death:
    """Handler of the node's death (SIGTERM, from the kernel) and of the drain's deadline (SIGALRM).

    The signal is noted at once but raised as `_NodeGone` only while the writer waits for an item
    (`get`), never while it writes one. Raised inside a roll, after its MCAP file was written and
    before its samples left the pending chunk, it had the drain write that chunk a second time, so
    the bag and the .npz of one record disagreed. Python runs the handler in the main thread
    between bytecodes, so the flags need no lock.
    """

    def __init__(self):
        self.seen = False
        self.waiting = False

    def __call__(self, signum, frame):
        self.seen = True
        if self.waiting:
            raise _NodeGone()

    def get(self, items, timeout=None):
        """The next item, or `_NodeGone` when the signal came (before or during the wait)."""
        self.waiting = True
        try:
            if self.seen:
                raise _NodeGone()
            return items.get(timeout=timeout)
        finally:
            self.waiting = False


def die_with_parent(sig=signal.SIGTERM):
    """Have the kernel send ``sig`` to this process when its parent dies (Linux prctl
    PR_SET_PDEATHSIG); True when set. A killed node must not leave its helpers behind."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        ok = libc.prctl(_PR_SET_PDEATHSIG, int(sig), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False
    parent = multiprocessing.parent_process()
    if ok and parent is not None and os.getppid() != parent.pid:
        os.kill(os.getpid(), sig)   # the parent was gone before the request took effect
    return ok


def _serve(out_dir, npz_path, items, done, written):
    """Writer process: apply the node's items to a `ProbeRecorder` until ``close``."""
    death = _Death()
    signal.signal(signal.SIGTERM, death)
    signal.signal(signal.SIGINT, signal.SIG_IGN)   # the node's Ctrl-C is the node's to handle
    die_with_parent()
    normal_scheduling()
    from ifir_ros.runtime.probe_recorder import ProbeRecorder
    try:
        recorder = ProbeRecorder(out_dir, npz_path=npz_path)
    except Exception as exc:  # noqa: BLE001 - reported to the node, which logs it
        done.put(('error', f'{type(exc).__name__}: {exc}'))
        return
    done.put(('ready', os.getpid()))
    try:
        _take_items(recorder, items, done, written, death)
    except _NodeGone:
        # The node was killed: keep every sample it handed over, then end. A message it was
        # killed in the middle of writing never completes, so the drain has a deadline.
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        deadline = _Death()
        signal.signal(signal.SIGALRM, deadline)
        signal.alarm(_DRAIN_SECONDS)
        try:
            while True:
                kind, *args = deadline.get(items, timeout=0.2)
                if kind == 'samples':
                    _apply(recorder, kind, args)
        except (_NodeGone, queue.Empty):
            pass
        finally:
            signal.alarm(0)
        recorder.close()
    finally:
        # The work is done: the node's death signal, which may arrive while this process runs
        # its exit finalizers, has nothing left to interrupt.
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        signal.signal(signal.SIGALRM, signal.SIG_IGN)


def _take_items(recorder, items, done, written, death):
    failed = None
    while True:
        kind, *args = death.get(items)
        try:
            if failed is None:
                _apply(recorder, kind, args)
        except Exception as exc:  # noqa: BLE001 - keep taking items; the node learns why at close
            failed = f'{type(exc).__name__}: {exc}'
        if kind == 'samples':
            with written.get_lock():
                written.value += 1
        if kind == 'close':
            done.put(('error', failed) if failed else ('closed', str(recorder.npz_path)))
            return


def _apply(recorder, kind, args):
    if kind == 'samples':
        for sample in args[0]:
            recorder.add(*sample)
    elif kind == 'segment':
        recorder.start_segment()
    elif kind == 'meta':
        recorder.set_meta(args[0])
    elif kind == 'invalid':
        recorder.mark_invalid(args[0])
    elif kind == 'close':
        recorder.close(*args)


class RecordWriter:
    """`ProbeRecorder` in a writer process (see the module docstring).

    Parameters
    ----------
    out_dir : str or Path
        The bag directory (checked by the node with a `ProbeRecorder` of its own first).
    npz_path : str or Path, optional
    batch : int
        Samples per message to the writer.
    max_pending : int
        Unwritten batches beyond which new samples are dropped (and counted).
    """

    def __init__(self, out_dir, npz_path=None, batch=50, max_pending=400):
        context = multiprocessing.get_context('spawn')
        self._items = context.Queue()
        self._done = context.Queue()
        self._written = context.Value('l', 0)
        self._proc = context.Process(target=_serve, name='probe_writer', daemon=True,
                                     args=(str(out_dir), None if npz_path is None else str(npz_path),
                                           self._items, self._done, self._written))
        self._proc.start()
        self._wait_ready()
        self.batch = int(batch)
        self.max_pending = int(max_pending)
        self._pending = []
        self._sent = 0
        self.lost = 0
        self.result = None
        self.closing = False

    def _wait_ready(self):
        """Block until the writer runs (before the probe commands anything), so the first
        samples do not queue up behind the writer's imports."""
        try:
            kind, detail = self._done.get(timeout=_START_TIMEOUT)
        except queue.Empty:
            self.stop()
            raise OSError(f'the writer process did not start within {_START_TIMEOUT:g} s') from None
        if kind != 'ready':
            self.stop()
            raise OSError(f'the writer process failed: {detail}')

    def add(self, t, u, y, q, dq, tau, command=None):
        """Queue one sample and the command the probe sent with it (never blocks)."""
        self._pending.append((float(t), u, y, q, dq, tau, command))
        if len(self._pending) >= self.batch:
            self._send_samples()

    def _send_samples(self):
        if not self._pending:
            return
        if self._sent - self._written.value >= self.max_pending:
            self.lost += len(self._pending)
        else:
            self._items.put(('samples', self._pending))
            self._sent += 1
        self._pending = []

    def _send(self, *item):
        self._send_samples()   # what was added before an item is written before it
        self._items.put(item)

    def start_segment(self):
        """The next sample starts a new segment."""
        self._send('segment')

    def set_meta(self, meta):
        """Metadata written with every roll."""
        self._send('meta', dict(meta))

    def mark_invalid(self, reason):
        """Mark the record invalid (e.g. the robot aborted while it was recorded)."""
        self._send('invalid', str(reason))

    def close(self, meta=None, segments=None):
        """Write the last roll and finish; `poll` tells when it is done."""
        self._send('close', meta, None if segments is None else [int(s) for s in segments])
        self.closing = True

    def poll(self):
        """None while writing; ('closed', npz path) or ('error', reason) once finished."""
        if self.result is None:
            try:
                self.result = self._done.get_nowait()
            except queue.Empty:
                if not self._proc.is_alive() and self._done.empty():
                    self.result = ('error', f'writer process exited with {self._proc.exitcode}')
        return self.result

    def stop(self):
        """End the writer process (what it has not written is lost)."""
        if self._proc.is_alive():
            self._proc.terminate()
        self._proc.join(2.0)
