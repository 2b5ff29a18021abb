"""The experiment's controllers: trained on its probe record and written with ``training.json``.

A record is trained whole, or with ``siso_per_axis`` one SISO design per axis assembled into
diagonal MIMO files.
"""
import json
import os

import numpy as np

from ifir_ros.core.controllers.spec import ControllerSpec
from ifir_ros.core.passivity.controller_certificate import certify_controller
from ifir_ros.core.probe_data import ProbeData
from ifir_ros.core.training.pipeline import train
from ifir_ros.formats.controller_file import save_controller
from ifir_ros.experiment.progress import Progress

__all__ = ['train_controllers', 'diagonal_spec', 'training_key', 'write_controllers']


def train_controllers(setup, data, say):
    """(specs by name, training report, the prediction's plant model of ``data`` or None).

    Per-axis SISO designs are assembled into diagonal MIMO files; their plant models are per axis,
    so none is returned for the whole record then.
    """
    options = setup.trainer.training
    say(f'training on {data.u.shape[0]} samples x {data.u.shape[1]} channel(s): '
        + ', '.join(['ifir'] + list(options.baselines)))
    if not setup.exp['siso_per_axis'] or data.u.shape[1] == 1:
        with Progress(say, 'training'):
            result = train(data, options, progress=say)
        return result.specs, result.report, result.plant
    per_axis = []
    for axis in range(data.u.shape[1]):
        say(f'axis {"xyz"[axis]}:')
        axis_data = ProbeData(u=data.u[:, [axis]], y=data.y[:, [axis]], ts=data.ts,
                              segments=data.segments, meta=data.meta)
        with Progress(say, f'training axis {"xyz"[axis]}'):
            per_axis.append(train(axis_data, options, progress=say))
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
    spec.passivity = certify_controller(spec).to_dict()
    return spec


def training_key(setup):
    """What makes two experiments' probing and training the same (``run.prepare_controllers``'s cache)."""
    return json.dumps([setup.bridge, setup.probe, setup.trainer.values, setup.phase('train'),
                       setup.exp['seed'], setup.exp['siso_per_axis']], sort_keys=True, default=str)


def write_controllers(out_dir, specs, training):
    """``out_dir/controllers/``: one controller file per spec and ``training.json``."""
    folder = os.path.join(out_dir, 'controllers')
    os.makedirs(folder, exist_ok=True)
    for name, spec in specs.items():
        save_controller(os.path.join(folder, f'{name}.yaml'), spec)
    with open(os.path.join(folder, 'training.json'), 'w') as f:
        json.dump(training, f, indent=2, default=lambda o: o.tolist() if hasattr(o, 'tolist') else str(o))
