"""The compiled per-tick kernels (sim_bridge/_tick.c) against their Python references.

The kernels must be bit-identical to ``TorquePipeline.process`` and ``readout.Readout.run``: the
same arithmetic in the same order. Each case runs the reference and the kernel side by side on the
same inputs and asserts exact equality, through the delay ring, the rate limiter, every noise and
filter option, Gaz's friction, an elastic joint, locked joints, an abort, a snapshot and a restore.
"""
import numpy as np
import pytest

from sim_bridge import Fr3Sim, JointParams, NoiseParams, PipelineParams, SimulationError, StripParams
from sim_bridge import pipeline as pipeline_module
from sim_bridge import readout
from sim_bridge.pipeline import TorquePipeline

FIELDS = ('t', 'q', 'dq', 'tau', 'tau_cmd', 'tau_J', 'q_true', 'dq_true', 'error')


def test_the_compiled_kernels_are_built():
    # The installed package carries them (setup.py's ext_modules); without them the simulator runs
    # the reference at about half the speed, which bench/sim_speed.py would show.
    assert readout._tick is not None and pipeline_module._tick is not None
    sim = Fr3Sim(payload='none')
    assert isinstance(sim._readout, readout.CompiledReadout)
    assert type(sim._pipe.process).__name__ == 'builtin_function_or_method'


@pytest.mark.parametrize('lowpass', [False, True])
@pytest.mark.parametrize('rate_limit', [False, True])
@pytest.mark.parametrize('delay', [0, 1, 3])
def test_pipeline_kernel_equals_the_reference(lowpass, rate_limit, delay):
    rng = np.random.default_rng(delay + 2 * rate_limit + 4 * lowpass)
    ref = TorquePipeline(1e-3, lowpass, 100.0, rate_limit, delay_ticks=delay, compiled=False)
    fast = TorquePipeline(1e-3, lowpass, 100.0, rate_limit, delay_ticks=delay)
    # Small steps, and jumps well above the 1 Nm per tick limit, so both branches are taken.
    cmds = np.cumsum(rng.normal(0.0, 0.3, (400, 7)), axis=0)
    cmds[::37] += rng.normal(0.0, 20.0, (len(cmds[::37]), 7))
    jumps = 0
    for cmd in cmds:
        a, b = ref.process(cmd), fast.process(cmd)
        assert a == b
        jumps += a
        np.testing.assert_array_equal(ref.last, fast.last)
    ring_ref, ring_fast = ref.get_state(), fast.get_state()
    np.testing.assert_array_equal(ring_ref[1], ring_fast[1])
    assert ring_ref[2] == ring_fast[2]
    assert (jumps > 0) == (not rate_limit)   # without the limiter the big steps are discontinuities


def run_pair(steps, **kwargs):
    """The same simulator, compiled and reference, stepped with the same torques; exact equality."""
    fast, ref = Fr3Sim(**kwargs), Fr3Sim(compiled=False, **kwargs)
    assert isinstance(fast._readout, readout.CompiledReadout)
    assert isinstance(ref._readout, readout.Readout)
    for tau in steps:
        a, b = fast.step(tau), ref.step(tau)
        for field in FIELDS:
            np.testing.assert_array_equal(getattr(a, field), getattr(b, field), err_msg=field)
    return fast, ref


NOISES = {
    'true state': NoiseParams(),
    'dq noise, filtered': NoiseParams(dq_noise_std=5e-4, dq_filter_hz=200.0),
    'q noise and dq noise': NoiseParams(q_noise_std=1e-4, dq_noise_std=2e-3),
    'quantised q, differentiated, filtered': NoiseParams(q_noise_std=2e-5, q_resolution=1e-4,
                                                         dq_from_position=True, dq_filter_hz=100.0),
}


@pytest.mark.parametrize('noise', list(NOISES), ids=list(NOISES))
def test_the_simulator_is_bit_identical_with_and_without_the_kernels(noise):
    rng = np.random.default_rng(1)
    # 700 ticks: the noise block (256 rows) is refilled twice, or four times with two draws a tick.
    steps = [rng.normal(0.0, 0.5, 7) if k % 5 == 0 else None for k in range(700)]
    fast, ref = run_pair(steps, payload='strip', strip_length=0.57, strip=StripParams(segments=6),
                         noise=NOISES[noise], pose='joint_space', locked_joints=range(6),
                         pipeline=PipelineParams(rate_limit=True, delay_ticks=2, torque_bandwidth_hz=200.0),
                         joints=JointParams(friction='gaz', stiffness=(0.0,) * 6 + (5000.0,)))
    assert fast.error is None and np.any(fast._readout.out[7:14] != 0.0)
    # A snapshot mid-run replays the same ticks on both.
    snaps = fast.snapshot(), ref.snapshot()
    later = [fast.step(np.full(7, 0.2)).dq for _ in range(300)]
    fast.restore(snaps[0])
    ref.restore(snaps[1])
    for k in range(300):
        a, b = fast.step(np.full(7, 0.2)), ref.step(np.full(7, 0.2))
        np.testing.assert_array_equal(a.dq, later[k])
        np.testing.assert_array_equal(a.dq, b.dq)
        np.testing.assert_array_equal(a.tau_J, b.tau_J)


def test_a_velocity_abort_is_the_same_tick_on_both():
    # Joint 5's 12 Nm on the free arm passes its 5.26 rad/s limit within a few hundred ticks.
    tau = np.zeros(7)
    tau[4] = 12.0
    fast, ref = run_pair([tau] * 600, payload='none', pose='home', pipeline=PipelineParams(rate_limit=True),
                         noise=NoiseParams(dq_noise_std=1e-3, dq_filter_hz=300.0))
    assert fast.error == ref.error == 'joint_velocity_violation'


def test_a_diverged_payload_raises_on_both(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)        # MuJoCo writes its warning to MUJOCO_LOG.TXT here
    for compiled in (True, False):
        sim = Fr3Sim(payload='strip', strip=StripParams(segments=4), pose='joint_space',
                     locked_joints=range(6), compiled=compiled)
        sim.step(np.zeros(7))
        sim.data.qvel[9] = np.inf      # a strip dof: only the whole-state check sees it
        with pytest.raises(SimulationError, match='diverged'):
            sim.step(np.zeros(7))
