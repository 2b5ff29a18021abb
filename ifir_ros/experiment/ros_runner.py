"""Probe -> train -> evaluate where every evaluation runs ``ifir_bridge`` + ``ifir_controller`` as
processes in lockstep and this process drives the reference over ROS topics.

Probing and training are the embedded runner's (`run.prepare_controllers`): they are offline
steps whose result is the controller files, and the embedded probe already drives the same
`ProbeRuntime` the probe node wraps; putting 180 s of 1 kHz probing through the graph would only
add wall time. Only the evaluation runs through the graph: one `ros_evaluation.GraphRun` per
(test, controller), run one after another, with the next run's graph started while the current
one is driven.
"""
import os
import tempfile
import time

from ifir_ros.core.errors import InputError
from ifir_ros.runtime.clocks import SIM_DT
from ifir_ros.experiment.ros_evaluation import GraphRun
from ifir_ros.experiment.ros_session import DomainTaken
from ifir_ros.experiment.evaluation import profile_tests
from ifir_ros.experiment.run import Outcome, prepare_controllers

__all__ = ['run_experiment_ros', 'evaluate_ros']

_ATTEMPTS = 3          # runs of one evaluation when its domain turned out to be shared


def evaluate_ros(setup, name, spec, test, work_dir):
    """Run one controller on one test through the ROS graph; returns the same Run as `evaluation.evaluate`.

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

    Returns
    -------
    evaluation.Run
        ``extra`` holds ``tau_cmd`` (N, 7) [Nm], the command held during each 1 ms sample, and
        ``wall`` [s]: ``startup`` (finish() called -> first command), ``run``, ``total``.

    Raises
    ------
    ros_session.GraphError
        A node died, refused its configuration or the graph hung.
    """
    graph_run = GraphRun(setup, name, spec, test, work_dir)
    try:
        return graph_run.finish()
    finally:
        graph_run.close()


def run_experiment_ros(setup, out_dir, say=print, cache=None):
    """Probe, train (as the embedded runner) and evaluate through the ROS graph; returns run.Outcome.

    Parameters
    ----------
    setup : setup_config.Setup
    out_dir : str
    say : callable(str)
        Progress lines.
    cache : dict, optional
        Reuses probe + training across experiments with an identical training setup.

    Returns
    -------
    run.Outcome
        ``wall`` adds ``evaluate`` [s] and ``ros_real_time_factor`` (simulated / evaluation time).
    """
    t0 = time.perf_counter()
    data, specs, training, wall = prepare_controllers(setup, out_dir, say, cache)
    for name in setup.exp['controllers']:
        if name not in specs:
            raise InputError('controllers', f'{name!r} was not trained (add it to trainer baselines)')
    runs = _evaluate_all(setup, specs, say)
    t_eval = time.perf_counter() - t0 - wall['probe_and_train']
    simulated = sum(len(r.y) for r in runs) * SIM_DT
    wall['evaluate'] = t_eval
    wall['ros_real_time_factor'] = simulated / max(t_eval, 1e-9)
    wall['total'] = time.perf_counter() - t0
    say(f'ros evaluation: {len(runs)} graph runs, {simulated:.1f} s simulated in {t_eval:.1f} s wall '
        f'(real-time factor {wall["ros_real_time_factor"]:.2f})')
    return Outcome(setup, data, specs, training, runs, wall)


def _evaluate_all(setup, specs, say):
    """Every (test, controller) through its own graph, the next graph starting during the current run."""
    tests = profile_tests(setup)
    names = setup.exp['controllers']
    jobs = [(i, test, name) for i, test in enumerate(tests) for name in names]
    runs = []
    with tempfile.TemporaryDirectory(prefix='ifir_ros_eval_') as tmp:
        def start(job, retry=0):
            i, test, name = job
            work = os.path.join(tmp, f'{i}_{name}_{retry}')
            os.makedirs(work)
            return GraphRun(setup, name, specs[name], test, work)

        live = []     # every graph started, so that a failure stops all of them
        try:
            for j, (i, test, name) in enumerate(jobs):
                if j == 0:
                    live.append(start(jobs[0]))
                if j + 1 < len(jobs):
                    live.append(start(jobs[j + 1]))
                runs.append(_finish(live, j, start, jobs[j], say))
                if j:
                    live[j - 1].close()
                if name == names[-1]:
                    say(_progress_line(i, tests, runs[-len(names):]))
        finally:
            for graph_run in live:
                graph_run.close()
    return runs


def _finish(live, j, start, job, say):
    """Drive graph j; a run whose domain turned out to be shared is repeated in a fresh domain."""
    for attempt in range(_ATTEMPTS):
        try:
            return live[j].finish()
        except DomainTaken as exc:
            if attempt + 1 == _ATTEMPTS:
                raise
            say(f'{job[2]} on test {job[0] + 1}: {exc}; running it again in another domain')
            live[j].close()
            live[j] = start(job, retry=attempt + 1)


def _progress_line(i, tests, runs):
    test = tests[i]
    return (f'evaluate {i + 1}/{len(tests)} (ros): {test[0]}' + (f' w={test[1]:g} rad/s' if test[1] else '') +
            ''.join(f'  {r.controller}: ' + ('unstable (' + r.error + ')' if not r.stable else
                                             f'nrmse {r.nrmse:.3f}') +
                    f' [{r.extra["wall"]["startup"]:.1f}+{r.extra["wall"]["run"]:.1f} s]' for r in runs))
