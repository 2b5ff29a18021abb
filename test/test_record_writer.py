"""The probe's writer process ends on the node's death between items, never inside one.

The node's death reaches the writer as SIGTERM (PDEATHSIG), and the drain's deadline as SIGALRM.
Raised in the middle of a roll (after its MCAP file was written, before its samples left the
pending chunk), the writer's ``_NodeGone`` had the drain write that chunk again, so the bag and the
.npz of one record disagreed (seen once in a loaded CI run of the killed-probe fault test). Here
the signal arrives inside the recorder's own call, and during a blocking wait, deterministically.
"""
import multiprocessing
import os
import signal
import time

import pytest

from ifir_ros.runtime import recorder_process as rw


class SignalledRecorder:
    """A recorder whose ``add`` receives a signal half-way through its work."""

    def __init__(self, sig):
        self.sig, self.added, self.completed = sig, 0, False

    def add(self, *sample):
        os.kill(os.getpid(), self.sig)
        for _ in range(1000):       # bytecodes after the signal, where a handler runs
            self.added += 1
        self.completed = True


@pytest.fixture
def handler():
    """A `_Death` installed for SIGTERM and SIGALRM (the previous handlers restored after)."""
    death = rw._Death()
    saved = {sig: signal.signal(sig, death) for sig in (signal.SIGTERM, signal.SIGALRM)}
    yield death
    signal.setitimer(signal.ITIMER_REAL, 0.0)
    for sig, previous in saved.items():
        signal.signal(sig, previous)


@pytest.mark.parametrize('sig', [signal.SIGTERM, signal.SIGALRM], ids=['SIGTERM', 'SIGALRM'])
def test_a_death_signal_lets_the_item_finish_and_ends_the_next_wait(handler, sig):
    items = multiprocessing.get_context('spawn').Queue()
    items.put(('samples', []))
    time.sleep(0.1)                 # the queue's feeder thread has written it to the pipe
    recorder = SignalledRecorder(sig)
    rw._apply(recorder, 'samples', [[(0.0,)]])
    assert recorder.completed and recorder.added == 1000
    assert handler.seen
    with pytest.raises(rw._NodeGone):
        handler.get(items)
    # The item still waiting was not taken: the drain takes it.
    assert items.get(timeout=5) == ('samples', [])


def test_a_death_signal_breaks_a_blocking_wait(handler):
    # A message the node was killed in the middle of sending never completes: the wait itself
    # must end on the signal.
    items = multiprocessing.get_context('spawn').Queue()
    signal.setitimer(signal.ITIMER_REAL, 0.05)
    start = time.monotonic()
    with pytest.raises(rw._NodeGone):
        handler.get(items)
    assert time.monotonic() - start < 5.0
