"""Faults: each ends in a safe torque and a diagnostic, never a crash loop.

In-process cases drive the runtime objects against the real simulator; the process cases
(bridge paused, controller killed -9 and restarted, probe and trainer killed -9 mid-work) run real
rclpy processes in a private ROS domain (helpers of ros_support, through the ``ros`` fixture,
so the in-process cases run without ROS).
"""
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml

from ifir_ros.core.errors import NotPassiveError
from ifir_ros.core.controllers.spec import ControllerSpec
from ifir_ros.formats.controller_file import load_controller, save_controller
from ifir_ros.formats.probe_file import load_probe_data
from ifir_ros.core.robot.kinematics import DQ_MAX
from ifir_ros.runtime.bridge import COMM_LOSS, BridgeCore
from ifir_ros.runtime.controller import VelocityControllerRuntime
from ifir_ros.runtime.controller_config import ControllerConfig
from ifir_ros.runtime.lockstep import run_closed_loop
from ifir_ros.params.nodes import CONTROLLER_SCHEMA
from sim_bridge import Fr3Sim

RATE_LIMIT = 1.0  # [Nm] per 1 ms tick, libfranka's torque rate limit


def _ifir(kp, ki=0.0, extra=(), certified=True):
    H = np.array([[[kp]]] + [[[h]] for h in extra])
    return ControllerSpec(kind='ifir', ts=0.005, nc=1, order=len(H), H=H, Gamma=np.array([[ki]]),
                          passivity={'certified': certified})


def _runtime(spec, **kw):
    rt = VelocityControllerRuntime(ControllerConfig(**kw))
    rt.load(spec)
    return rt


class _Tap:
    """Fr3Sim wrapper that records the torque each step is given (None: hold)."""

    def __init__(self, sim):
        self.sim, self.given = sim, []

    def __getattr__(self, name):
        return getattr(self.sim, name)

    def step(self, tau):
        self.given.append(None if tau is None else np.array(tau))
        return self.sim.step(tau)


# -- commands stop: hold up to the timeout, then communication loss and brake ---------------------------
def test_lost_commands_are_held_20_ms_then_abort_and_brake():
    tap = _Tap(Fr3Sim(payload='none', pose='joint_space'))
    core = BridgeCore(tap, 'realtime', command_timeout=0.020)
    cmd = np.r_[np.zeros(6), 0.8]
    core.on_command(cmd)
    for _ in range(20):
        core.tick()
        assert core.error is None
    assert all(np.array_equal(g, cmd) for g in tap.given)  # the last command held for 20 ticks
    moving = core.state.dq[6]
    assert moving > 0.01
    core.tick()
    assert core.error == COMM_LOSS and tap.sim.error == COMM_LOSS
    q_braked = core.state.q.copy()
    for _ in range(50):
        s = core.tick()
    np.testing.assert_allclose(s.q, q_braked, atol=1e-9)  # brakes: the arm does not move
    np.testing.assert_array_equal(tap.given[-1], np.zeros(7))
    core.recover()
    assert core.error is None
    core.on_command(cmd)
    for _ in range(10):
        s = core.tick()
    assert core.error is None and s.dq[6] > 0.0


# -- a limit is hit by a non-passive controller: abort, brake, recovery --------------------------------
def test_non_passive_controller_hits_the_velocity_limit_aborts_brakes_and_recovers():
    sim = Fr3Sim(payload='none', pose='joint_space')
    # H_0 < 0 is positive velocity feedback: anti-passive, it speeds the joint up until the limit.
    bad = _runtime(_ifir(-2.0), allow_non_passive=True, energy_bound=1e9)
    log = run_closed_loop(sim, bad, lambda t: np.array([0.5]), 10.0)
    assert log.error == 'joint_velocity_violation', log.error
    assert np.max(np.abs(log.dq[:log.n, 6])) > 0.9 * DQ_MAX[6]
    q_braked = sim.step(np.zeros(7)).q.copy()
    for _ in range(20):
        s = sim.step(np.full(7, 5.0))  # commands are refused while braked
    np.testing.assert_allclose(s.q, q_braked, atol=1e-9)
    assert sim.error == 'joint_velocity_violation'
    sim.recover()
    assert sim.error is None
    good = _runtime(_ifir(0.5, 5.0))
    log = run_closed_loop(sim, good, lambda t: np.array([0.5]), 1.5)
    assert log.error is None
    assert abs(np.mean(log.dq[log.n - 200:log.n, 6]) - 0.5) < 0.05  # operation restored


# -- a retrain gives an uncertified controller: the running one stays -----------------------------------
def test_uncertified_retrain_is_refused_and_the_running_controller_is_untouched():
    a, b = _runtime(_ifir(0.5, 5.0)), _runtime(_ifir(0.5, 5.0))
    rng = np.random.default_rng(0)
    for k in range(200):
        t = k * 0.005
        dq = np.r_[np.zeros(6), 0.3 * np.sin(0.1 * k)] + 1e-3 * rng.normal(size=7)
        taus = []
        for rt in (a, b):
            rt.on_state(t, np.zeros(7), dq)
            rt.on_joint_reference(t, ['fr3_joint7'], [0.4])
            taus.append(rt.tick(t))
        if k == 100:  # the trainer's new controller: H_0 < 0, forged as certified
            with pytest.raises(NotPassiveError):
                b.swap(_ifir(-1.0, 5.0, certified=True))
        np.testing.assert_array_equal(taus[0], taus[1])
    assert b.spec.H[0, 0, 0] == 0.5 and b.counts['rejected_loads'] == 1 and b.counts['swaps'] == 0


# -- a hot swap during fast motion keeps the torque rate within the limit -------------------------------
def _swap_run(bumpless):
    sim = Fr3Sim(payload='none', pose='joint_space')
    # Faster than the default reference_limit allows, on purpose, and the sine unlimited.
    rt = _runtime(_ifir(0.3, 10.0), reference_limit=DQ_MAX, reference_rate_limit=False)
    new = _ifir(0.6, 1.0, extra=(0.2,))
    # Fast: above 80 % of the velocity limit at the swap (t = 0.75 s).
    ref = lambda t: np.array([0.7 * DQ_MAX[6] * np.sin(2 * np.pi * t)])  # noqa: E731
    first = run_closed_loop(sim, rt, ref, 0.75)
    if bumpless:
        rt.swap(new)
    else:
        rt.load(new)  # a fresh controller: its integral starts from zero
    second = run_closed_loop(sim, rt, ref, 0.5)
    tau = np.r_[first.tau_cmd[:first.n, 6], second.tau_cmd[:second.n, 6]]
    return tau, first, second


def test_hot_swap_in_fast_motion_keeps_the_torque_rate_within_the_limit():
    tau, first, second = _swap_run(bumpless=True)
    assert first.error is None and second.error is None
    assert abs(first.dq[first.n - 1, 6]) > 0.8 * DQ_MAX[6]
    rate = np.abs(np.diff(tau))  # per 1 ms tick, command as the bridge holds it
    assert rate.max() <= RATE_LIMIT, rate.max()
    jump_at_swap = abs(tau[first.n] - tau[first.n - 1])
    # The same swap done as a fresh load is a step the limit check must catch.
    tau_cold, _, _ = _swap_run(bumpless=False)
    cold_jump = abs(tau_cold[first.n] - tau_cold[first.n - 1])
    assert cold_jump > RATE_LIMIT > 3 * jump_at_swap, (cold_jump, jump_at_swap)


# -- the runtime passivity monitor ----------------------------------------------------------------------
def test_energy_monitor_trips_at_the_closed_form_tick_and_says_so():
    k, bound, ts = 2.0, 0.1, 0.005
    rt = _runtime(_ifir(-k), allow_non_passive=True, energy_bound=bound, reference_rate_limit=False)
    # e = r - y = 1 at rest (the step unlimited), u = -k: each tick adds u e ts = -k ts to the energy.
    trip = int(np.floor(bound / (k * ts))) + 1
    for n in range(1, trip + 5):
        t = n * ts
        rt.on_state(t, np.zeros(7), np.zeros(7))
        rt.on_joint_reference(t, None, [1.0])
        tau = rt.tick(t)
        assert rt.mode == ('ifir' if n < trip else 'hold'), n
    assert np.isclose(rt.energy, -trip * k * ts)
    d = rt.diagnostics()
    assert d['mode'] == 'hold' and d['faults'][-1].startswith('energy_bound')
    np.testing.assert_array_equal(tau, np.zeros(7))  # hold at the held pose, at rest


# -- processes ------------------------------------------------------------------------------------------
@pytest.fixture
def ros():
    """The ROS test helpers (the test is skipped where rclpy is missing)."""
    return pytest.importorskip('ros_support')


def _joint_ref_pub(graph):
    from sensor_msgs.msg import JointState
    from ifir_ros.nodes.common import REFERENCE_QOS
    pub = graph.node.create_publisher(JointState, 'reference/joint_velocity', REFERENCE_QOS)
    return lambda v: pub.publish(JointState(name=['fr3_joint7'], velocity=[v]))


def _spin_publishing(graph, send, v, seconds, until=None):
    """Publish the joint-7 reference v at 20 Hz for ``seconds`` (or until ``until()`` holds);
    returns whether ``until`` held (True when there is none)."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        send(v)
        graph.spin_for(0.05)
        if until is not None and until():
            return True
    return until is None


def _tracking(rec, v, tol=0.1):
    """The last joint-7 velocity the test saw is within tol of v."""
    return lambda: bool(rec.states) and abs(rec.states[rec.last_tick()][1][6] - v) < tol


@pytest.mark.realtime
def test_bridge_paused_then_controller_killed_and_restarted(tmp_path, ros):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from std_msgs.msg import String
    from std_srvs.srv import Trigger
    from ifir_ros.nodes.common import DIAGNOSTICS_QOS, LATCHED_QOS
    save_controller(tmp_path / 'pi.yaml', _ifir(0.5, 5.0))
    # command_timeout 1 s (not libfranka's 20 ms): what is tested is the pause and the kill. On a
    # loaded 2-core machine a controller process can be descheduled for more than 20 ms after the
    # bridge resumes, and the bridge, resumed after its 0.4 s pause, can go 0.3 s without taking a
    # command (DDS catching up). The 20-tick abort itself is tested in-process,
    # deterministically; the kill below still ends in the abort.
    params = ros.write_params(tmp_path / 'p.yaml', {
        'bridge': {'time_mode': 'realtime', 'pose': 'joint_space', 'payload': 'none',
                   'command_timeout': 1.0},
        'controller': {'controller_file': str(tmp_path / 'pi.yaml'), 'diagnostics_period': 0.1}})
    graph = ros.Graph(tmp_path, params)
    diags, errors = [], []
    try:
        rec = ros.Recorder(graph)
        graph.node.create_subscription(DiagnosticArray, 'diagnostics',
                                       lambda m: diags.extend(s for s in m.status
                                                              if s.name == 'controller'),
                                       DIAGNOSTICS_QOS)
        graph.node.create_subscription(String, 'franka/error', lambda m: errors.append(m.data),
                                       LATCHED_QOS)
        send = _joint_ref_pub(graph)
        bridge = graph.start('bridge')
        graph.start('controller')
        # The test's own state subscription may match the bridge after the commands flow (a loaded
        # machine's discovery): wait for both, or the pause below has no state to be judged on.
        assert graph.spin_until(lambda: len(rec.commands) > 50 and len(rec.states) > 50, 40)
        _spin_publishing(graph, send, 0.4, 1.0)
        # 1. bridge paused: the controller's timer keeps the rate and commands the safe torque.
        bridge.send_signal(signal.SIGSTOP)
        t_stop = ros.wait_stopped(bridge)

        def settled():
            # Without new states the controller repeats one torque: the damping of its last state.
            # A controller that lagged still takes the states queued before the pause first.
            during = rec.commands_sent(after=t_stop)
            return (len(during) >= 10 and all(np.array_equal(c, during[-1]) for c in during[-10:])
                    and any(s.level == DiagnosticStatus.ERROR for s in diags))
        # The pause may outlast the bridge's 1 s command timeout: a bridge that wakes that late takes
        # the pause for its own (a host pause), skips the ticks and does not abort. 2.5 s, because
        # with both cores busy and CPU stolen the controller once took more than 0.8 s to settle.
        ok = _spin_publishing(graph, send, 0.4, 2.5, until=settled)
        bridge.send_signal(signal.SIGCONT)
        assert ok
        safe = rec.commands_sent(after=t_stop)[-1]
        kd = np.array(CONTROLLER_SCHEMA.get('posture_kd').default)
        assert rec.wait_for_states(until=t_stop)
        assert ros.damps_a_recent_state(rec, safe, kd, until=t_stop)
        n_diag = len(diags)
        # Tracking again, however long a loaded machine takes to simulate the PI's ~1.3 s settling.
        assert _spin_publishing(graph, send, 0.4, 8.0, until=_tracking(rec, 0.4))
        assert graph.spin_until(lambda: len(diags) > n_diag and diags[-1].level == DiagnosticStatus.OK, 5)
        assert errors[-1] == ''  # resumed cleanly: no abort
        # 2. controller killed: the bridge holds, then aborts with communication loss and brakes.
        graph.kill('controller')
        assert graph.spin_until(lambda: errors and errors[-1] == COMM_LOSS, 10)
        t_braked = time.time() + 0.3
        assert rec.wait_for_states(until=t_braked)
        assert abs(rec.states[rec.last_tick()][1][6]) < 1e-9  # braked
        # 3. restarted: commands flow again; ~/recover restores operation.
        n1 = len(rec.commands)
        graph.start('controller')
        assert graph.spin_until(lambda: len(rec.commands) > n1 + 50, 40)
        client = graph.node.create_client(Trigger, 'bridge/recover')
        assert client.wait_for_service(timeout_sec=5)
        future = client.call_async(Trigger.Request())
        assert graph.spin_until(future.done, 5) and future.result().success
        assert _spin_publishing(graph, send, 0.4, 8.0, until=_tracking(rec, 0.4))
        assert errors[-1] == ''
    finally:
        graph.close()


@pytest.mark.realtime
def test_probe_killed_mid_record_leaves_readable_bag_and_npz(tmp_path, ros):
    from ifir_ros.formats.probe_bag import read_probe_bag
    out = tmp_path / 'probe_out'
    params = ros.write_params(tmp_path / 'p.yaml', {
        # What is tested is the kill: a longer command timeout than libfranka's 20 ms and SCHED_FIFO
        # (where granted) keep a loaded machine from aborting the robot first, which would stop
        # the probe recording.
        'bridge': {'time_mode': 'realtime', 'pose': 'joint_space', 'payload': 'none',
                   'command_timeout': 0.5, 'realtime_priority': 20},
        'probe': {'duration': 20.0, 'out_dir': str(out), 'realtime_priority': 20}})
    graph = ros.Graph(tmp_path, params)
    try:
        rec = ros.Recorder(graph)
        graph.start('bridge')
        # The probe cannot record before it is started (this test's own subscriber may see its
        # first command late on a loaded machine, so that is no bound).
        t_first = time.monotonic()
        graph.start('probe')
        assert graph.spin_until(lambda: len(rec.commands) > 0, 40)
        # The probe's own count: it logs every 10 % (2 s of samples); kill right after the second.
        assert graph.spin_until(lambda: '(4.0 s recorded)' in graph.log('probe'), 30)
        graph.kill('probe')
        t_kill = time.monotonic()
    finally:
        graph.close()
    had = 4000  # samples the probe had recorded when killed (at least)
    # The probe's writer process outlives the kill and writes what it was handed (it may run
    # behind the probe on a loaded machine); at every instant the bag is readable.
    def written():
        return read_probe_bag(out).n if (out / 'metadata.yaml').exists() else 0

    end = time.monotonic() + 30
    while written() < had - 1000 and time.monotonic() < end:
        time.sleep(0.2)
    bag = read_probe_bag(out)
    npz = load_probe_data(out / 'probe.npz')
    # Lost <= 1 s; and no more than the realtime bridge (paced to the wall clock, never faster) can
    # have produced between the probe's start and the kill.
    assert had - 1000 <= bag.n <= (t_kill - t_first) * 1000 + 1000, (bag.n, t_kill - t_first)
    assert npz.n >= had - 1000 and npz.ts == bag.ts == 0.001
    np.testing.assert_array_equal(npz.u[:min(npz.n, bag.n)], bag.u[:min(npz.n, bag.n)])


def test_trainer_killed_mid_solve_leaves_the_previous_controller_intact(tmp_path):
    from test_training import plant_data
    from ifir_ros.formats.probe_file import save_probe_data
    data = tmp_path / 'probe.npz'
    save_probe_data(data, plant_data(seconds=60.0))
    cfg = tmp_path / 'exp.yaml'
    cfg.write_text(yaml.safe_dump({'trainer': {'ros__parameters': {
        'order': 400, 'baselines': ['pid', 'ifir_unconstrained']}}}))
    out = tmp_path / 'out'
    out.mkdir()
    save_controller(out / 'ifir.yaml', _ifir(0.5, 5.0))
    before = (out / 'ifir.yaml').read_bytes()
    proc = subprocess.Popen([sys.executable, '-u', '-m', 'ifir_ros.train_cli', '--data', str(data),
                             '--config', str(cfg), '--out', str(out)], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        # Killed on the passive solve's announcement: training runs, nothing is written yet.
        for line in proc.stdout:
            if 'solving' in line:
                break
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
        rest = proc.stdout.read()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL
    assert 'ifir: cost' not in rest  # killed inside the first (passive) solve, not after it
    assert (out / 'ifir.yaml').read_bytes() == before
    for path in out.glob('*.yaml'):
        load_controller(path)  # whatever is there is whole (atomic writes)
    assert not list(out.glob('*.tmp'))
