"""One experiment's validated sections (`Setup`) and the simulator of its probing or evaluation phase."""
from dataclasses import dataclass

from ifir_ros.core.errors import InputError
from ifir_ros.params.schema import ROS_BUILTIN, flatten, node_section
from ifir_ros.params.nodes import (BRIDGE_SCHEMA, CONTROLLER_SCHEMA, PROBE_SCHEMA, sim_kwargs,
                                   trainer_config)
from ifir_ros.experiment.config import experiment_config, find_experiment, load_document

__all__ = ['Setup', 'SECTIONS', 'load_setup', 'make_sim']


@dataclass
class Setup:
    """Every validated section of one experiment file.

    Attributes
    ----------
    path : str
        The experiment file.
    exp : dict
        The ``experiment:`` section (``experiment.config.EXPERIMENT_SCHEMA``).
    bridge, probe, controller : dict
        Those nodes' validated parameters.
    trainer : TrainerConfig
        The trainer's parameters; ``trainer.training`` holds the options training reads.
    """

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
        return self.trainer.training.reference_model.model(nc=nc)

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
