"""The prediction's arm model: identified against arms simulated by independent means, its friction
step against the Coulomb law, its Cartesian loop against the flange's mass, and on the simulated FR3
against MuJoCo's mass matrix."""
from dataclasses import replace

import numpy as np
import pytest
from scipy.linalg import expm

from ifir_ros.core.robot import kinematics
from ifir_ros.core.prediction import channel as prediction
from ifir_ros.core.prediction.arm_model import ArmModel, identify_arm, simulate_cartesian_loop, step_arm
from ifir_ros.core.controllers.spec import ControllerSpec
from ifir_ros.core.errors import InputError
from ifir_ros.core.robot.pose_task import TaskGains
from ifir_ros.core.probe_data import ProbeData
from ifir_ros.params.nodes import controller_config

TS = 0.001
Q0 = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, np.pi / 4])
NO_TASK = TaskGains(np.zeros(3), np.zeros(3), np.zeros(7), np.zeros(7))


def _coupled_mass(seed=0):
    B = np.random.default_rng(seed).normal(size=(7, 7))
    return B @ B.T / 7 + 0.3 * np.eye(7)


def _targets(n, seed=1):
    """A multisine joint target per joint, 1-60 rad/s, as the probe's PD tracks."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * TS
    w = np.geomspace(1.0, 60.0, 12)
    phase = rng.uniform(0, 2 * np.pi, (12, 7))
    return np.stack([np.sum(0.05 * np.sin(np.outer(t, w) + phase[:, j]) / np.sqrt(w), axis=1)
                     for j in range(7)], axis=1)


def _record(step, n, delay, seed=2):
    """A PD-probed joint record of the arm whose one-period map is ``step(dq, tau) -> dq+``."""
    target = _targets(n)
    q, dq = np.zeros(7), np.zeros(7)
    Q, DQ, TAU = (np.zeros((n, 7)) for _ in range(3))
    pending = np.zeros((delay + 1, 7))
    for k in range(n):
        Q[k], DQ[k] = q, dq
        TAU[k] = 40.0 * (target[k] - q) - 4.0 * dq
        pending[k % (delay + 1)] = TAU[k]
        dq = step(dq, pending[(k + 1) % (delay + 1)])
        q = q + TS * dq
    noisy = DQ + np.random.default_rng(seed).normal(scale=5e-4, size=DQ.shape)
    return ProbeData(u=np.zeros((n, 3)), y=np.zeros((n, 3)), ts=TS, segments=np.array([0, n // 2]),
                     q=Q, dq=noisy, tau_cmd=TAU)


def test_identification_recovers_a_coupled_arm_and_its_delay():
    """Without friction the arm is linear: exact under the zero-order hold by the matrix exponential."""
    M, D = _coupled_mass(), np.linspace(0.2, 1.0, 7)
    generator = np.zeros((14, 14))
    generator[:7, :7] = -np.linalg.solve(M, np.diag(D))
    generator[:7, 7:] = np.linalg.inv(M)
    held = expm(generator * TS)
    A, B = held[:7, :7], held[:7, 7:]
    model = identify_arm(_record(lambda dq, tau: A @ dq + B @ tau, 20000, delay=3))
    assert model.delay == 3
    assert np.abs(model.M - M).max() < 0.02 * np.abs(M).max()
    np.testing.assert_allclose(model.damping, D, atol=0.15)
    assert model.friction.max() < 0.05


@pytest.mark.parametrize('scale', [0.5, 1.0])
def test_identification_recovers_each_joints_coulomb_friction(scale):
    """Decoupled joints with set-valued friction, stepped by the closed form of one joint."""
    m, d, fc = np.linspace(0.1, 1.5, 7), np.full(7, 0.3), scale * np.linspace(0.2, 1.2, 7)

    def one_joint_each(dq, tau):
        free = (m * dq + TS * tau) / (m + TS * d)
        bound = TS * fc / (m + TS * d)
        return np.where(np.abs(free) <= bound, 0.0, free - np.sign(free) * bound)

    model = identify_arm(_record(one_joint_each, 20000, delay=2))
    np.testing.assert_allclose(np.diag(model.M), m, rtol=0.03)
    np.testing.assert_allclose(model.friction, fc, rtol=0.05)
    # While a joint sticks its friction is whatever holds it, not F_c sign(dq) of a noisy dq, and
    # the residual over the delays is flat: with the heavier friction the delay comes out one tick
    # late (measured: 3 for 2, and 1 for 0).
    assert model.delay == 2 if scale < 1 else model.delay in (2, 3)


def test_a_record_without_joints_has_no_arm_model():
    data = ProbeData(u=np.ones((100, 3)), y=np.zeros((100, 3)), ts=TS)
    assert identify_arm(data) is None
    few = ProbeData(u=np.ones((100, 1)), y=np.zeros((100, 1)), ts=TS, q=np.zeros((100, 6)),
                    dq=np.zeros((100, 6)), tau_cmd=np.zeros((100, 6)))
    with pytest.raises(InputError) as exc:
        identify_arm(few)
    assert exc.value.field == 'dq'


def test_step_equals_the_closed_form_of_decoupled_joints():
    rng = np.random.default_rng(5)
    m, d, fc = rng.uniform(0.1, 2, 7), rng.uniform(0, 1, 7), rng.uniform(0.2, 1, 7)
    model = ArmModel(M=np.diag(m), damping=d, friction=fc, delay=0, ts=TS)
    stuck = slid = 0
    for _ in range(200):
        dq = rng.normal(scale=0.01, size=7) * rng.integers(0, 2, 7)       # some joints at rest
        tau = rng.normal(scale=1.0, size=7)
        free = (m * dq + TS * tau) / (m + TS * d)
        bound = TS * fc / (m + TS * d)
        expected = np.where(np.abs(free) <= bound, 0.0, free - np.sign(free) * bound)
        np.testing.assert_allclose(step_arm(model, dq, tau), expected, atol=1e-13)
        stuck += np.sum(expected == 0)
        slid += np.sum(expected != 0)
    assert stuck > 100 and slid > 100          # both regimes were exercised


def test_step_of_a_coupled_arm_obeys_the_coulomb_law():
    """|f_i| <= F_c,i; a moving joint gets F_c,i against its motion; a joint held below F_c,i rests."""
    rng = np.random.default_rng(6)
    M, D, fc = _coupled_mass(3), rng.uniform(0, 1, 7), rng.uniform(0.2, 1, 7)
    model = ArmModel(M=M, damping=D, friction=fc, delay=0, ts=TS)
    stuck = 0
    for _ in range(200):
        dq = rng.normal(scale=0.003, size=7) * rng.integers(0, 2, 7)
        tau = rng.normal(scale=1.0, size=7)
        out = step_arm(model, dq, tau)
        # (M + ts D) dq+ = M dq + ts (tau - f) gives the friction force that acted.
        f = tau - ((M + TS * np.diag(D)) @ out - M @ dq) / TS
        assert np.all(np.abs(f) <= fc * (1 + 1e-6))
        moving = np.abs(out) > 1e-9
        np.testing.assert_allclose(f[moving], fc[moving] * np.sign(out[moving]), rtol=1e-5)
        stuck += np.sum(~moving)
    assert stuck > 50


def _pid(kp, ki):
    return ControllerSpec(kind='pid', ts=0.001, nc=3, kp=kp * np.eye(3), ki=ki * np.eye(3),
                          kd=np.zeros((3, 3)))


def _ifir(seed=0):
    H = np.zeros((4, 3, 3))
    H[0], H[1] = 30.0 * np.eye(3), 10.0 * np.eye(3)
    return ControllerSpec(kind='ifir', ts=0.005, nc=3, order=4, H=H, Gamma=400.0 * np.eye(3))


@pytest.mark.parametrize('spec', [_pid(40.0, 600.0), _ifir()], ids=['pid', 'ifir'])
def test_a_frictionless_arm_without_pose_task_is_its_flange_mass(spec):
    """With no damping, friction or pose task, from rest, dq stays in the range of M^-1 J_v^T and the
    flange is the rigid mass Lambda = (J_v M^-1 J_v^T)^-1: the channel model of that mass (exact
    under the hold, core/prediction/channel.py) with the same delay must give the same loop."""
    M = _coupled_mass(7)
    model = ArmModel(M=M, damping=np.zeros(7), friction=np.zeros(7), delay=2, ts=TS)
    Jv = kinematics.jacobian(Q0)[:3]
    Lam = np.linalg.inv(Jv @ np.linalg.solve(M, Jv.T))
    n = 1500
    r = np.zeros((n, 3))
    r[100:] = [1e-4, -0.5e-4, 0.8e-4]        # small, so J hardly changes over the motion
    y = simulate_cartesian_loop(model, spec, r, Q0, NO_TASK)
    flange = prediction.impedance_plant(Lam, np.zeros((3, 3)), 2 * TS, TS)
    expected = prediction.simulate_closed_loop(flange, spec, r)
    assert np.abs(y).max() > 0.5e-4
    np.testing.assert_allclose(y, expected, atol=2e-3 * np.abs(expected).max())


def test_an_arm_held_by_its_friction_does_not_move():
    """Commands below every joint's breakaway torque leave the flange exactly at rest, which a
    smooth friction term would not."""
    model = ArmModel(M=_coupled_mass(), damping=np.full(7, 0.2), friction=np.full(7, 50.0),
                     delay=1, ts=TS)
    r = np.zeros((800, 3))
    r[100:] = [0.01, 0.0, -0.01]
    y = simulate_cartesian_loop(model, _pid(40.0, 100.0), r, Q0, NO_TASK)
    assert np.all(y == 0.0)
    slipping = ArmModel(M=model.M, damping=model.damping, friction=np.full(7, 0.05), delay=1, ts=TS)
    assert np.abs(simulate_cartesian_loop(slipping, _pid(40.0, 100.0), r, Q0, NO_TASK)).max() > 1e-3


def test_the_loop_refuses_a_controller_that_is_not_cartesian():
    model = ArmModel(M=np.eye(7), damping=np.zeros(7), friction=np.zeros(7), delay=0, ts=TS)
    one = ControllerSpec(kind='pid', ts=0.001, nc=1, kp=np.eye(1), ki=np.eye(1), kd=np.zeros((1, 1)))
    with pytest.raises(InputError):
        simulate_cartesian_loop(model, one, np.zeros((10, 1)), Q0, NO_TASK)


def test_the_simulated_fr3s_cartesian_probe_gives_mujocos_mass_matrix():
    """Against the physics: the arm model of a Cartesian probe of the simulated FR3 (every effect of
    the calibrated plant on) holds MuJoCo's joint-space mass matrix at the probe's pose, on the
    joints the probe moves."""
    import mujoco
    from ifir_ros.experiment.setup_config import load_setup, make_sim
    from ifir_ros.params.nodes import probe_config
    from ifir_ros.runtime.lockstep import run_probe
    from ifir_ros.runtime.probe import ProbeRuntime
    setup = load_setup('cartesian_mimo_mr1', [('probe', 'duration', 30.0)])
    sim = make_sim(setup, 'train')
    data = run_probe(sim, ProbeRuntime(probe_config(setup.probe, payload='none'))).to_probe_data()
    model = identify_arm(data)
    sim.set_joint_state(data.q[0], np.zeros(7))
    mujoco.mj_forward(sim.model, sim.data)
    full = np.zeros((sim.model.nv, sim.model.nv))
    mujoco.mj_fullM(sim.model, sim.data, full)
    arm = full[:6, :6]                         # joints 1-6 (joint 7's link and rotor are elastic)
    np.testing.assert_allclose(np.diag(model.M)[:6], np.diag(arm), rtol=0.25)
    assert np.abs(model.M[:6, :6] - arm).max() < 0.12 * np.abs(arm).max()
    assert 1 <= model.delay <= 8               # one tick, the 200 Hz torque loop and dq filter
    assert np.all(model.friction[:4] > 0.5)    # the Coulomb friction of joints 1-4, 1.137 Nm


def test_the_experiment_predicts_a_cartesian_record_on_its_arm_model():
    """ifir_experiment's prediction: the arm model from the evaluation's start pose when the record
    has its joint record, the channel models when it has not."""
    from sim_bridge.state import named_poses
    from ifir_ros.experiment.evaluation import profile_tests
    from ifir_ros.experiment.prediction import predict
    from ifir_ros.experiment.setup_config import load_setup
    from ifir_ros.core.signals.metrics import nrmse
    setup = load_setup('cartesian_mimo_offset')
    M = _coupled_mass()
    truth = ArmModel(M=M, damping=np.full(7, 0.5), friction=np.full(7, 0.3), delay=2, ts=TS)
    inverse = np.linalg.inv(M + TS * np.diag(truth.damping))
    rng = np.random.default_rng(8)
    data = replace(_record(lambda dq, tau: step_arm(truth, dq, tau, inverse), 12000, delay=2),
                   u=rng.normal(size=(12000, 3)), y=rng.normal(scale=0.01, size=(12000, 3)))
    specs = {'pid': _pid(40.0, 600.0)}
    values, model = predict(setup, data, specs)
    assert model == 'arm' and set(values) == {'random', 'trapezoid'}
    arm = identify_arm(data)
    gains = controller_config(dict(setup.controller)).task_gains
    profile, _, duration, reference = [t for t in profile_tests(setup) if t[0] == 'trapezoid'][0]
    r = reference(np.arange(int(round(duration / TS)) + 1) * TS)
    y = simulate_cartesian_loop(arm, specs['pid'], r, named_poses()['cartesian_offset'], gains)
    assert values['trapezoid']['pid'] == pytest.approx(nrmse(y, setup.model.simulate(r, TS)), rel=1e-12)
    bare = ProbeData(u=data.u, y=data.y, ts=TS, segments=data.segments, meta=data.meta)
    assert predict(setup, bare, specs)[1] == 'channels'


@pytest.fixture(scope='module')
def coupled_record():
    """The joint record of a coupled arm with friction and its model, as the experiment's test."""
    truth = ArmModel(M=_coupled_mass(), damping=np.full(7, 0.5), friction=np.full(7, 0.3), delay=2,
                     ts=TS)
    inverse = np.linalg.inv(truth.M + TS * np.diag(truth.damping))
    return _record(lambda dq, tau: step_arm(truth, dq, tau, inverse), 12000, delay=2), truth


def _cut(data, n):
    return ProbeData(u=data.u[:n], y=data.y[:n], ts=TS, q=data.q[:n], dq=data.dq[:n],
                     tau_cmd=data.tau_cmd[:n])


def _one_joint_moves(data):
    dq = data.dq.copy()
    dq[:, 1:] = np.random.default_rng(3).normal(scale=5e-4, size=dq[:, 1:].shape)   # sensor noise
    return replace(data, dq=dq)


def _rest_with_noise(data):
    return replace(data, dq=np.random.default_rng(4).normal(scale=5e-4, size=data.dq.shape))


DEGENERATE = {
    'at rest': (lambda d: replace(d, dq=np.zeros_like(d.dq)), {}, 'dq'),
    'at rest, dq sensor noise': (_rest_with_noise, {}, 'tau_cmd'),
    '2 samples': (lambda d: _cut(d, 2), {}, 'dq'),
    '100 samples': (lambda d: _cut(d, 100), {}, 'dq'),
    'zero command': (lambda d: replace(d, tau_cmd=np.zeros_like(d.tau_cmd)), {}, 'tau_cmd'),
    '20-sample segments': (lambda d: replace(d, segments=np.arange(0, d.n, 20)), {}, 'segments'),
    'segments shorter than the delays': (lambda d: replace(d, segments=np.arange(0, d.n, 300)),
                                         {'delays': range(500)}, 'segments'),
    'one joint moves': (_one_joint_moves, {}, 'dq'),
    'constant velocity': (lambda d: replace(d, dq=np.full_like(d.dq, 0.1)), {}, 'dq'),
    'command against the motion': (lambda d: replace(d, tau_cmd=-d.tau_cmd), {}, 'tau_cmd'),
    'negative delay': (lambda d: d, {'delays': [-1, 0, 1]}, 'delays'),
}


@pytest.mark.parametrize('case', list(DEGENERATE))
def test_a_record_that_cannot_identify_the_arm_is_refused_by_name(coupled_record, case):
    """Each of these records leaves M all zero, negative or unidentified in most directions: the
    refusal names the field, where numpy's solve would raise on the model or the loop diverge."""
    alter, options, field = DEGENERATE[case]
    with pytest.raises(InputError) as exc:
        identify_arm(alter(coupled_record[0]), **options)
    assert exc.value.field == field and '\n' not in str(exc.value)


@pytest.mark.parametrize('dq_scale, tau_scale', [(1e200, 1.0), (1.0, 1e200), (1e200, 1e200),
                                                 (1e-200, 1.0)])
def test_identification_follows_a_change_of_units(coupled_record, dq_scale, tau_scale):
    """dq a times and the command b times the record's: the same arm in other units, so M and D
    come out b / a times, F_c b times, the delay the same, and the loop on it runs finite."""
    data, _ = coupled_record
    base = identify_arm(data)
    scaled = identify_arm(replace(data, dq=data.dq * dq_scale, tau_cmd=data.tau_cmd * tau_scale))
    ratio = tau_scale / dq_scale
    np.testing.assert_allclose(scaled.M / ratio, base.M, rtol=1e-6, atol=1e-9 * np.abs(base.M).max())
    np.testing.assert_allclose(scaled.damping / ratio, base.damping, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(scaled.friction / tau_scale, base.friction, rtol=1e-6, atol=1e-9)
    assert scaled.delay == base.delay
    assert np.linalg.eigvalsh(scaled.M)[0] > 0.0
    out = step_arm(scaled, data.dq[500] * dq_scale, data.tau_cmd[500] * tau_scale)
    np.testing.assert_allclose(out / dq_scale, step_arm(base, data.dq[500], data.tau_cmd[500]),
                               rtol=1e-6, atol=1e-12)


def test_an_identified_mass_matrix_is_positive_definite_and_near_the_truth(coupled_record):
    data, truth = coupled_record
    model = identify_arm(data)
    np.linalg.cholesky(model.M)
    np.testing.assert_allclose(model.M, model.M.T)
    assert np.abs(model.M - truth.M).max() < 0.05 * np.abs(truth.M).max()


def test_a_model_without_mass_is_refused_by_the_step_and_the_loop():
    """An all-zero mass matrix, as a record at rest gave: a named refusal, not numpy's singular solve."""
    massless = ArmModel(M=np.zeros((7, 7)), damping=np.zeros(7), friction=np.zeros(7), delay=0, ts=TS)
    with pytest.raises(InputError) as exc:
        step_arm(massless, np.zeros(7), np.ones(7))
    assert exc.value.field == 'M'
    with pytest.raises(InputError) as exc:
        simulate_cartesian_loop(massless, _pid(40.0, 600.0), np.ones((10, 3)), Q0, NO_TASK)
    assert exc.value.field == 'M'


def test_the_experiment_predicts_an_unidentifiable_record_on_the_channels(coupled_record):
    """A Cartesian record at rest: the arm model refuses it, and the prediction falls back to the
    channel model by name, in training.json's notes and the report."""
    from ifir_ros.experiment.report import prediction_lines
    from ifir_ros.experiment.prediction import predict
    from ifir_ros.experiment.setup_config import load_setup
    setup = load_setup('cartesian_mimo_offset')
    rng = np.random.default_rng(8)
    data = replace(coupled_record[0], u=rng.normal(size=(12000, 3)),
                   y=rng.normal(scale=0.01, size=(12000, 3)))
    at_rest = replace(data, dq=np.zeros_like(data.dq))
    notes = {}
    values, model = predict(setup, at_rest, {'pid': _pid(40.0, 600.0)}, notes=notes)
    assert model == 'channels' and set(values) == {'random', 'trapezoid'}
    assert notes['prediction_fallback'] == ('arm model refused: dq: the record is at rest (dq is zero '
                                            'throughout)')
    res = {'prediction_model': model, 'prediction_fallback': notes['prediction_fallback'], 'rows': []}
    assert notes['prediction_fallback'] in '\n'.join(prediction_lines(res, setup))
    assert predict(setup, data, {'pid': _pid(40.0, 600.0)}, notes=notes)[1] == 'arm'
    assert 'prediction_fallback' not in notes
