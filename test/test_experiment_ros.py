"""``ifir_experiment --ros``: the evaluation through the ROS graph (bridge + controller processes in
lockstep) gives the embedded runner's numbers, for tracking runs and for an abort."""
import json

import numpy as np
import pytest
import yaml

pytest.importorskip('rclpy')

from ifir_ros.core.controllers.spec import ControllerSpec  # noqa: E402
from ifir_ros.experiment.config import find_experiment  # noqa: E402
from ifir_ros.experiment import ros_session  # noqa: E402
from ifir_ros.experiment.ros_params import graph_sections  # noqa: E402
from ifir_ros.experiment.ros_runner import evaluate_ros, run_experiment_ros  # noqa: E402
from ifir_ros.experiment.ros_session import abort_tick  # noqa: E402
from ifir_ros.experiment.evaluation import evaluate, profile_tests  # noqa: E402
from ifir_ros.experiment.run import run_experiment  # noqa: E402
from ifir_ros.experiment.setup_config import load_setup  # noqa: E402
from ifir_ros.experiment_cli import main  # noqa: E402


def shortened_nominal(tmp_path):
    """joint_nominal with 10 s of probing, order 20, one 1 s step and no measurement noise."""
    with open(find_experiment('joint_nominal')) as f:
        doc = yaml.safe_load(f)
    doc['probe']['ros__parameters']['duration'] = 10.0
    doc['trainer']['ros__parameters']['order'] = 20
    doc['bridge']['ros__parameters']['dq_noise_std'] = 0.0
    doc['experiment']['ros__parameters'].update(
        profiles=['step'], step={'amplitude': 1.0, 't0': 0.2, 'duration': 1.0})
    path = tmp_path / 'joint_nominal.yaml'
    path.write_text(yaml.safe_dump(doc))
    return path


def shortened_noisy(tmp_path):
    """joint_nominal shortened as above but with its measurement noise (dq_noise_std 0.0005) and a
    0.5 s step plus one 30 rad/s sine: four graph runs, so later ones start ahead (look-ahead), and
    a reference that is not zero at the first ticks (a wrong tick-P reference shows)."""
    path = shortened_nominal(tmp_path)
    doc = yaml.safe_load(path.read_text())
    doc['bridge']['ros__parameters']['dq_noise_std'] = 0.0005
    doc['experiment']['ros__parameters'].update(
        profiles=['step', 'bode'], step={'amplitude': 1.0, 't0': 0.2, 'duration': 0.5},
        bode={'frequencies': [30.0], 'amplitude': 1.0, 'periods': 1, 'settle': 0.2})
    path.write_text(yaml.safe_dump(doc))
    return path


@pytest.fixture(scope='module')
def noisy(tmp_path_factory):
    """(setup, training cache, embedded outcome) of the noisy shortened experiment."""
    tmp = tmp_path_factory.mktemp('noisy')
    setup = load_setup(str(shortened_noisy(tmp)))
    cache = {}
    return setup, cache, run_experiment(setup, str(tmp / 'embedded'), say=lambda line: None, cache=cache)


def assert_same_runs(ros_runs, embedded_runs):
    assert [(r.controller, r.profile, r.w) for r in ros_runs] == \
        [(r.controller, r.profile, r.w) for r in embedded_runs]
    for r, e in zip(ros_runs, embedded_runs):
        where = f'{e.controller} {e.profile} w={e.w}'
        assert e.error is None and r.error is None, where
        assert r.y.shape == e.y.shape, where
        np.testing.assert_allclose(r.y, e.y, rtol=0, atol=1e-12, err_msg=where)
        np.testing.assert_array_equal(r.r, e.r, err_msg=where)
        np.testing.assert_array_equal(r.extra['tau_cmd'], e.extra['tau_cmd'], err_msg=where)


def test_noisy_ros_evaluation_is_the_embedded_run_in_every_run(noisy, tmp_path):
    setup, cache, embedded = noisy
    assert len(embedded.runs) == 4 and np.std(np.diff(embedded.runs[0].y[:150, 0])) > 1e-4  # noisy
    ros = run_experiment_ros(setup, str(tmp_path), say=lambda line: None, cache=cache)
    assert_same_runs(ros.runs, embedded.runs)


def test_a_late_copy_of_a_reference_changes_nothing(noisy, tmp_path, monkeypatch):
    # After each boundary's reference the previous boundary's goes out again (as a re-sent copy
    # that arrives late would): it must neither open the next tick's gate nor stand in its place.
    # Before the fix the copy of boundary 0 (stamp 0 = "unstamped") did both, from tick 1 on.
    setup, cache, embedded = noisy
    publish = ros_session.LockstepSession._publish_reference

    def with_late_copy(session, stamp, r):
        publish(session, stamp, r)
        previous = getattr(session, 'previous_reference', None)
        if previous is not None:
            publish(session, *previous)
        session.previous_reference = (stamp, r)
    monkeypatch.setattr(ros_session.LockstepSession, '_publish_reference', with_late_copy)
    specs = cache[next(iter(cache))][1]
    bode = profile_tests(setup)[1]
    runs = [evaluate_ros(setup, name, specs[name], bode, str(tmp_path)) for name in ('pid', 'ifir')]
    assert_same_runs(runs, embedded.runs[2:])


def results(path, out, *flags):
    assert main([str(path), '--out', str(out), '--quiet', *flags]) == 0
    return json.loads((out / 'results.json').read_text())


@pytest.fixture(scope='module')
def nominal(tmp_path_factory):
    """(the shortened experiment's file, its embedded results.json): the reference both attempts
    below compare with (the embedded run is deterministic; the graph's is what may vary)."""
    tmp = tmp_path_factory.mktemp('nominal')
    path = shortened_nominal(tmp)
    return path, results(path, tmp / 'embedded')


@pytest.mark.parametrize('attempt', [0, 1], ids=['first', 'again'])
def test_ros_evaluation_gives_the_embedded_numbers(nominal, tmp_path, attempt):
    path, embedded = nominal
    ros = results(path, tmp_path / 'ros', '--ros')
    (row_e,), (row_r,) = embedded['rows'], ros['rows']
    assert row_r['stable'] == row_e['stable'] == {'pid': True, 'ifir': True, 'ifir_unconstrained': None}
    for c in ('pid', 'ifir'):
        assert 0 < row_e['nrmse'][c] < 1.0   # a real tracking run, not an empty or aborted one
        assert row_r['nrmse'][c] == pytest.approx(row_e['nrmse'][c], abs=1e-9, rel=0)
    assert row_r['improvement_pct'] == pytest.approx(row_e['improvement_pct'], abs=1e-6)
    assert (tmp_path / 'ros' / 'report.md').exists() and (tmp_path / 'ros' / 'time_step.png').exists()


def test_an_abort_through_the_graph_is_the_embedded_abort(tmp_path):
    # H = [kp, -2 kp]: a non-passive iFIR whose loop diverges into the joint velocity limit.
    setup = load_setup(str(shortened_nominal(tmp_path)))
    spec = ControllerSpec(kind='ifir', ts=0.005, nc=1, order=2, H=np.array([[[5.0]], [[-10.0]]]),
                          Gamma=np.array([[10.0]]), passivity={})
    test = profile_tests(setup)[0]
    ref = evaluate(setup, 'ifir_unconstrained', spec, test)
    assert ref.error == 'joint_velocity_violation' and 0 < len(ref.y) < 1000
    run = evaluate_ros(setup, 'ifir_unconstrained', spec, test, str(tmp_path))
    assert run.error == ref.error and run.nrmse is None
    # Cut at the same tick, with the same samples up to the abort.
    assert len(run.y) == len(ref.y)
    np.testing.assert_array_equal(run.y, ref.y)
    np.testing.assert_array_equal(run.t, ref.t)
    np.testing.assert_array_equal(run.r, ref.r)
    np.testing.assert_array_equal(run.extra['tau_cmd'], ref.extra['tau_cmd'])


def test_graph_sections_follow_the_evaluated_controller(tmp_path):
    setup = load_setup(str(shortened_nominal(tmp_path)))
    pid = ControllerSpec(kind='pid', ts=0.001, nc=1, kp=np.ones((1, 1)), ki=np.ones((1, 1)),
                         kd=np.zeros((1, 1)))
    s = graph_sections(setup, 'pid', pid, '/x/pid.yaml')
    assert s['bridge']['time_mode'] == 'lockstep' and s['bridge']['lockstep_period_ticks'] == 1
    assert s['bridge']['payload'] == setup.exp['eval.payload'] and s['bridge']['seed'] == setup.exp['seed']
    assert s['bridge']['dq_noise_std'] == 0.0
    c = s['controller']
    assert (c['mode'], c['rate_hz'], c['controller_file']) == ('pid', 1000.0, '/x/pid.yaml')
    assert c['reference_lockstep'] is True and c['allow_non_passive'] is False
    ifir = ControllerSpec(kind='ifir', ts=0.005, nc=1, order=1, H=np.ones((1, 1, 1)), Gamma=np.ones((1, 1)))
    s = graph_sections(setup, 'ifir_unconstrained', ifir, 'u.yaml')
    assert s['bridge']['lockstep_period_ticks'] == 5 and s['controller']['rate_hz'] == 200.0
    assert s['controller']['allow_non_passive'] is True


def test_abort_tick_is_the_tick_before_the_first_braked_state():
    effort = np.zeros((12, 7))
    received = np.ones(12, bool)
    effort[3:9] = 0.5          # tick 0..2: nothing commanded yet; 3..8 moving; 9..: braked
    assert abort_tick(effort, received, last=11) == 8
    received[9] = False        # the first braked state not recorded: the next one still tells
    assert abort_tick(effort, received, last=11) == 8
    effort[9:] = 0.5           # no braked state: the abort was at the end of the recording
    assert abort_tick(effort, received, last=11) == 11
