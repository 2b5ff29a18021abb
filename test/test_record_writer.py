"""The probe's writer process ends on the node's death between items, never inside one.

The node's death reaches the writer as SIGTERM (PDEATHSIG), and the drain's deadline as SIGALRM;
both raise ``_NodeGone``. Raised in the middle of a roll (after its MCAP file was written, before
its samples left the pending chunk), the drain wrote that chunk again and the bag and the .npz of
one record disagreed (seen once in a loaded CI run of the killed-probe fault test). Here the
signal arrives inside the recorder's own call, deterministically.
"""
import os
import signal

import pytest

from ifir_ros.runtime import record_writer as rw


class SignalledRecorder:
    """A recorder whose ``add`` receives a death signal half-way through its work."""

    def __init__(self, sig):
        self.sig, self.added, self.completed = sig, 0, False

    def add(self, *sample):
        os.kill(os.getpid(), self.sig)
        for _ in range(1000):       # bytecodes after the signal, where a handler could run
            self.added += 1
        self.completed = True


@pytest.fixture
def death_handlers():
    saved = {sig: signal.getsignal(sig) for sig in rw._DEATH_SIGNALS}
    for sig in rw._DEATH_SIGNALS:
        signal.signal(sig, rw._raise_node_gone)
    yield
    for sig, handler in saved.items():
        signal.signal(sig, handler)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, rw._DEATH_SIGNALS)


@pytest.mark.parametrize('sig', [signal.SIGTERM, signal.SIGALRM], ids=['SIGTERM', 'SIGALRM'])
def test_a_death_signal_waits_until_the_item_is_written(death_handlers, sig):
    recorder = SignalledRecorder(sig)
    with pytest.raises(rw._NodeGone):
        rw._apply_whole(recorder, 'samples', [[(0.0,)]])
    assert recorder.completed and recorder.added == 1000
    # The signals are not left blocked: the next one still ends the writer while it waits.
    assert not (set(signal.pthread_sigmask(signal.SIG_BLOCK, [])) & rw._DEATH_SIGNALS)


def test_without_the_hold_the_signal_cuts_the_item_in_half(death_handlers):
    # What the hold prevents: the handler runs inside the recorder's call.
    recorder = SignalledRecorder(signal.SIGTERM)
    with pytest.raises(rw._NodeGone):
        rw._apply(recorder, 'samples', [[(0.0,)]])
    assert not recorder.completed and recorder.added < 1000
