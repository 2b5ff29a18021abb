"""BridgeCore: bad commands dropped and counted, zero-order hold, communication loss, lockstep gate."""
import numpy as np
import pytest

from ifir_ros.core.errors import InputError
from ifir_ros.runtime.bridge import COMM_LOSS, BridgeCore
from plant_doubles import DecoupledPlant

Q0 = np.zeros(7)


def test_bad_commands_dropped_last_valid_held():
    plant = DecoupledPlant(Q0)
    bridge = BridgeCore(plant)
    good = np.arange(7) * 0.1
    assert bridge.on_command(good)
    assert not bridge.on_command(np.ones(6))
    assert not bridge.on_command([np.nan] + [0.0] * 6)
    assert not bridge.on_command([np.inf] * 7)
    assert not bridge.on_command('abc')
    assert bridge.dropped == {'wrong_length': 2, 'non_finite': 2, 'over_limit': 0}
    bridge.tick()
    np.testing.assert_array_equal(plant.tau, good)       # the held command is the valid one


def test_realtime_communication_loss_after_timeout():
    plant = DecoupledPlant(Q0)
    bridge = BridgeCore(plant, command_timeout=0.020)
    for _ in range(50):
        bridge.tick()                                      # waiting for a controller is no fault
    assert bridge.error is None
    bridge.on_command(np.ones(7))
    for _ in range(20):
        bridge.tick()
    assert bridge.error is None
    bridge.tick()                                          # 21st tick: 20 ticks without a command
    assert bridge.error == COMM_LOSS
    np.testing.assert_array_equal(plant.tau, np.zeros(7))
    bridge.recover()
    assert bridge.error is None and plant.recovered == 1


def test_lockstep_gate_and_determinism():
    def run():
        plant = DecoupledPlant(Q0)
        bridge = BridgeCore(plant, time_mode='lockstep')
        assert not bridge.ready_to_advance(5)              # no command yet: nothing moves
        for k in range(40):
            bridge.on_command(np.full(7, np.sin(k)))
            n = 0
            while bridge.ready_to_advance(5):
                bridge.tick()
                n += 1
            assert n == 5                                  # exactly one control period per command
        assert bridge.error is None                        # lockstep never times out
        return plant.q
    np.testing.assert_array_equal(run(), run())


def test_reset_clears_command_and_error():
    plant = DecoupledPlant(Q0)
    bridge = BridgeCore(plant, command_timeout=0.002)
    bridge.on_command(np.ones(7))
    for _ in range(5):
        bridge.tick()
    assert bridge.error == COMM_LOSS
    bridge.reset('home')
    assert plant.reset_to == 'home' and bridge.error is None and not bridge.has_command
    np.testing.assert_array_equal(bridge.command, np.zeros(7))


def test_bad_settings_named():
    with pytest.raises(InputError) as err:
        BridgeCore(DecoupledPlant(Q0), time_mode='fast')
    assert err.value.field == 'time_mode'


# -- brakes: held at rest until the first valid command ------------------------------------------------
def _calibrated_sim():
    """The experiment's plant (joint_nominal.yaml's bridge section): the heavy plate, whose weight
    pulls fr3_joint6 into its lower limit in 0.74 s when nothing holds the arm."""
    from ifir_ros.params.schema import load_parameter_file, node_section
    from ifir_ros.params.nodes import BRIDGE_SCHEMA, sim_kwargs
    from ifir_ros.experiment.config import find_experiment
    from sim_bridge import Fr3Sim
    section = node_section(load_parameter_file(find_experiment('joint_nominal')), 'bridge')
    values = BRIDGE_SCHEMA.validate(dict(section, time_mode='realtime'))
    return Fr3Sim(**sim_kwargs(values), pose=values['pose'])


def test_realtime_brakes_hold_the_arm_until_the_first_command_then_release():
    sim = _calibrated_sim()
    q0 = sim.named_poses['joint_space']             # the start pose
    core = BridgeCore(sim, 'realtime', command_timeout=0.020)
    assert core.diagnostics()['brakes'] == 'engaged'
    for _ in range(2000):                            # 2 s with no controller: unbraked, the plate
        s = core.tick()                              # takes fr3_joint6 to its limit in 0.74 s
    assert core.error is None and s.error is None
    np.testing.assert_allclose(s.q_true, q0, atol=1e-9)
    np.testing.assert_array_equal(s.dq_true, np.zeros(7))
    assert core.on_command(np.zeros(7))
    assert core.diagnostics()['brakes'] == 'released'
    for _ in range(300):
        core.on_command(np.zeros(7))
        s = core.tick()
    # Released: the plate's undeclared weight now pulls fr3_joint6 down (0.25 rad in 0.3 s
    # unbraked; nothing but zero torque commands it).
    assert core.error is None and s.q_true[5] - q0[5] < -0.1


def test_realtime_brakes_close_again_after_recovery_and_reset():
    sim = _calibrated_sim()
    core = BridgeCore(sim, 'realtime', command_timeout=0.002)
    core.on_command(np.zeros(7))
    for _ in range(5):
        core.tick()
    assert core.error == COMM_LOSS and core.diagnostics()['brakes'] == 'engaged'
    core.recover()
    assert core.error is None and core.diagnostics()['brakes'] == 'engaged'
    q_held = core.tick().q_true.copy()
    for _ in range(500):
        s = core.tick()                              # recovered but no command yet: still braked
    assert core.error is None
    np.testing.assert_allclose(s.q_true, q_held, atol=1e-9)
    core.on_command(np.zeros(7))
    assert core.diagnostics()['brakes'] == 'released'
    core.reset('joint_space')
    assert core.diagnostics()['brakes'] == 'engaged'
    for _ in range(500):
        s = core.tick()
    np.testing.assert_allclose(s.q_true, sim.named_poses['joint_space'], atol=1e-9)


class _BrakeSpy(DecoupledPlant):
    """DecoupledPlant that records the brake calls it gets."""

    def __init__(self, q0):
        super().__init__(q0)
        self.calls = []

    def engage_brakes(self):
        self.calls.append('engage')

    def release_brakes(self):
        self.calls.append('release')


def test_lockstep_applies_no_brake_and_its_trajectory_is_unchanged():
    def run(plant):
        core = BridgeCore(plant, time_mode='lockstep')
        assert core.diagnostics()['brakes'] == 'engaged'   # the gate holds the plant meanwhile
        for k in range(20):
            core.on_command(np.full(7, np.cos(k)))
            while core.ready_to_advance(5):
                core.tick()
        assert core.diagnostics()['brakes'] == 'released'
        return plant.q.copy()
    spy = _BrakeSpy(Q0)
    # No brake reaches the simulator in lockstep: the same trajectory as a plant without brakes.
    np.testing.assert_array_equal(run(spy), run(DecoupledPlant(Q0)))
    assert spy.calls == []
