"""VelocityControllerRuntime: tracking, timeouts, references, Cartesian torque, swaps, refusal."""
import math
import warnings
from pathlib import Path

import numpy as np
import pytest

from ifir_ros.core.robot import kinematics as kin
from ifir_ros.core.errors import InputError, NotPassiveError
from ifir_ros.core.robot.pose_task import orientation_error, pose_task_torque
from ifir_ros.runtime.controller import VelocityControllerRuntime
from ifir_ros.runtime.controller_config import ControllerConfig
from ifir_ros.runtime.lockstep import run_closed_loop
from plant_doubles import DecoupledPlant, ifir_spec, pid_spec

Q0 = np.array([0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.2])
TS = 0.005


def make_runtime(spec=None, **kw):
    rt = VelocityControllerRuntime(ControllerConfig(**kw))
    if spec is not None:
        rt.load(spec)
    return rt


def test_pid_tracks_velocity_step_and_holds_the_other_joints():
    rt = make_runtime(pid_spec(1.0, 8.0))
    plant = DecoupledPlant(Q0)
    log = run_closed_loop(plant, rt, lambda t: [1.0], 2.0)
    assert log.error is None and log.n == 2000 and log.n_ticks == 400
    assert abs(plant.dq[6] - 1.0) < 0.02
    # Joints 1-6 get no disturbance: the posture PD holds them exactly at the first pose.
    np.testing.assert_allclose(plant.q[:6], Q0[:6], atol=1e-12)
    # y per tick is the mean of the 5 latest 1 kHz samples of dq7 (DESIGN.md resampling).
    k = 200
    np.testing.assert_allclose(log.y[k, 0], log.dq[5 * k - 5:5 * k, 6].mean(), rtol=1e-12)


def test_ifir_equal_to_pi_matches_pid_trajectory():
    kp, ki = 1.0, 8.0
    logs = []
    for spec in (pid_spec(kp, ki), ifir_spec([kp, 0.0, 0.0], ki)):
        rt = make_runtime(spec)
        logs.append(run_closed_loop(DecoupledPlant(Q0), rt, lambda t: [0.5], 1.0))
    np.testing.assert_allclose(logs[0].u, logs[1].u, atol=1e-12)
    assert logs[1].u[-1, 0] > 0


def test_state_timeout_gives_damping_torque_then_resumes():
    rt = make_runtime(pid_spec(1.0, 8.0), state_timeout=0.01)
    np.testing.assert_array_equal(rt.tick(0.0), np.zeros(7))    # no state at all: zero torque
    assert rt.diagnostics()['state_timed_out']
    dq = np.array([0.1, -0.2, 0.3, 0.0, 0.3, -0.4, 0.7])
    rt.on_state(0.0, Q0, dq)
    tau = rt.tick(0.02)                                           # state 20 ms old > 10 ms
    np.testing.assert_allclose(tau, -rt.config.safe_damping * dq)
    rt.on_state(0.021, Q0, dq)
    tau = rt.tick(0.022)
    assert not rt.diagnostics()['state_timed_out']
    # Controlled joint 7 gets the freshly reset PID's output, on the resume ramp's reference that
    # starts at the measured velocity: zero error, no stale integral, no step.
    assert tau[6] == pytest.approx(0.0)
    rt.tick(0.05)                                                 # a second, separate outage
    assert rt.diagnostics()['counts']['state_timeouts'] == 2


def test_reference_timeout_returns_zero():
    rt = make_runtime(pid_spec(1.0), reference_timeout=0.1)
    rt.on_joint_reference(1.0, None, [0.4])
    np.testing.assert_array_equal(rt.reference(1.05), [0.4])
    np.testing.assert_array_equal(rt.reference(1.2), [0.0])
    assert rt.counts['reference_timeouts'] == 1


def test_joint_reference_reordering_unknown_names_and_refusal():
    rt = make_runtime(joints=('fr3_joint7', 'fr3_joint5'), mode='hold')
    rt.on_joint_reference(0.0, ['fr3_joint5', 'fr3_joint1', 'fr3_joint7'], [0.3, 9.0, -0.2])
    np.testing.assert_array_equal(rt.reference(0.0), [-0.2, 0.3])
    # Exactly at the limit is valid; a hair beyond it on one joint refuses the whole reference.
    lim = rt.config.reference_limit
    rt.on_joint_reference(0.0, ['fr3_joint7', 'fr3_joint5'], [lim[6], -lim[4]])
    np.testing.assert_array_equal(rt.reference(0.0), [lim[6], -lim[4]])
    with pytest.raises(InputError) as err:
        rt.on_joint_reference(0.0, ['fr3_joint7', 'fr3_joint5'], [0.1, -np.nextafter(lim[4], 9)])
    assert err.value.field == 'velocity' and 'fr3_joint5' in err.value.message
    np.testing.assert_array_equal(rt.reference(0.0), [lim[6], -lim[4]])
    with pytest.raises(InputError) as err:
        rt.on_joint_reference(0.0, ['fr3_joint8'], [0.1])
    assert err.value.field == 'name'
    with pytest.raises(InputError):
        rt.on_joint_reference(0.0, None, [0.1])                   # needs 2 values
    assert rt.counts['reference_refused'] == 3 and rt.counts['references'] == 2


def test_default_reference_limit_is_half_the_velocity_limit():
    cfg = ControllerConfig()
    np.testing.assert_allclose(cfg.reference_limit, 0.5 * kin.DQ_MAX)
    np.testing.assert_allclose(cfg.reference_accel_limit, kin.DDQ_MAX)
    assert cfg.reference_rate_limit and cfg.cartesian_accel_limit == 9.0


@pytest.mark.parametrize('bad', [1e308, -1e308, np.inf, -np.inf, np.nan, 3.0])
def test_a_reference_that_is_not_physical_is_refused_and_the_last_valid_one_holds(bad):
    rt = make_runtime(pid_spec(1.0), reference_timeout=0.1)
    rt.on_joint_reference(1.0, ['fr3_joint7'], [0.4])
    for k, t in enumerate((1.02, 1.04, 1.06)):
        with pytest.raises(InputError) as err:
            rt.on_joint_reference(t, ['fr3_joint7'], [bad])
        assert err.value.field == 'velocity'
        assert rt.counts['reference_refused'] == k + 1
        np.testing.assert_array_equal(rt.reference(t), [0.4])
    with pytest.raises(InputError):
        rt.on_joint_reference(1.08, None, [bad])                  # the array topic too
    assert rt.counts['reference_refused'] == 4 and rt.counts['references'] == 1
    # A refusal does not refresh the valid reference: it times out 0.1 s after it came.
    np.testing.assert_array_equal(rt.reference(1.09), [0.4])
    np.testing.assert_array_equal(rt.reference(1.11), [0.0])


@pytest.mark.parametrize('names, values', [
    (['fr3_joint7', 'fr3_joint7'], [0.5, 2.5]),
    (['fr3_joint7', 'fr3_joint7'], [0.5, 0.5]),
    (['fr3_joint1', 'fr3_joint7', 'fr3_joint1'], [0.1, 0.2, 0.3]),   # even a joint not controlled
], ids=['controlled_differ', 'controlled_same', 'uncontrolled'])
def test_repeated_joint_names_are_refused(names, values):
    rt = make_runtime(pid_spec(1.0))
    rt.on_joint_reference(0.0, ['fr3_joint7'], [0.2])
    with pytest.raises(InputError) as err:
        rt.on_joint_reference(0.01, names, values)
    assert err.value.field == 'name' and 'repeated' in err.value.message
    np.testing.assert_array_equal(rt.reference(0.01), [0.2])
    assert rt.counts['reference_refused'] == 1


def _run_at_rest(rt, refs, t0=0.0, dq=None):
    """Tick the runtime once per period on a fresh state at rest (or dq); refs[k] is given before
    tick k (None: nothing). Returns the reference the law saw at each tick, (n, nc)."""
    dq = np.zeros(7) if dq is None else dq
    seen = []
    for k, r in enumerate(refs):
        t = t0 + k * TS
        rt.on_state(t, Q0, dq)
        if r is not None:
            (rt.on_joint_reference(t, None, r) if rt.config.space == 'joint'
             else rt.on_twist_reference(t, r))
        rt.tick(t)
        seen.append(rt.last_r.copy())
    return np.array(seen)


@pytest.mark.parametrize('step, a', [(2.0, 7.0), (-1.3, 10.0), (2.63, 10.0)])
def test_rate_limit_turns_a_step_into_a_ramp_of_slope_a(step, a):
    rt = make_runtime(pid_spec(1.0, 8.0), reference_accel_limit=a)
    seen = _run_at_rest(rt, [[step]] * 80)[:, 0]
    k = np.arange(1, 81)
    # From the measured 0 at the first tick: r_k = sign(step) min(|step|, k a ts), the target
    # reached after ceil(|step| / (a ts)) ticks.
    np.testing.assert_allclose(seen, np.sign(step) * np.minimum(abs(step), k * a * TS), atol=1e-12)
    n = math.ceil(abs(step) / (a * TS) - 1e-9)
    assert seen[n - 1] == step and abs(seen[n - 2]) < abs(step)
    assert np.max(np.abs(np.diff(np.r_[0.0, seen]))) <= a * TS * (1 + 1e-12)
    assert rt.counts['reference_rate_limited'] == n - 1            # the last step is the rest


def test_without_the_rate_limit_the_law_sees_the_true_step():
    rt = make_runtime(pid_spec(1.0, 8.0), reference_rate_limit=False)
    seen = _run_at_rest(rt, [[2.0]] * 3)[:, 0]
    np.testing.assert_array_equal(seen, [2.0, 2.0, 2.0])
    assert rt.counts['reference_rate_limited'] == 0


def test_a_timed_out_reference_ramps_to_zero_at_the_limited_rate():
    rt = make_runtime(pid_spec(1.0, 8.0), reference_timeout=0.1)
    seen = _run_at_rest(rt, [[1.0]] * 30 + [None] * 60)[:, 0]    # the last reference at tick 29
    assert seen[29] == 1.0
    after = seen[np.arange(90) * TS - 29 * TS > 0.1]              # timed out from here on
    np.testing.assert_allclose(after[:20], np.maximum(0.0, 1.0 - np.arange(1, 21) * 10.0 * TS),
                               atol=1e-12)
    assert after[-1] == 0.0


def test_the_rate_limit_restarts_from_the_measured_velocity_after_hold_and_after_an_abort():
    rt = make_runtime(pid_spec(1.0, 8.0))
    _run_at_rest(rt, [[2.0]] * 60)                                # the limiter reached 2.0
    assert rt.last_r[0] == 2.0
    dq = np.r_[np.zeros(6), 0.3]
    rt.set_mode('hold')
    rt.set_mode('pid')
    seen = _run_at_rest(rt, [[2.0]] * 3, t0=60 * TS, dq=dq)[:, 0]     # no gap: no stall
    # A fresh law: from the measured 0.3, not from the 2.0 it saw before the hold.
    np.testing.assert_allclose(seen, 0.3 + np.arange(1, 4) * 10.0 * TS, atol=1e-12)
    # After an abort's recovery the resume ramp (0.1 s, slope 26 rad/s^2) starts at the measured
    # velocity and the acceleration limit, the tighter of the two, bounds it.
    rt = make_runtime(pid_spec(1.0, 8.0), resume_ramp=0.1)
    _run_at_rest(rt, [[2.6]] * 60)
    rt.set_robot_error('joint_velocity_violation')
    _run_at_rest(rt, [[2.6]] * 4, t0=60 * TS)
    rt.set_robot_error('')
    seen = _run_at_rest(rt, [[2.6]] * 60, t0=64 * TS, dq=dq)[:, 0]
    np.testing.assert_allclose(seen, np.minimum(2.6, 0.3 + np.arange(60) * 10.0 * TS), atol=1e-12)


def test_a_hot_swap_keeps_the_limited_reference():
    rt = make_runtime(pid_spec(1.0, 8.0))
    before = _run_at_rest(rt, [[2.0]] * 10)[:, 0]
    rt.swap(pid_spec(2.0, 4.0))
    after = _run_at_rest(rt, [[2.0]] * 3, t0=10 * TS)[:, 0]
    # Bumpless: the ramp goes on where it was (ticks 11..13 of one ramp of 0.05 per tick).
    np.testing.assert_allclose(np.r_[before, after], np.arange(1, 14) * 10.0 * TS, atol=1e-12)


def test_twist_beyond_cartesian_speed_max_is_refused_and_the_last_valid_one_holds():
    rt = make_runtime(space='cartesian', mode='hold', cartesian_speed_max=0.5)
    valid = 0.99 * np.array([0.3, 0.0, 0.4])
    rt.on_twist_reference(0.0, valid)
    np.testing.assert_array_equal(rt.reference(0.0), valid)
    with warnings.catch_warnings():
        warnings.simplefilter('error')                            # no overflow on the way
        for k, bad in enumerate(([3.0, 0.0, 4.0], [0.3, 0.0, 0.41], [1e308, 1e308, 0.0],
                                 [-1e308, 0.0, 0.0], [0.0, np.nan, 0.0])):
            with pytest.raises(InputError) as err:
                rt.on_twist_reference(0.01 * (k + 1), bad)
            assert err.value.field == 'twist'
            np.testing.assert_array_equal(rt.reference(0.01 * (k + 1)), valid)
    assert rt.counts['reference_refused'] == 5 and rt.counts['references'] == 1


def test_twist_rate_limit_ramps_the_vector_keeping_its_direction():
    a = 4.0
    rt = make_runtime(pid_spec(20.0, nc=3), space='cartesian', cartesian_accel_limit=a)
    target = np.array([0.27, 0.0, -0.36])                         # 0.45 m/s
    seen = _run_at_rest(rt, [target] * 30)
    k = np.arange(1, 31)[:, None]
    speed = np.linalg.norm(target)
    np.testing.assert_allclose(seen, np.minimum(1.0, k * a * TS / speed) * target, atol=1e-12)
    n = math.ceil(speed / (a * TS))                               # 23 ticks
    np.testing.assert_array_equal(seen[n - 1], target)
    assert np.linalg.norm(seen[n - 2]) < speed


def test_every_experiment_profile_is_inside_its_reference_limit_and_unlimited_in_rate():
    from ifir_ros.experiment import evaluation, setup_config
    from ifir_ros.params.schema import ROS_BUILTIN, load_parameter_file, node_section
    from ifir_ros.params.nodes import CONTROLLER_SCHEMA, controller_config
    configs = Path(__file__).resolve().parents[1] / 'config'
    paths = [p for p in sorted(configs.glob('*.yaml')) if p.name != 'ros_demo.yaml']
    assert len(paths) >= 8
    for path in paths:
        setup = setup_config.load_setup(path)
        cfg = controller_config(dict(setup.controller))
        # The paper's protocol: the evaluation feeds the true step (and the sines) unlimited.
        assert not cfg.reference_rate_limit, path
        for profile, w, duration, reference in evaluation.profile_tests(setup):
            r = reference(np.arange(int(round(duration / 1e-3)) + 2) * 1e-3)
            if cfg.space == 'joint':
                assert np.abs(r).max() <= cfg.reference_limit[cfg.joint_indices].min(), (path, profile)
            else:
                assert np.linalg.norm(r, axis=1).max() <= cfg.cartesian_speed_max, (path, profile)
    demo = CONTROLLER_SCHEMA.validate(node_section(load_parameter_file(configs / 'ros_demo.yaml'),
                                                   'controller'), allow_unknown=ROS_BUILTIN)
    assert controller_config(demo).reference_rate_limit    # the robot-facing default keeps it on


def test_cartesian_tick_is_jv_transpose_force_at_rest():
    kp = 20.0
    # The torque map at the first tick, so the reference unlimited (the limiter is tested below).
    rt = make_runtime(pid_spec(kp, nc=3), space='cartesian', reference_rate_limit=False)
    q = kin.HOME + np.array([0.1, 0.2, -0.1, 0.3, 0.2, -0.2, 0.1])
    rt.on_state(0.0, q, np.zeros(7))
    r = np.array([0.1, -0.05, 0.2])
    rt.on_twist_reference(0.0, r)
    tau = rt.tick(0.0)
    J = kin.jacobian(q)
    # At the captured pose, at rest, the orientation and null-space tasks give zero torque.
    np.testing.assert_allclose(tau, J[:3].T @ (kp * r), atol=1e-10)


def test_orientation_task_is_a_restoring_pd():
    q = kin.HOME.copy()
    R0 = kin.forward_kinematics(q)[:3, :3]
    c, s = np.cos(0.1), np.sin(0.1)
    Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    np.testing.assert_allclose(orientation_error(Rz @ R0, R0), [0, 0, 0.1], atol=1e-12)
    cfg = ControllerConfig(space='cartesian')
    J = kin.jacobian(q)
    dq = np.linspace(-0.5, 0.5, 7)
    tau = pose_task_torque(J, R0, dq, q, R0, q, cfg.task_gains)
    # Pure damping at the target pose: it only removes power.
    assert dq @ tau < 0


def test_same_kind_swap_is_bumpless():
    rt = make_runtime(pid_spec(1.0, 8.0))
    plant = DecoupledPlant(Q0)
    run_closed_loop(plant, rt, lambda t: [0.8], 0.5)
    e_prev, u_prev = rt.last_e.copy(), rt.last_u.copy()
    rt.swap(pid_spec(3.0, 2.0))
    rt.on_state(plant.t, plant.q, plant.dq)
    rt.tick(plant.t)
    increment = 3.0 * (rt.last_e - e_prev) + TS * 2.0 * rt.last_e
    np.testing.assert_allclose(rt.last_u - u_prev, increment, atol=1e-12)
    assert rt.counts['swaps'] == 1


def test_kind_change_swap_is_bumpless():
    rt = make_runtime(pid_spec(1.0, 8.0))
    plant = DecoupledPlant(Q0)
    run_closed_loop(plant, rt, lambda t: [0.8], 0.5)
    e_prev, u_prev = rt.last_e.copy(), rt.last_u.copy()
    rt.swap(ifir_spec([2.0, 0.0, 0.0, 0.0], 5.0))
    assert rt.mode == 'ifir'
    rt.on_state(plant.t, plant.q, plant.dq)
    rt.tick(plant.t)
    increment = 2.0 * (rt.last_e - e_prev) + TS * 5.0 * rt.last_e
    np.testing.assert_allclose(rt.last_u - u_prev, increment, atol=1e-12)


def test_uncertified_ifir_refused_unless_allowed():
    bad = ifir_spec([-1.0, 0.2], 1.0)
    rt = make_runtime()
    with pytest.raises(NotPassiveError):
        rt.load(bad)
    assert rt.controller is None and rt.counts['rejected_loads'] == 1
    with pytest.raises(NotPassiveError):
        rt.load(pid_spec(-1.0, 1.0))
    make_runtime(bad, allow_non_passive=True)                     # accepted when allowed
    make_runtime(ifir_spec([1.0, 0.5, 0.2], 1.0))                 # H0 dominates: certified


def test_wrong_ts_and_nc_refused_with_field():
    rt = make_runtime()
    with pytest.raises(InputError) as err:
        rt.load(pid_spec(1.0, ts=0.001))
    assert err.value.field == 'ts'
    with pytest.raises(InputError) as err:
        rt.load(pid_spec(1.0, nc=3))
    assert err.value.field == 'nc'


def test_energy_monitor_falls_back_to_hold():
    # u = -e supplies energy to the loop every tick: -E grows until the bound trips.
    rt = make_runtime(ifir_spec([-1.0], 0.0), allow_non_passive=True, energy_bound=1e-3)
    plant = DecoupledPlant(Q0)
    run_closed_loop(plant, rt, lambda t: [0.5], 0.5)
    d = rt.diagnostics()
    assert d['mode'] == 'hold' and any(f.startswith('energy_bound') for f in d['faults'])
    assert -d['energy'] > 1e-3


def test_passive_controller_energy_bounded_below():
    rt = make_runtime(pid_spec(1.0, 8.0))
    run_closed_loop(DecoupledPlant(Q0), rt, lambda t: [np.sin(3 * t)], 2.0)
    assert rt.energy >= 0.0 and rt.mode == 'pid'


def test_hold_mode_posture_on_all_joints():
    rt = make_runtime(pid_spec(1.0, 8.0))
    rt.on_state(0.0, Q0, np.zeros(7))
    rt.set_mode('hold')
    q = Q0 + 0.01
    dq = np.full(7, 0.1)
    rt.on_state(0.001, q, dq)
    tau = rt.tick(0.002)
    cfg = rt.config
    np.testing.assert_allclose(tau, cfg.posture_kp * (Q0 - q) - cfg.posture_kd * dq)


def test_torque_never_exceeds_limits():
    rng = np.random.default_rng(1)
    rt = make_runtime(pid_spec(500.0, 1000.0, 2.0), allow_non_passive=True)
    for k in range(200):
        rt.on_state(k * 0.005, Q0 + rng.normal(0, 0.5, 7), rng.normal(0, 20.0, 7))
        rt.on_joint_reference(k * 0.005, None, rng.uniform(-1.0, 1.0, 1) * rt.config.reference_limit[6])
        tau = rt.tick(k * 0.005)
        assert np.all(np.abs(tau) <= kin.TAU_MAX)
    assert rt.counts['saturated'] > 0


def test_diagnostics_rate_jitter_latency():
    rt = make_runtime(pid_spec(1.0))
    rng = np.random.default_rng(0)
    t = np.cumsum(np.full(300, TS) + rng.normal(0, 1e-4, 300))
    for tk in t:
        rt.on_state(tk - 2e-4, Q0, np.zeros(7))
        rt.tick(tk)
    d = rt.diagnostics()
    periods = np.diff(t)
    assert d['rate_hz'] == pytest.approx(1.0 / periods.mean())
    assert d['jitter_p99'] == pytest.approx(np.percentile(np.abs(periods - TS), 99))
    assert d['latency_mean'] == pytest.approx(2e-4)
    assert d['counts']['ticks'] == 300


@pytest.mark.parametrize('field,kw', [('space', {'space': 'task'}), ('mode', {'mode': 'mpc'}),
                                      ('joints', {'joints': ('fr3_joint9',)}),
                                      ('rate_hz', {'rate_hz': 0}),
                                      ('posture_kp', {'posture_kp': [1, 2]}),
                                      ('reference_limit', {'reference_limit': 5.3}),
                                      ('reference_limit', {'reference_limit': 0.0}),
                                      ('reference_accel_limit', {'reference_accel_limit': -1.0}),
                                      ('reference_rate_limit', {'reference_rate_limit': 'yes'}),
                                      ('cartesian_accel_limit', {'cartesian_accel_limit': 0.0})],
                         ids=['space', 'mode', 'joints', 'rate', 'gains', 'ref_limit_above_dq_max',
                              'ref_limit_zero', 'accel_limit', 'rate_limit_bool', 'cart_accel'])
def test_config_errors_name_the_field(field, kw):
    with pytest.raises(InputError) as err:
        ControllerConfig(**kw)
    assert err.value.field == field


def test_robot_abort_holds_the_law_at_rest_and_recovery_ramps_the_reference():
    rt = make_runtime(pid_spec(1.0, 8.0))
    t = 0.0
    for _ in range(20):
        t += TS
        rt.on_state(t, Q0, np.zeros(7))
        rt.on_joint_reference(t, None, [0.5])
        rt.tick(t)
    assert rt.tick(t + TS)[6] != 0.0
    rt.set_robot_error('communication_constraints_violation')
    braked = []
    for _ in range(200):   # 1 s braked with e = 0.5 - 0: nothing may be integrated
        t += TS
        rt.on_state(t, Q0, np.zeros(7))
        rt.on_joint_reference(t, None, [0.5])
        braked.append(rt.tick(t))
    np.testing.assert_array_equal(braked, np.zeros((200, 7)))
    assert rt.counts['robot_aborts'] == 1 and rt.diagnostics()['robot_error']
    rt.set_robot_error('')
    first = []
    for _ in range(2):
        t += TS
        rt.on_state(t, Q0, np.zeros(7))
        rt.on_joint_reference(t, None, [0.5])
        first.append(rt.tick(t)[6])
    # A fresh PID on the ramp from the measured 0: zero, then one ramp step of error.
    a = TS / rt.config.resume_ramp
    assert first[0] == pytest.approx(0.0)
    assert first[1] == pytest.approx(1.0 * 0.5 * a + TS * 8.0 * 0.5 * a + 0.0)


def test_a_late_tick_is_a_stall_it_gives_the_safe_torque_and_restarts_the_law():
    rt = make_runtime(pid_spec(1.0, 8.0), stall_timeout=0.05)
    dq = np.r_[np.zeros(6), 0.3]
    rt.on_state(0.0, Q0, dq)
    rt.on_joint_reference(0.0, None, [0.5])
    rt.tick(0.0)
    rt.on_state(0.1, Q0, dq)    # the loop was silent for 100 ms; the state itself is fresh
    rt.on_joint_reference(0.1, None, [0.5])
    np.testing.assert_allclose(rt.tick(0.1), -rt.config.safe_damping * dq)
    assert rt.counts['stalls'] == 1
    rt.on_state(0.105, Q0, dq)
    rt.on_joint_reference(0.105, None, [0.5])
    assert rt.tick(0.105)[6] == pytest.approx(0.0)   # restarted: ramp from the measured velocity
