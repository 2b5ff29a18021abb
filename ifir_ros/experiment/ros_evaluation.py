"""One controller on one test through ``ifir_bridge`` + ``ifir_controller`` in lockstep.

A fresh bridge + controller pair starts in its own ROS domain (localhost discovery) from a
generated parameter file, so the simulator, its noise generator and the controller state start
exactly as `evaluation.evaluate` creates them; a `ros_session.LockstepSession` drives the reference and
records. The result is the same `evaluation.Run` as `evaluation.evaluate` (1 kHz t, r, target, y, error), so
`report.write_report` works unchanged and, without measurement noise, the numbers agree bit for bit.
"""
from dataclasses import dataclass
import os
import time

import numpy as np

from ifir_ros.core.robot import kinematics
from ifir_ros.formats.controller_file import save_controller
from ifir_ros.params.nodes import controller_config
from ifir_ros.params.schema import write_parameter_file
from ifir_ros.runtime.clocks import SIM_DT
from ifir_ros.supervisor import Supervisor, fresh_domain_id, graph_env
from ifir_ros.experiment.ros_params import graph_sections
from ifir_ros.experiment.ros_session import GraphError, LockstepSession
from ifir_ros.experiment.evaluation import Run, commanded_joints

__all__ = ['RunPlan', 'GraphRun']


@dataclass(frozen=True)
class RunPlan:
    """What one evaluation runs: the controller, the test and the test's 1 kHz grid of run time.

    Grid index k is run time k ms. Bridge tick b is the embedded runner's sample b - 1 and reads
    the grid at k = b + 1, so n recorded states need n + 2 grid points.

    Attributes
    ----------
    controller : str
    profile : str
    w : float or None
        Frequency of a ``bode`` test [rad/s].
    tau : (n + 2,) ndarray
        Run time [s].
    reference : (n + 2, nc) ndarray
        The test's reference on the grid [rad/s or m/s].
    target : (n + 2, nc) ndarray
        The reference model's response to `reference`.
    """

    controller: str
    profile: str
    w: float
    tau: np.ndarray
    reference: np.ndarray
    target: np.ndarray

    @classmethod
    def of(cls, setup, name, test):
        """The plan of controller `name` on `test` (``(profile, w, duration, reference)``)."""
        n = int(round(test[2] / SIM_DT))
        tau = np.arange(n + 2) * SIM_DT
        reference = test[3](tau)
        return cls(name, test[0], test[1], tau, reference, setup.model.simulate(reference, SIM_DT))

    @property
    def n(self):
        """1 ms states to record."""
        return len(self.tau) - 2


class GraphRun:
    """One evaluation's graph, started at construction and driven by `finish`.

    Starting is separate from driving so that the next run's processes can import, build the
    model and discover each other while the current run is driven (`run_experiment_ros` keeps one
    graph ahead); nothing moves before `finish`, because the bridge waits for the first command and
    the controller for this process's first reference.

    Parameters
    ----------
    setup : setup_config.Setup
    name : str
        Controller name.
    spec : ControllerSpec
    test : tuple
        ``(profile, w, duration, reference)`` from `evaluation.profile_tests`.
    work_dir : str
        Where the parameter file, controller file and node logs of this run are written.

    Raises
    ------
    GraphError
        The node processes could not be started.
    """

    def __init__(self, setup, name, spec, test, work_dir):
        self.setup = setup
        self.plan = RunPlan.of(setup, name, test)
        controller_file = os.path.join(work_dir, f'{name}.yaml')
        save_controller(controller_file, spec)
        sections = graph_sections(setup, name, spec, controller_file)
        params = write_parameter_file(os.path.join(work_dir, 'params.yaml'), sections)
        # A fresh domain per evaluation: no stale latched messages of an earlier graph.
        domain = fresh_domain_id()
        self.t_created = time.monotonic()
        self.session = LockstepSession(domain, setup, self.plan.reference, self.plan.n,
                                       sections['bridge']['lockstep_period_ticks'])
        self.graph = Supervisor(params, ('bridge', 'controller'), env=graph_env(domain),
                                log=lambda line: None, log_dir=work_dir)
        self._closed = False
        try:
            self.graph.start()
        except OSError as exc:
            self.close()
            raise GraphError(f'cannot start the node processes: {exc}') from None

    def _close_session(self):
        if not self._closed:
            self._closed = True
            self.session.close()

    def close(self):
        """Stop (or reap) the node processes and close this process's ROS context (idempotent)."""
        self._close_session()
        self.graph.stop()

    def finish(self):
        """Drive the run to its end, stop the graph and return the `evaluation.Run`.

        Returns
        -------
        evaluation.Run
            ``extra`` holds ``tau_cmd`` (N, 7) [Nm], the command held during each 1 ms sample, and
            ``wall`` [s]: ``startup`` (finish() called -> first command), ``run``, ``total``,
            ``since_start`` (construction -> end).
        """
        t0 = time.monotonic()
        session = self.session
        try:
            session.spin(self.graph)
            ran = time.monotonic()
        except BaseException:
            self.close()
            raise
        # The nodes shut down in the background (close() reaps them), overlapping the next run.
        self._close_session()
        self.graph.interrupt()
        first = session.first_command_wall or ran
        wall = {'startup': max(first - t0, 0.0), 'run': ran - max(first, t0),
                'total': time.monotonic() - t0, 'since_start': time.monotonic() - self.t_created}
        return _to_run(self.setup, self.plan, session, wall)


def _to_run(setup, plan, session, wall):
    """Run of bridge ticks 1..m (embedded samples 0..m-1, grid indices 2..m+1), m the last tick."""
    m = session.last_tick()
    ticks = np.arange(1, m + 1)
    if not np.all(session.received[ticks]):
        missing = ticks[~session.received[ticks]]
        raise GraphError(f'{missing.size} joint states missing (first: tick {missing[0]})')
    q, dq = session.q[ticks], session.dq[ticks]
    if setup.exp['space'] == 'joint':
        y = dq[:, list(controller_config(setup.controller).joint_indices)]
    else:
        y = np.array([kinematics.jacobian(q[i])[:3] @ dq[i] for i in range(m)])
    error = session.error
    speed_limit = setup.exp['stability.max_speed']
    if error is None and speed_limit and np.max(np.abs(y)) > speed_limit:
        error = 'speed_limit'
    k = np.minimum(ticks + 1, len(plan.tau) - 1)
    return Run(plan.controller, plan.profile, plan.tau[k], plan.reference[k], plan.target[k], y,
               error=error, w=plan.w, extra={'tau_cmd': _held_commands(session, m),
                                             'commanded': commanded_joints(setup), 'wall': wall})


def _held_commands(session, m):
    """(m, 7) command held during each 1 ms sample: command i covers samples iP .. iP + P - 1."""
    out = np.full((m, 7), np.nan)
    for i, c in enumerate(session.commands):
        lo = i * session.P
        if lo >= m:
            break
        out[lo:lo + session.P] = c
    return out
