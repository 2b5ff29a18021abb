"""Probe -> train -> evaluate for one experiment, in-process and in lockstep (the embedded runner).

The same pure objects the ROS nodes wrap (ProbeRuntime, VelocityControllerRuntime, Fr3Sim) are
driven here without ROS; ``ifir_ros.experiment.ros_runner`` drives the identical sequence through
the ROS graph. Each step is its own module: ``setup_config`` (the validated sections), ``probing``,
``training``, ``prediction`` and ``evaluation``; ``results`` turns an `Outcome` into results.json's
rows.
"""
from dataclasses import dataclass
import os
import time

from ifir_ros.core.errors import InputError
from ifir_ros.core.prediction import channel as prediction_model
from ifir_ros.core.probe_data import ProbeData
from ifir_ros.formats.probe_file import save_probe_data
from ifir_ros.experiment.evaluation import evaluate, profile_tests
from ifir_ros.experiment.prediction import ifir_predicted_to_lose, predict
from ifir_ros.experiment.probing import probe
from ifir_ros.experiment.setup_config import Setup
from ifir_ros.experiment.training import train_controllers, training_key, write_controllers

__all__ = ['Outcome', 'prepare_controllers', 'run_experiment']


@dataclass
class Outcome:
    """Everything a report needs."""

    setup: Setup
    data: ProbeData
    specs: dict
    training: dict
    runs: list
    wall: dict


def prepare_controllers(setup, out_dir, say=print, cache=None):
    """Probe and train (or reuse an identical training setup from ``cache``); write the files.

    Returns (data, specs, training report, wall-time dict); both runners start here.
    """
    os.makedirs(out_dir, exist_ok=True)
    wall = {}
    t0 = time.perf_counter()
    key = training_key(setup)
    if cache is not None and key in cache:
        data, specs, training, plant = cache[key]
        save_probe_data(os.path.join(out_dir, 'probe.npz'), data)   # each folder has its own data
        say('probe + training: reusing the controllers of an identical training setup in this run')
    else:
        data = probe(setup, out_dir, say)
        wall['probe'] = time.perf_counter() - t0
        specs, training, plant = train_controllers(setup, data, say)
        if cache is not None:
            cache[key] = (data, specs, training, plant)
    wall['probe_and_train'] = time.perf_counter() - t0
    t1 = time.perf_counter()
    training['predicted'], training['prediction_model'] = predict(setup, data, specs, plant, training)
    training['prediction_band'] = prediction_model.prediction_band(data, setup.model)
    wall['predict'] = time.perf_counter() - t1
    for profile, values in training['predicted'].items():
        say(f'predicted {profile}: ' + '  '.join(f'{n}: ' + ('unstable' if v is None else f'nrmse {v:.3f}')
                                                 for n, v in values.items()))
        if ifir_predicted_to_lose(values):
            say(f'WARNING: the passive iFIR is predicted to lose to the PID on {profile}')
    write_controllers(out_dir, specs, training)
    return data, specs, training, wall


def run_experiment(setup, out_dir, say=print, cache=None):
    """Probe, train and evaluate one experiment; ``cache`` reuses probe+training across experiments."""
    t0 = time.perf_counter()
    data, specs, training, wall = prepare_controllers(setup, out_dir, say, cache)
    runs = []
    tests = profile_tests(setup)
    for i, test in enumerate(tests):
        for name in setup.exp['controllers']:
            if name not in specs:
                raise InputError('controllers', f'{name!r} was not trained (add it to trainer baselines)')
            run = evaluate(setup, name, specs[name], test)
            runs.append(run)
        say(f'evaluate {i + 1}/{len(tests)}: {test[0]}' + (f' w={test[1]:g} rad/s' if test[1] else '') +
            ''.join(f'  {r.controller}: ' + ('unstable (' + r.error + ')' if not r.stable else
                                             f'nrmse {r.nrmse:.3f}') for r in runs[-len(setup.exp["controllers"]):]))
    wall['total'] = time.perf_counter() - t0
    return Outcome(setup, data, specs, training, runs, wall)
