"""The report names the simulated plant as it ran, after the ``plant`` choice."""
import yaml

from ifir_ros.experiment.report import changed_load_caveat, plant_line
from ifir_ros.experiment.setup_config import load_setup


def test_calibrated_plant_line_gives_the_plant_files_plate_not_the_bridge_parameters(tmp_path):
    doc = {'plant': {'values': {'strip_width': 0.25, 'strip_thickness': 0.004, 'delay_ticks': 2,
                                'friction': 'coulomb'}}}
    path = tmp_path / 'plant.yaml'
    path.write_text(yaml.safe_dump(doc))
    setup = load_setup('joint_nominal', [('bridge', 'plant', 'calibrated'),
                                         ('bridge', 'plant_file', str(path)), ('bridge', 'strip_width', 0.03)])
    line = plant_line(setup)
    assert line.startswith(f'Simulated plant: `calibrated` (values of `{path}`)')
    assert 'plate 0.25 m wide x 4 mm' in line and 'command delay 2 tick(s)' in line
    assert 'Coulomb friction' in line and '0.03 m' not in line


def test_ideal_plant_line_turns_every_effect_off_and_cartesian_has_no_plate():
    line = plant_line(load_setup('joint_nominal', [('bridge', 'plant', 'ideal')]))
    assert 'plate 0.03 m wide x 3 mm' in line          # the bridge parameters of the config
    assert 'command delay 0 tick(s)' in line and 'ideal torque loop' in line and 'rigid joints' in line
    assert 'plate' not in plant_line(load_setup('cartesian_mimo_mr1'))


def test_the_prediction_says_when_the_evaluation_is_not_on_the_probed_load():
    caveat = changed_load_caveat(load_setup('joint_dynamics_change'))
    assert 'the 100 cm strip' in caveat and 'the 57 cm strip' in caveat
    assert 'cannot foresee the change' in caveat
    offset = changed_load_caveat(load_setup('cartesian_mimo_offset'))
    assert 'pose `cartesian_train`' in offset and 'pose `cartesian_offset`' in offset
    assert 'cannot foresee the change' in offset
    # The arm model runs from the evaluation's pose: a pose change it models, a load change not.
    arm_offset = changed_load_caveat(load_setup('cartesian_mimo_offset'), arm=True)
    assert 'runs from the evaluation\'s pose' in arm_offset and 'cannot foresee' not in arm_offset
    assert 'cannot foresee the change' in changed_load_caveat(load_setup('joint_dynamics_change'), arm=True)
    assert changed_load_caveat(load_setup('joint_nominal')) == ''
    assert changed_load_caveat(load_setup('joint_retrained')) == ''
