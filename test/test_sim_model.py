"""Model generation, kinematics and input checks of sim_bridge (no long runs)."""
import mujoco
import numpy as np
import pytest

from ifir_ros.core.errors import InputError
from sim_bridge import (AbortParams, Fr3Sim, JointParams, LoadParams, ModelOptions, NoiseParams,
                        PipelineParams, StripParams, fr3_mjcf, strip_modes)
from sim_bridge import fr3_data as fr3


def dh_flange(q):
    """Independent modified-DH forward kinematics: (4, 4) flange pose."""
    def link(a, d, alpha, theta):
        ca, sa, ct, st = np.cos(alpha), np.sin(alpha), np.cos(theta), np.sin(theta)
        return np.array([[ct, -st, 0, a],
                         [st * ca, ct * ca, -sa, -d * sa],
                         [st * sa, ct * sa, ca, d * ca],
                         [0, 0, 0, 1]])
    pose = np.eye(4)
    for (a, d, alpha), qi in zip(fr3.DH, q):
        pose = pose @ link(a, d, alpha, qi)
    return pose @ link(0.0, fr3.FLANGE_D, 0.0, 0.0)


@pytest.fixture(scope='module')
def sim_none():
    return Fr3Sim(payload='none')


def test_flange_check_value(sim_none):
    sim_none.set_joint_state(fr3.CHECK_Q)
    np.testing.assert_allclose(sim_none.flange_position(), [0.3069, 0.0, 0.5903], atol=1e-4)


def test_flange_pose_matches_dh(sim_none):
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = rng.uniform(fr3.Q_MIN + 0.1, fr3.Q_MAX - 0.1)
        sim_none.set_joint_state(q)
        np.testing.assert_allclose(sim_none.flange_pose(), dh_flange(q), atol=1e-12)


def test_jacobian_matches_finite_differences(sim_none):
    rng = np.random.default_rng(7)
    h = 1e-6
    for _ in range(4):
        q = rng.uniform(fr3.Q_MIN + 0.1, fr3.Q_MAX - 0.1)
        sim_none.set_joint_state(q)
        jac = sim_none.jacobian()
        assert jac.shape == (6, 7)
        np.testing.assert_array_equal(sim_none.jacobian_linear(), jac[:3])
        fd = np.zeros((6, 7))
        for i in range(7):
            dq = np.zeros(7)
            dq[i] = h
            plus, minus = dh_flange(q + dq), dh_flange(q - dq)
            fd[:3, i] = (plus[:3, 3] - minus[:3, 3]) / (2 * h)
            # Angular velocity: the skew part of dR/dq R^T.
            w = (plus[:3, :3] - minus[:3, :3]) / (2 * h) @ dh_flange(q)[:3, :3].T
            fd[3:, i] = [w[2, 1], w[0, 2], w[1, 0]]
        np.testing.assert_allclose(jac, fd, atol=1e-7)


def test_ee_velocity_is_jacobian_times_dq(sim_none):
    dq = np.array([0.1, -0.2, 0.3, 0.1, -0.1, 0.2, 0.5])
    sim_none.reset('cartesian_train')
    sim_none.set_joint_state(sim_none.named_poses['cartesian_train'], dq)
    p0 = sim_none.flange_position()
    sim_none.step(np.zeros(7))
    # A 1 ms step: the flange displacement over dt is the linear velocity to first order.
    v = sim_none.ee_velocity()
    np.testing.assert_allclose(v, (sim_none.flange_position() - p0) / 1e-3, rtol=0.02, atol=1e-3)


def test_named_poses(sim_none):
    assert set(sim_none.named_poses) >= {'home', 'joint_space', 'cartesian_train', 'cartesian_offset'}
    positions = {}
    for name, q in sim_none.named_poses.items():
        assert np.all(q > fr3.Q_MIN + 0.3) and np.all(q < fr3.Q_MAX - 0.1), name
        sim_none.reset(name)
        np.testing.assert_array_equal(sim_none.step(np.zeros(7)).q, q)
        sigma = np.linalg.svd(sim_none.jacobian(), compute_uv=False)
        assert sigma.min() > 0.1, name          # away from singularities
        positions[name] = sim_none.flange_position()
    sim_none.reset('joint_space')
    # Joint 7's axis (flange z) vertical, so the strip swings in the horizontal plane.
    np.testing.assert_allclose(np.abs(sim_none.flange_pose()[2, 2]), 1.0, atol=1e-12)
    assert np.linalg.norm(positions['cartesian_train'] - positions['cartesian_offset']) >= 0.15


def test_strip_modes_closed_form():
    f = strip_modes(1.0, 0.03, 0.003, 11.9e9, 720.0)
    ei, rho_a = 11.9e9 * 0.03 * 0.003 ** 3 / 12, 720 * 0.03 * 0.003
    np.testing.assert_allclose(f[0], 1.875104 ** 2 / (2 * np.pi) * np.sqrt(ei / rho_a), rtol=1e-12)
    np.testing.assert_allclose(f[:2], [1.97, 12.35], rtol=5e-3)
    np.testing.assert_allclose(strip_modes(0.57)[:2], [6.06, 38.0], rtol=5e-3)
    # f ~ 1/L^2
    np.testing.assert_allclose(strip_modes(0.5) / strip_modes(1.0), 4.0, rtol=1e-12)


def test_generated_strip_model_parameters():
    strip = StripParams(length=0.8, segments=16, damping_ratio=0.02)
    model = mujoco.MjModel.from_xml_string(fr3_mjcf(ModelOptions(payload='strip', strip=strip)))
    hinges = [model.joint(f'strip_hinge{i}') for i in range(16)]
    stiffness = np.array([model.jnt_stiffness[h.id] for h in hinges])
    ei_over_l = 11.9e9 * 0.03 * 0.003 ** 3 / 12 / 0.05
    np.testing.assert_allclose(stiffness, [2 * ei_over_l] + [ei_over_l] * 15, rtol=1e-9)
    damping = np.array([model.dof_damping[h.dofadr[0]] for h in hinges])
    np.testing.assert_allclose(damping / stiffness, 2 * 0.02 / (2 * np.pi * strip_modes(0.8)[0]),
                               rtol=1e-9)
    strip_mass = sum(model.body(f'strip_seg{i}').mass[0] for i in range(16))
    np.testing.assert_allclose(strip_mass, 720 * 0.03 * 0.003 * 0.8, rtol=1e-9)
    # Hinges turn about joint 7's axis; gravity compensation on the links only.
    for h in hinges:
        np.testing.assert_array_equal(model.jnt_axis[h.id], [0, 0, 1])
    assert all(model.body_gravcomp[model.body(f'fr3_link{i}').id] == 1 for i in range(1, 8))
    assert all(model.body_gravcomp[model.body(f'strip_seg{i}').id] == 0 for i in range(16))
    np.testing.assert_allclose(model.dof_armature[:7], fr3.ARMATURE)
    np.testing.assert_allclose(model.dof_frictionloss[:7], fr3.FRICTION)
    np.testing.assert_allclose(model.actuator_ctrlrange[:, 1], fr3.TAU_MAX)


@pytest.mark.parametrize('make, field', [
    (lambda: Fr3Sim(payload='box'), 'payload'),
    (lambda: Fr3Sim(strip_length=-1.0), 'strip_length'),
    (lambda: StripParams(segments=1), 'strip_segments'),
    (lambda: Fr3Sim(integrator='leapfrog'), 'integrator'),
    (lambda: LoadParams(mass=0.0), 'load_mass'),
    (lambda: NoiseParams(q_noise_std=-1.0), 'q_noise_std'),
    (lambda: AbortParams(comm_timeout_ticks=0), 'comm_timeout_ticks'),
    (lambda: Fr3Sim(locked_joints=(7,)), 'locked_joints'),
    (lambda: PipelineParams(cutoff_hz=0.0), 'cutoff_hz'),
    (lambda: JointParams(friction_scale=-1.0), 'friction_scale'),
    (lambda: Fr3Sim(noise={'q_noise_std': 0.1}), 'noise'),
], ids=['payload', 'strip_length', 'segments', 'integrator', 'load_mass', 'q_noise', 'comm_ticks',
        'locked', 'cutoff', 'friction', 'group_type'])
def test_bad_constructor_arguments(make, field):
    with pytest.raises(InputError) as err:
        make()
    assert err.value.field == field


def test_bad_runtime_input(sim_none):
    sim_none.reset('home')
    for bad in (np.zeros(6), [np.nan] * 7, np.full(7, np.inf)):
        with pytest.raises(InputError, match='tau'):
            sim_none.step(bad)
    with pytest.raises(InputError, match='pose'):
        sim_none.reset('nowhere')
    with pytest.raises(InputError, match='q'):
        sim_none.set_joint_state(fr3.Q_MAX + 0.1)
    with pytest.raises(InputError, match='payload'):
        sim_none.set_strip_state(np.zeros(10))
    # A rejected command leaves the held one untouched.
    sim_none.step(np.ones(7))
    with pytest.raises(InputError):
        sim_none.step([np.nan] * 7)
    np.testing.assert_array_equal(sim_none.step(None).tau_cmd, np.ones(7))


def test_bridge_parameters_map_onto_the_simulator_groups():
    from ifir_ros.params.nodes import BRIDGE_SCHEMA, sim_kwargs
    values = BRIDGE_SCHEMA.validate({})
    kwargs = sim_kwargs(values)
    assert kwargs['strip'] == StripParams() and kwargs['noise'] == NoiseParams()
    assert kwargs['load'] == LoadParams() and kwargs['aborts'] == AbortParams()
    # The bridge stands in for Robot::control, whose rate limiter is on.
    assert kwargs['pipeline'] == PipelineParams(rate_limit=True)
    changed = sim_kwargs(BRIDGE_SCHEMA.validate({'strip_thickness': 0.004, 'dq_noise_std': 0.01}))
    assert changed['strip'].thickness == 0.004 and changed['noise'].dq_noise_std == 0.01
    sim = Fr3Sim(**changed)
    assert sim.options.strip.thickness == 0.004 and sim.options.strip.length == values['strip_length']


def test_parameter_modules_import_without_mujoco():
    import subprocess
    import sys
    code = ('import sys, ifir_ros.params.nodes, sim_bridge.params, sim_bridge.strip; '
            'assert "mujoco" not in sys.modules, "mujoco imported"')
    subprocess.run([sys.executable, '-c', code], check=True)


def test_simulator_reads_the_controllers_kinematics():
    from ifir_ros.core.robot import kinematics as kin
    assert fr3.JOINT_NAMES is kin.JOINT_NAMES
    np.testing.assert_array_equal(fr3.DH, np.column_stack((kin.DH_A, kin.DH_D, kin.DH_ALPHA))[:7])
    assert fr3.FLANGE_D == kin.DH_D[7]


def test_plant_choice_ideal_calibrated_custom(tmp_path):
    from ifir_ros.params.nodes import BRIDGE_SCHEMA, sim_kwargs
    effects = {'delay_ticks': 2, 'torque_bandwidth_hz': 150.0, 'dq_filter_hz': 80.0, 'friction': 'gaz',
               'joint_stiffness': [0.0] * 6 + [4000.0], 'strip_width': 0.05}
    ideal = sim_kwargs(BRIDGE_SCHEMA.validate(dict(effects, plant='ideal')))
    # ideal: every effect off whatever its parameter; the strip as set.
    assert ideal['pipeline'].delay_ticks == 0 and ideal['pipeline'].torque_bandwidth_hz == 0.0
    assert ideal['noise'].dq_filter_hz == 0.0 and ideal['joints'] == JointParams()
    assert ideal['strip'].width == 0.05
    custom = sim_kwargs(BRIDGE_SCHEMA.validate(dict(effects, plant='custom')))
    assert custom['pipeline'].delay_ticks == 2 and custom['joints'].friction == 'gaz'
    assert custom['joints'].stiffness[6] == 4000.0 and custom['noise'].dq_filter_hz == 80.0
    path = tmp_path / 'plant.yaml'
    path.write_text('plant:\n  values: {delay_ticks: 1, strip_width: 0.12, strip_mount: middle}\n')
    with pytest.raises(InputError) as err:  # a value set against the file's is refused, not replaced
        sim_kwargs(BRIDGE_SCHEMA.validate(dict(effects, plant='calibrated', plant_file=str(path))))
    assert err.value.field == 'delay_ticks'
    rest = {k: v for k, v in effects.items() if k not in ('delay_ticks', 'strip_width')}
    calibrated = sim_kwargs(BRIDGE_SCHEMA.validate(dict(rest, plant='calibrated',
                                                        plant_file=str(path))))
    # calibrated: the file's values apply, the parameters it does not name stay as set.
    assert calibrated['pipeline'].delay_ticks == 1 and calibrated['strip'].width == 0.12
    assert calibrated['strip'].mount == 'middle' and calibrated['joints'].friction == 'gaz'
    path.write_text('plant:\n  values: {seed: 3}\n')
    with pytest.raises(InputError) as err:
        sim_kwargs(BRIDGE_SCHEMA.validate({'plant': 'calibrated', 'plant_file': str(path)}))
    assert err.value.field == 'plant_file'
    path.write_text('plant:\n  values: {delay_ticks: -1}\n')
    with pytest.raises(InputError) as err:
        sim_kwargs(BRIDGE_SCHEMA.validate({'plant': 'calibrated', 'plant_file': str(path)}))
    assert err.value.field == 'plant_file values.delay_ticks'
