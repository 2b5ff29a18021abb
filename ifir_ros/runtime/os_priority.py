"""Scheduling policy per thread (Linux keeps the policy and the niceness per thread).

`set_realtime_priority` of the nodes raises every thread of a node to SCHED_FIFO; the helpers here
bring a process, or the forked child about to become a node, back to normal scheduling;
`steal_seconds` measures the stalls that no policy inside a VM prevents.
"""
import os

__all__ = ['thread_ids', 'leave_realtime', 'normal_scheduling', 'steal_seconds']


def steal_seconds():
    """CPU time the hypervisor gave to others while this VM's vCPUs wanted it, summed over the
    vCPUs (``steal`` of /proc/stat) [s]: a stall no scheduling priority inside the VM prevents."""
    with open('/proc/stat') as f:
        fields = f.readline().split()
    return int(fields[8]) / os.sysconf('SC_CLK_TCK')


def thread_ids():
    """Native ids of this process's threads (``[0]``, the calling thread, without /proc)."""
    try:
        return [int(t) for t in os.listdir('/proc/self/task')]
    except OSError:
        return [0]


def leave_realtime(tid=0):
    """Put thread ``tid`` (0: the calling one) under SCHED_OTHER; a no-op where it already is or
    the OS has no such call. The supervisor runs it in each forked node child before its
    interpreter starts: a node raises itself to its own ``realtime_priority``."""
    try:
        os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
    except (OSError, AttributeError):
        pass


def normal_scheduling(niceness=0):
    """Leave SCHED_FIFO (inherited from a realtime node) for normal scheduling at ``niceness``:
    a helper process must never compete with the control loops it serves.

    Every thread of the process: a spawned child already runs threads of its own (started while
    its start-up imports ran) that inherited the node's SCHED_FIFO. Threads started later inherit
    from these.
    """
    for tid in thread_ids():
        leave_realtime(tid)
        try:
            os.setpriority(os.PRIO_PROCESS, tid, niceness)
        except (OSError, AttributeError):
            pass
