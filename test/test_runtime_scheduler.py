"""The clock rules without ROS, against the lockstep protocol (DESIGN.md): the controller ticks on
the state that completes a period, once; with the reference gate only when the reference stamped at
or after that state's time is in; an unstamped reference covers exactly one tick. Realtime ticks
phase-lock to the state stream and the fallback timer keeps the rate when states stop."""
import numpy as np
import pytest

from ifir_ros.core.errors import InputError
from ifir_ros.runtime.clocks import (SIM_DT, LockstepClock, RealtimeClock, next_boundary,
                                        period_ticks)

P = 5


def feed(clock, t):
    """One state through the clock as the node does: admitted, used, then a tick if one is due."""
    if clock.admit_state(t):
        clock.state_used(t)
    return clock.take_tick()


def test_period_ticks_accepts_integer_ratios_and_names_rate_hz_otherwise():
    assert period_ticks(0.005) == 5 and period_ticks(0.001) == 1 and period_ticks(1 / 250) == 4
    for ts in (0.0025, 0.0004):
        with pytest.raises(InputError) as exc:
            period_ticks(ts)
        assert exc.value.field == 'rate_hz'


def test_ungated_clock_ticks_on_every_period_boundary_state_only():
    clock = LockstepClock(P)
    ticks = [k for k in range(23) if feed(clock, round(k * SIM_DT, 9)) is not None]
    assert ticks == [0, 5, 10, 15, 20]


def test_boundaries_count_from_the_origin():
    clock = LockstepClock(P, origin=0.752)
    ticks = [k for k in range(12) if feed(clock, round(0.752 + k * SIM_DT, 9)) is not None]
    assert ticks == [0, 5, 10]


def test_a_repeated_state_is_not_admitted_and_does_not_tick_twice():
    clock = LockstepClock(P)
    assert feed(clock, 0.0) == 0.0
    assert not clock.admit_state(0.0)       # the bridge re-sends its waiting state
    assert clock.take_tick() is None
    for k in range(1, 5):
        assert feed(clock, k * SIM_DT) is None
    assert not clock.admit_state(0.002)     # older than the last state
    assert feed(clock, 0.005) == 0.005


def test_gated_tick_waits_for_the_reference_stamped_at_its_time():
    clock = LockstepClock(P, reference_gated=True)
    assert feed(clock, 0.0) is None         # boundary state in, no reference yet
    clock.reference_accepted(0.0 + 1e-9)    # the driver's r(t_0), stamped t_0 (+1 ns)
    assert clock.take_tick() == 0.0
    for k in range(1, 5):
        assert feed(clock, k * SIM_DT) is None
    assert feed(clock, 0.005) is None       # the old reference does not cover t_1
    clock.reference_accepted(0.004)         # a late copy of an older one does not either
    assert clock.take_tick() is None
    clock.reference_accepted(0.005)
    assert clock.take_tick() == 0.005
    assert clock.take_tick() is None        # one tick per boundary


def test_a_reference_that_arrives_first_opens_the_gate_of_its_boundary():
    clock = LockstepClock(P, reference_gated=True)
    assert feed(clock, 0.0) is None
    clock.reference_accepted(0.005)         # r(t_1) before the state t_1 (also covers t_0)
    assert clock.take_tick() == 0.0
    for k in range(1, 5):
        assert feed(clock, k * SIM_DT) is None
    assert feed(clock, 0.005) == 0.005
    assert feed(clock, 0.010) is None


def test_an_unstamped_reference_covers_exactly_the_next_tick():
    clock = LockstepClock(P, reference_gated=True)
    for k in range(3):
        feed(clock, k * SIM_DT)
    # Unstamped: its time on the controller's clock is the last state's.
    assert clock.reference_time(None) == pytest.approx(0.002)
    assert clock.reference_time(0.0) == pytest.approx(0.002)
    assert clock.reference_time(0.0075) == 0.0075
    assert clock.take_tick() is None        # boundary 0 was not opened before
    clock.reference_accepted(None)
    # t_0's state is still waiting: the unstamped reference opens it, and only it.
    assert clock.take_tick() == 0.0
    for k in range(3, 5):
        assert feed(clock, k * SIM_DT) is None
    assert feed(clock, 0.005) is None
    clock.reference_accepted(0.0)           # stamp 0 also means unstamped
    assert clock.take_tick() == 0.005
    assert feed(clock, 0.010) is None


def test_lockstep_clock_refuses_a_period_below_one_tick():
    with pytest.raises(InputError):
        LockstepClock(0)


def test_next_boundary_is_strictly_after_the_state():
    assert next_boundary(0.020, P) == pytest.approx(0.025)
    assert next_boundary(0.021, P) == pytest.approx(0.025)
    assert next_boundary(0.024, P) == pytest.approx(0.025)
    assert next_boundary(0.0, 1) == pytest.approx(0.001)


def test_realtime_ticks_phase_lock_to_the_state_stream():
    period = 0.005
    clock = RealtimeClock(period)
    # A tick on the first state, then on the first state at or after each deadline (0.1 period
    # early still counts): the second tick comes no sooner than 0.8 periods after the first, and
    # from then on ticks keep the 5 ms rate, each on a fresh state.
    t = np.r_[0.0, 0.0002 + SIM_DT * np.arange(1, 40)]
    ticked = [s for s in t if clock.state_due(s)]
    assert ticked[0] == 0.0 and ticked[1] == pytest.approx(0.0042)
    np.testing.assert_allclose(np.diff(ticked[1:]), period, atol=1e-12)
    assert len(ticked) == 9
    assert not clock.timer_due(ticked[-1] + 0.5 * period)  # states are on time: the timer waits


def test_realtime_timer_keeps_the_rate_when_states_stop_and_a_late_state_does_not_burst():
    period = 0.005
    clock = RealtimeClock(period)
    assert clock.timer_period == period / 2
    assert clock.state_due(0.0)
    assert not clock.timer_due(0.0069)          # deadline 0.0045, + 0.5 period = 0.007
    assert clock.timer_due(0.0071)
    # One tick late by more than a period: the next deadline is (1 - early) periods later, not a
    # burst of catch-up ticks.
    assert clock.state_due(0.030)
    assert not clock.state_due(0.031) and not clock.state_due(0.0335)
    assert clock.state_due(0.0341)


def test_the_lockstep_runner_ticks_where_the_clock_says():
    from plant_doubles import DecoupledPlant, pid_spec
    from ifir_ros.runtime.controller import VelocityControllerRuntime
    from ifir_ros.runtime.controller_config import ControllerConfig
    from ifir_ros.runtime.lockstep import run_closed_loop
    rt = VelocityControllerRuntime(ControllerConfig(rate_hz=250.0))
    rt.load(pid_spec(1.0, 8.0, ts=0.004))
    plant = DecoupledPlant(np.zeros(7))
    for _ in range(7):
        plant.step(np.zeros(7))                 # a run that starts off a multiple of the period
    t0 = plant.t
    log = run_closed_loop(plant, rt, lambda t: np.array([0.2]), 0.1)
    np.testing.assert_allclose(log.tick_t[:log.n_ticks], t0 + 0.004 * np.arange(25), atol=1e-12)
