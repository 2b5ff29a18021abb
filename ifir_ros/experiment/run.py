"""Probe -> train -> evaluate for one experiment, in-process and in lockstep (the embedded runner).

The same pure objects the ROS nodes wrap (ProbeRuntime, VelocityControllerRuntime, Fr3Sim) are
driven here without ROS; ``ifir_ros.experiment.ros_runner`` drives the identical sequence through
the ROS graph.
"""
from dataclasses import dataclass, field
import json
import os
import time

import numpy as np

from ifir_ros.core.robot import kinematics
from ifir_ros.core.signals import profiles as signals
from ifir_ros.core.errors import InputError
from ifir_ros.core.controllers.spec import ControllerSpec
from ifir_ros.core.probe_data import ProbeData
from ifir_ros.formats.probe_file import save_probe_data
from ifir_ros.core.signals.metrics import dft_gain_phase, improvement_pct, nrmse
from ifir_ros.core.prediction import arm_model
from ifir_ros.core.prediction import channel as prediction
from ifir_ros.params.schema import ROS_BUILTIN, flatten, node_section
from ifir_ros.core.vrft.reference_model import ReferenceModel
from ifir_ros.params.nodes import trainer_config
from ifir_ros.core.training.pipeline import train
from ifir_ros.core.passivity.controller_certificate import verify_controller
from ifir_ros.runtime.controller import VelocityControllerRuntime
from ifir_ros.runtime.lockstep import SIM_DT, run_closed_loop, run_probe
from ifir_ros.runtime.probe import ProbeRuntime
from ifir_ros.params.nodes import (BRIDGE_SCHEMA, CONTROLLER_SCHEMA, PROBE_SCHEMA, controller_config,
                               probe_config, sim_kwargs)
from ifir_ros.experiment.config import experiment_config, find_experiment, load_document
from ifir_ros.experiment.progress import Progress


@dataclass
class Setup:
    """Every validated section of one experiment file."""

    path: str
    exp: dict
    bridge: dict
    probe: dict
    trainer: object
    controller: dict

    @property
    def name(self):
        return self.exp['name']

    @property
    def model(self):
        nc = 1 if self.exp['space'] == 'joint' else 3
        return ReferenceModel.from_params(self.trainer.reference_model, nc=nc)

    def phase(self, which):
        """Payload / strip / pose of the 'train' (probing) or 'eval' phase."""
        return {k: self.exp[f'{which}.{k}'] for k in ('payload', 'strip_length', 'pose')}


SECTIONS = ('bridge', 'probe', 'trainer', 'controller', 'experiment')


def load_setup(name_or_path, overrides=()):
    """Read and validate every section of an experiment YAML (bad values name their parameter).

    ``overrides``: ``(section, dotted_name, value)`` triples applied before validation, as
    ``ifir_experiment --set trainer.passivity.eps=3.0`` gives them.
    """
    path = find_experiment(name_or_path)
    doc = load_document(path)
    for section, name, value in overrides:
        if section not in SECTIONS:
            raise InputError('--set', f'unknown section {section!r}; one of {", ".join(SECTIONS)}')
        flat = flatten(doc.get(section, {}).get('ros__parameters') or {})
        flat.update(flatten({name: value}))
        doc[section] = {'ros__parameters': flat}
    sections = {name: schema.validate(node_section(doc, name), allow_unknown=ROS_BUILTIN)
                for name, schema in (('bridge', BRIDGE_SCHEMA), ('probe', PROBE_SCHEMA),
                                     ('controller', CONTROLLER_SCHEMA))}
    return Setup(path=path, exp=experiment_config(doc, path), trainer=trainer_config(
        node_section(doc, 'trainer')), **sections)


def make_sim(setup, which):
    """A fresh simulator for the 'train' or 'eval' phase, reset to that phase's pose."""
    from sim_bridge import Fr3Sim
    phase = setup.phase(which)
    sim = Fr3Sim(**sim_kwargs(setup.bridge, payload=phase['payload'], strip_length=phase['strip_length'],
                              seed=setup.exp['seed']))
    sim.reset(phase['pose'])
    return sim


# --------------------------------------------------------------------------------------- probing
def probe(setup, out_dir, say):
    """Run the probe in the training setup; returns ProbeData (also written to out_dir/probe.npz)."""
    sim = make_sim(setup, 'train')
    runtime = ProbeRuntime(probe_config(setup.probe, payload=setup.exp['train.payload']))
    t0 = time.perf_counter()
    seconds = runtime.total * SIM_DT
    with Progress(say, 'probe', fraction=lambda: runtime.progress,
                  detail=lambda f: f'{f * seconds:.0f} of {seconds:.0f} s of data'):
        result = run_probe(sim, runtime)
    if result.error:
        raise InputError('probe', f'the simulator aborted while probing: {result.error}')
    data = result.to_probe_data()
    save_probe_data(os.path.join(out_dir, 'probe.npz'), data)
    say(f'probe: {data.u.shape[0] * data.ts:.0f} s of data ({data.u.shape[1]} channel(s)) in '
        f'{time.perf_counter() - t0:.1f} s wall')
    return data


# --------------------------------------------------------------------------------------- training
def train_controllers(setup, data, say):
    """(specs by name, training report, the prediction's plant model of ``data`` or None).

    Per-axis SISO designs are assembled into diagonal MIMO files; their plant models are per axis,
    so none is returned for the whole record then.
    """
    say(f'training on {data.u.shape[0]} samples x {data.u.shape[1]} channel(s): '
        + ', '.join(['ifir'] + list(setup.trainer['baselines'])))
    if not setup.exp['siso_per_axis'] or data.u.shape[1] == 1:
        with Progress(say, 'training'):
            result = train(data, setup.trainer, progress=say)
        return result.specs, result.report, result.plant
    per_axis = []
    for axis in range(data.u.shape[1]):
        say(f'axis {"xyz"[axis]}:')
        axis_data = ProbeData(u=data.u[:, [axis]], y=data.y[:, [axis]], ts=data.ts,
                              segments=data.segments, meta=data.meta)
        with Progress(say, f'training axis {"xyz"[axis]}'):
            per_axis.append(train(axis_data, setup.trainer, progress=say))
    specs = {name: diagonal_spec([r.specs[name] for r in per_axis]) for name in per_axis[0].specs}
    report = {'data': per_axis[0].report['data'], 'per_axis': [r.report for r in per_axis],
              'controllers': {name: s.training for name, s in specs.items()}}
    return specs, report, None


def diagonal_spec(specs):
    """One diagonal nc x nc controller from nc SISO ones (SISO per axis in one file)."""
    first, nc = specs[0], len(specs)

    def diag(values):
        out = np.zeros((nc, nc) if np.ndim(values[0]) == 2 else (len(values[0]), nc, nc))
        for i, v in enumerate(values):
            out[..., i, i] = np.asarray(v)[..., 0, 0]
        return out

    training = {'seconds': round(sum(s.training['seconds'] for s in specs), 4),
                'samples': first.training['samples'], 'solver': first.training['solver'],
                'per_axis': [s.training for s in specs]}
    if first.kind == 'ifir':
        spec = ControllerSpec(kind='ifir', ts=first.ts, nc=nc, order=first.order, H=diag([s.H for s in specs]),
                              Gamma=diag([s.Gamma for s in specs]), reference_model=first.reference_model,
                              passivity={}, training=training)
    else:
        spec = ControllerSpec(kind='pid', ts=first.ts, nc=nc, kp=diag([s.kp for s in specs]),
                              ki=diag([s.ki for s in specs]), kd=diag([s.kd for s in specs]),
                              derivative_filter_tau=first.derivative_filter_tau,
                              reference_model=first.reference_model, passivity={}, training=training)
    spec.passivity = verify_controller(spec).to_dict()
    return spec


# --------------------------------------------------------------------------------------- evaluation
@dataclass
class Run:
    """One closed-loop evaluation: 1 kHz reference, target, response and outcome."""

    controller: str
    profile: str
    t: np.ndarray
    r: np.ndarray
    target: np.ndarray
    y: np.ndarray
    error: str = None
    w: float = None
    extra: dict = field(default_factory=dict)

    @property
    def stable(self):
        return self.error is None

    @property
    def nrmse(self):
        return nrmse(self.y, self.target) if self.stable else None


def profile_tests(setup):
    """(profile, w, duration, r(t)) for every evaluation test of the experiment."""
    exp, joint = setup.exp, setup.exp['space'] == 'joint'
    direction = np.asarray(exp['direction'], float)
    direction = np.ones(1) if joint else direction / np.linalg.norm(direction)
    tests = []
    for profile in exp['profiles']:
        if profile == 'step':
            amp, t0 = exp['step.amplitude'], exp['step.t0']
            tests.append(('step', None, exp['step.duration'],
                          lambda t, a=amp, t0=t0: np.outer(signals.step(t, a, t0), direction)))
        elif profile == 'trapezoid':
            tests.append(('trapezoid', None, exp['trapezoid.duration'],
                          lambda t: np.outer(signals.trapezoid(t, exp['trapezoid.v_max'], exp['trapezoid.t_ramp'],
                                                               exp['trapezoid.t_flat'], t0=0.2), direction)))
        elif profile == 'random':
            tests.append(('random', None, exp['random.duration'], lambda t: _random_profile(t, exp, direction)))
        elif profile == 'bode':
            for w in exp['bode.frequencies']:
                duration = exp['bode.settle'] + exp['bode.periods'] * 2 * np.pi / w + 0.05
                ones = np.ones_like(direction)
                tests.append(('bode', w, duration, lambda t, w=w, a=exp['bode.amplitude'], ones=ones:
                              np.outer(signals.sinusoid(t, a, w), ones)))
    return tests


def _random_profile(t, exp, direction):
    """Sum of cosines with random phases, independent per axis, zero at t = 0 by a smooth fade-in."""
    fade = np.clip(np.asarray(t) / 0.3, 0.0, 1.0)
    fade = fade * fade * (3 - 2 * fade)
    axes = [signals.sum_of_cosines(t, exp['random.amplitude'], exp['random.w_min'], exp['random.w_max'],
                                   exp['random.n'], seed=exp['seed'] + 17 * i) for i in range(len(direction))]
    return np.stack(axes, axis=1) * fade[:, None]


def evaluate(setup, name, spec, test):
    """Run one controller on one test in the evaluation setup; returns a Run.

    The profile is sampled once on a 1 kHz grid of run time tau (the sum of cosines is scaled to
    its peak over the whole test); the controller reads it at its ticks, and the target
    y* = M_r(r) is simulated on the same grid, so both are compared at the measured instants.
    """
    profile, w, duration, reference = test
    values = dict(setup.controller)
    values.update(mode=spec.kind, rate_hz=1.0 / spec.ts, allow_non_passive=(name == 'ifir_unconstrained'))
    runtime = VelocityControllerRuntime(controller_config(values))
    runtime.load(spec)
    sim = make_sim(setup, 'eval')
    n_grid = int(round(duration / SIM_DT)) + 2
    tau = np.arange(n_grid) * SIM_DT
    r_grid = reference(tau)
    target_grid = setup.model.simulate(r_grid, SIM_DT)
    t_begin = sim.time

    def r_at(t):
        return r_grid[min(int(round((t - t_begin) / SIM_DT)), n_grid - 1)]

    log = run_closed_loop(sim, runtime, r_at, duration)
    k = np.minimum(np.rint((log.t[:log.n] - t_begin) / SIM_DT).astype(int), n_grid - 1)
    y = _measured_output(setup, runtime, log)
    error = log.error
    speed_limit = setup.exp['stability.max_speed']
    if error is None and speed_limit and np.max(np.abs(y)) > speed_limit:
        error = 'speed_limit'
    return Run(name, profile, tau[k], r_grid[k], target_grid[k], y, error=error, w=w,
               extra={'energy': runtime.energy, 'faults': list(runtime.faults),
                      'tau_cmd': log.tau_cmd[:log.n].copy()})


def _measured_output(setup, runtime, log):
    """The physical output at 1 kHz: joint velocity, or the flange linear velocity J_v(q) dq."""
    n = log.n
    if setup.exp['space'] == 'joint':
        return log.dq[:n][:, list(runtime.config.joint_indices)]
    return np.array([kinematics.jacobian(log.q[k])[:3] @ log.dq[k] for k in range(n)])


def bode_point(run, settle):
    """Closed-loop gain and phase per channel at the run's test frequency (None if unstable)."""
    if not run.stable:
        return None
    gain, phase = dft_gain_phase(run.r, run.y, SIM_DT, run.w, settle=settle)
    return np.atleast_1d(gain), np.atleast_1d(phase)


# --------------------------------------------------------------------------------------- one experiment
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
    key = _training_key(setup)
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
    training['prediction_band'] = prediction.prediction_band(data, setup.model)
    wall['predict'] = time.perf_counter() - t1
    for profile, values in training['predicted'].items():
        say(f'predicted {profile}: ' + '  '.join(f'{n}: ' + ('unstable' if v is None else f'nrmse {v:.3f}')
                                                 for n, v in values.items()))
        if _ifir_predicted_to_lose(values):
            say(f'WARNING: the passive iFIR is predicted to lose to the PID on {profile}')
    _write_controllers(out_dir, specs, training)
    return data, specs, training, wall


def predict(setup, data, specs, plant=None, notes=None):
    """Predicted NRMSE per non-Bode profile and controller, from the probe data alone.

    A Cartesian record with its joint record is predicted on its arm model (``core/prediction/arm_model.py``),
    run from the evaluation's start pose with the controller's pose task; any other record, and one
    whose joint record cannot identify the arm, on the channel model (``plant``, or fitted here to
    ``data``: ``core/prediction/channel.py``). Both models are at the record's own period (1 kHz), so the
    references are the evaluation's own profiles sampled there, and each controller runs with the
    runtime's timing.

    Parameters
    ----------
    notes : dict, optional
        Gets ``prediction_fallback``, the arm model's refusal, when the channel model predicts a
        Cartesian record in its place.

    Returns
    -------
    (dict profile -> {name: NRMSE or None}, model) : model is 'arm' or 'channels'.
    """
    arm, refusal = prediction_arm(setup, data)
    if notes is not None:
        notes.pop('prediction_fallback', None)      # a cached training's note is of its own run
        if refusal is not None:
            notes['prediction_fallback'] = refusal
    if arm is None and plant is None:
        plant = prediction.line_corrected_plant(data)
    ts = data.ts
    references = {}
    for profile, _, duration, reference in profile_tests(setup):
        if profile != 'bode':
            references[profile] = reference(np.arange(int(round(duration / ts)) + 1) * ts)
    if arm is None:
        return prediction.predict_nrmse(plant, specs, references, setup.model), 'channels'
    model, q0, gains = arm
    return prediction.loop_nrmse(lambda spec, r: arm_model.simulate_cartesian_loop(model, spec, r, q0, gains),
                                 specs, references, setup.model, ts), 'arm'


def prediction_arm(setup, data):
    """((ArmModel, evaluation start pose, the controller's pose-task gains), None), or None and why
    not: no reason when the experiment is not Cartesian or the record has no joint record,
    ``arm model refused: field: reason`` when the joint record cannot identify the arm."""
    if setup.exp['space'] != 'cartesian' or not data.has_joint_record:
        return None, None
    from sim_bridge.state import named_poses
    try:
        model = arm_model.identify_arm(data)
    except InputError as err:
        return None, f'arm model refused: {err}'
    q0 = named_poses()[setup.exp['eval.pose']]
    return (model, q0, controller_config(dict(setup.controller)).task_gains), None


def _ifir_predicted_to_lose(values):
    pid, ifir = values.get('pid'), values.get('ifir')
    if 'pid' not in values or 'ifir' not in values:
        return False
    return ifir is None or (pid is not None and ifir > pid)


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


def _training_key(setup):
    return json.dumps([setup.bridge, setup.probe, setup.trainer.values, setup.phase('train'),
                       setup.exp['seed'], setup.exp['siso_per_axis']], sort_keys=True, default=str)


def _write_controllers(out_dir, specs, training):
    from ifir_ros.formats.controller_file import save_controller
    folder = os.path.join(out_dir, 'controllers')
    os.makedirs(folder, exist_ok=True)
    for name, spec in specs.items():
        save_controller(os.path.join(folder, f'{name}.yaml'), spec)
    with open(os.path.join(folder, 'training.json'), 'w') as f:
        json.dump(training, f, indent=2, default=lambda o: o.tolist() if hasattr(o, 'tolist') else str(o))


def summary_rows(outcome):
    """results.json rows: one per (case, non-Bode profile)."""
    exp = outcome.setup.exp
    paper = {p: i for i, p in enumerate(exp['paper.profiles'])}
    rows = []
    for profile in [p for p in exp['profiles'] if p != 'bode']:
        runs = {r.controller: r for r in outcome.runs if r.profile == profile}
        nrmse_ = {c: (runs[c].nrmse if c in runs else None) for c in ('pid', 'ifir', 'ifir_unconstrained')}
        stable = {c: (runs[c].stable if c in runs else None) for c in ('pid', 'ifir', 'ifir_unconstrained')}
        imp = (improvement_pct(nrmse_['pid'], nrmse_['ifir'])
               if nrmse_['pid'] is not None and nrmse_['ifir'] is not None else None)
        predicted = outcome.training.get('predicted', {}).get(profile, {})
        row = {'case': exp['case'], 'profile': profile, 'nrmse': nrmse_, 'improvement_pct': imp,
               'stable': stable,
               'predicted': {c: predicted.get(c) for c in ('pid', 'ifir', 'ifir_unconstrained')},
               'prediction_band': outcome.training.get('prediction_band')}
        if profile in paper:
            i = paper[profile]
            row['paper'] = {'pid': _at(exp['paper.pid'], i), 'ifir': _at(exp['paper.ifir'], i),
                            'improvement_pct': _at(exp['paper.improvement_pct'], i)}
            if exp['paper.ifir_unconstrained']:
                row['paper']['ifir_unconstrained'] = exp['paper.ifir_unconstrained']
        rows.append(row)
    return rows


def _at(values, i):
    return values[i] if i < len(values) else None
