"""The one place that starts and stops node processes (launcher, ``ifir_experiment --ros``, the ROS
tests and the graph benchmarks all use it).

Each node runs as ``python -m ifir_ros.nodes.<name> --ros-args --params-file FILE -r __node:=<name>``
in the environment of `graph_env` (localhost-only discovery by default), in its own session so a
Ctrl-C at the terminal reaches the supervisor, which forwards it, and under normal scheduling
whatever the supervisor's own (a node raises itself to its ``realtime_priority``). Stopping sends
SIGINT (the nodes shut down cleanly) and SIGKILLs what is still running after the grace period.
"""
import itertools
import os
import signal
import subprocess
import sys
import time

from ifir_ros.core.errors import InputError
from ifir_ros.runtime.os_priority import leave_realtime

__all__ = ['NODES', 'STOP_GRACE', 'graph_env', 'fresh_domain_id', 'node_command', 'Supervisor']

NODES = ('bridge', 'controller', 'probe', 'trainer')
STOP_GRACE = 5.0   # [s] between SIGINT and SIGKILL
_DOMAINS = itertools.count()


def graph_env(domain_id=None, base=None):
    """Environment for the node processes: localhost-only Fast DDS discovery unless already set.

    Parameters
    ----------
    domain_id : int, optional
        ROS_DOMAIN_ID to use (tests pick one per run so parallel graphs do not cross-talk).
    base : dict, optional
        Starting environment (default ``os.environ``).
    """
    env = dict(os.environ if base is None else base)
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
    env.setdefault('OPENBLAS_NUM_THREADS', '1')
    env.setdefault('PYTHONUNBUFFERED', '1')
    if domain_id is not None:
        env['ROS_DOMAIN_ID'] = str(int(domain_id))
    return env


def fresh_domain_id():
    """A ROS_DOMAIN_ID in [1, 100] for a new graph: from the pid and a per-process counter.

    Successive calls of one process walk all 100 ids (53 and 100 are coprime) before one repeats,
    and different processes start at different ids, so concurrent graphs rarely share a domain
    (a fresh domain also holds no stale latched messages).
    """
    return 1 + (os.getpid() * 7 + next(_DOMAINS) * 53) % 100


def node_command(name, params_file, extra_ros_args=()):
    """argv that starts node ``name`` with a parameter file (the console script's module)."""
    if name not in NODES:
        raise InputError('nodes', f'unknown node {name!r}; known: {", ".join(NODES)}')
    return [sys.executable, '-m', f'ifir_ros.nodes.{name}', '--ros-args', '--params-file',
            os.fspath(params_file), '-r', f'__node:={name}', *extra_ros_args]


class Supervisor:
    """Node processes of one graph: start, watch, stop.

    Parameters
    ----------
    params_file : str or path
    nodes : sequence of str
        The nodes `start` starts when given no name.
    env : dict, optional
        Default `graph_env()`.
    log : callable(str)
        Progress lines (started, ready).
    log_dir : str or path, optional
        Node output goes to ``log_dir/<name>.log`` (default: inherited stdout / stderr).
    grace : float
        [s] between SIGINT and SIGKILL when stopping.
    ros_args : dict, optional
        ``{name: [ros args]}`` appended to node ``name``'s command line after its parameter file
        (``-p NAME:=VALUE`` overrides).
    """

    def __init__(self, params_file, nodes=(), env=None, log=print, log_dir=None, grace=STOP_GRACE,
                 ros_args=None):
        self.params_file = params_file
        self.ros_args = dict(ros_args or {})
        self.nodes = list(nodes)
        self.env = graph_env() if env is None else env
        self.log = log
        self.log_dir = log_dir
        self.grace = float(grace)
        self.procs = {}
        self._files = {}
        self._interrupted = False

    def log_path(self, name):
        """Where node ``name`` writes its output (None without ``log_dir``)."""
        return None if self.log_dir is None else os.path.join(self.log_dir, f'{name}.log')

    def log_text(self, name):
        """Output of node ``name`` so far ('' when it has none)."""
        path = self.log_path(name)
        try:
            with open(path) as f:
                return f.read()
        except (OSError, TypeError):
            return ''

    def start(self, name=None):
        """Start node ``name`` (default: every node of ``nodes``); returns its Popen (or None)."""
        if name is None:
            for each in self.nodes:
                self.start(each)
            return None
        out = None
        if self.log_dir is not None:
            out = self._files[name] = open(self.log_path(name), 'w')
        # Under normal scheduling whatever the supervisor's own (a benchmark's listener runs at
        # SCHED_FIFO): inherited, the nodes' start-up and the helpers they spawn ran as realtime
        # work, enough to trip the kernel's RT throttling and stall the nodes' loops.
        argv = node_command(name, self.params_file, self.ros_args.get(name, ()))
        self.procs[name] = subprocess.Popen(argv, env=self.env, stdout=out,
                                            stderr=subprocess.STDOUT if out else None,
                                            start_new_session=True, preexec_fn=leave_realtime)
        self.log(f'[ifir_launch] started {name} (pid {self.procs[name].pid})')
        return self.procs[name]

    def dead(self, failed_only=False):
        """(name, exit code) of the first node that exited (with ``failed_only``: nonzero), or None."""
        for name, proc in self.procs.items():
            code = proc.poll()
            if code is not None and not (failed_only and code == 0):
                return name, code
        return None

    def interrupt(self):
        """SIGINT every running node without waiting (`stop` or `reap` collects them later)."""
        for proc in self.procs.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        self._interrupted = True

    def stop(self, sig=signal.SIGINT):
        """Send ``sig`` to every running node (unless `interrupt` already asked them), then `reap`."""
        if not self._interrupted:
            for proc in self.procs.values():
                if proc.poll() is None:
                    proc.send_signal(sig)
        self.reap()

    def reap(self):
        """Wait up to the grace period for every node to exit; SIGKILL what is left; close logs."""
        end = time.monotonic() + self.grace
        for name in list(self.procs):
            self._wait(name, max(0.0, end - time.monotonic()))

    def stop_node(self, name, sig=signal.SIGINT):
        """Stop one node (``sig``, then SIGKILL after the grace period) and forget it; its exit code."""
        proc = self.procs[name]
        if proc.poll() is None:
            proc.send_signal(sig)
        return self._wait(name, self.grace)

    def _wait(self, name, timeout):
        proc = self.procs.pop(name)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        f = self._files.pop(name, None)
        if f is not None:
            f.close()
        return proc.returncode
