"""Probe excitation designs: the broadband lines, their periodicity and amplitudes; paper unchanged."""
import numpy as np
import pytest

from ifir_ros.core.robot import kinematics as kin
from ifir_ros.core.errors import InputError
from ifir_ros.core.signals.excitation import (crest_factor, flat_velocity_weights, harmonic_lines,
                                      schroeder_phases)
from ifir_ros.runtime.lockstep import run_probe
from ifir_ros.runtime.probe import TS_PROBE, ProbeConfig, ProbeRuntime
from plant_doubles import DecoupledPlant

Q0 = np.array([0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.0])
COULOMB_J7 = 0.248          # [Nm] joint 7's Coulomb friction in the simulated FR3
TORQUE_RATE_MAX = 1.0       # [Nm per 1 ms tick] libfranka's rate limit


class FrictionPlant(DecoupledPlant):
    """The rigid decoupled joints plus Coulomb friction (smoothed over 0.01 rad/s)."""

    def __init__(self, q0, coulomb):
        super().__init__(q0)
        self.coulomb = np.asarray(coulomb, float)

    def step(self, tau):
        self.tau = np.array(tau, dtype=float)
        friction = self.coulomb * np.tanh(self.dq / 0.01)
        self.dq = self.dq + 0.001 * (self.tau - self.damping * self.dq - friction) / self.inertia
        self.q = self.q + 0.001 * self.dq
        self.t = round(self.t + 0.001, 9)
        return self.state


def middle_period(probe, channel=0):
    """Reference offsets of one whole period from the middle of the record (taper = 1 there)."""
    period = int(round(probe.config.multisine.period / TS_PROBE))
    start = probe.segment_ticks // 2 - period // 2
    refs = [probe.reference(k, 0) for k in range(start, start + 2 * period)]
    off = np.array([r[0] for r in refs])[:, channel]
    return off[:period], off[period:], period


def test_harmonic_lines_are_distinct_and_span_the_band():
    T = 6.28
    w0 = 2 * np.pi / T
    k = harmonic_lines(1.0, 100.0, 24, T)
    assert k.size >= 24 and np.all(np.diff(k) > 0)
    assert k[0] == round(1.0 / w0) and k[-1] == round(100.0 / w0)
    # Above the dense low end the grid is logarithmic: consecutive ratios stay near one constant.
    ratios = k[1:] / k[:-1]
    high = ratios[k[1:] > 20]
    assert high.max() / high.min() < 1.15
    with pytest.raises(InputError) as err:
        harmonic_lines(1.0, 3.0, 5, T)
    assert err.value.field == 'broadband_lines'


def test_schroeder_phases_keep_the_crest_factor_low():
    k = harmonic_lines(1.0, 100.0, 24, 6.28)
    a = np.ones(k.size)
    t = np.arange(6280) / 6280.0
    arg = 2 * np.pi * np.outer(t, k)
    zero_phase = np.sin(arg + np.pi / 2) @ a   # every line peaks together: crest sqrt(2 n)
    schroeder = np.sin(arg + schroeder_phases(k, a)) @ a
    assert crest_factor(zero_phase) > 6.0
    assert crest_factor(schroeder) < 3.0


def test_broadband_reference_is_periodic_with_the_claimed_period():
    cfg = ProbeConfig(design='broadband', duration=30.0)
    period = cfg.multisine.period / TS_PROBE
    assert period == round(period) and (cfg.multisine.period / 0.005) == round(cfg.multisine.period / 0.005)
    probe = ProbeRuntime(cfg)
    probe.tick(0.0, Q0, np.zeros(7))
    first, second, _ = middle_period(probe)
    np.testing.assert_allclose(second, first, atol=1e-12 * np.abs(first).max())


def test_broadband_dft_has_energy_only_at_the_claimed_lines():
    cfg = ProbeConfig(design='broadband', duration=30.0)
    probe = ProbeRuntime(cfg)
    probe.tick(0.0, Q0, np.zeros(7))
    x, _, n = middle_period(probe)
    spectrum = 2 * np.abs(np.fft.rfft(x)) / n
    bins = cfg.multisine.harmonics
    np.testing.assert_allclose(cfg.multisine.frequencies, bins * 2 * np.pi / cfg.multisine.period)
    others = np.delete(spectrum, bins)
    assert others.max() < 1e-9 * spectrum[bins].max()
    # The lines carry the claimed amplitudes: flat velocity, the lowest at the chosen amplitude.
    np.testing.assert_allclose(spectrum[bins], probe.amplitudes[0] * cfg.multisine.line_weights, rtol=1e-9)
    np.testing.assert_allclose(spectrum[bins] * cfg.multisine.frequencies,
                               probe.amplitudes[0] * cfg.multisine.frequencies[0], rtol=1e-9)
    assert cfg.multisine.frequencies[0] <= 1.01 and cfg.multisine.frequencies[-1] >= 99.0


def test_broadband_amplitudes_respect_limits_on_a_rigid_plant_with_friction():
    cfg = ProbeConfig(design='broadband', duration=2 * 6.28 + 2.0)
    probe = ProbeRuntime(cfg)
    coulomb = np.zeros(7)
    coulomb[6] = COULOMB_J7
    run_probe(FrictionPlant(Q0, coulomb), probe)
    assert probe.done
    tau = probe.tau[:, 6]
    assert np.abs(tau).max() < kin.TAU_MAX[6]                          # the torque never saturates
    assert np.abs(np.diff(tau)).max() < TORQUE_RATE_MAX                # nor the rate limiter acts
    assert np.abs(probe.dq[:, 6]).max() < kin.DQ_MAX[6]
    room = (kin.Q_MIN[6] + cfg.limit_margin, kin.Q_MAX[6] - cfg.limit_margin)
    assert room[0] - 0.05 < probe.q[:, 6].min() and probe.q[:, 6].max() < room[1] + 0.05
    # The lowest line stays above friction: the joint follows it (its velocity line is there).
    n = int(round(cfg.multisine.period / TS_PROBE))
    seg = slice(1000, 1000 + n)
    measured = 2 * np.abs(np.fft.rfft(probe.dq[seg, 6])) / n
    k0 = cfg.multisine.harmonics[0]
    reference_line = probe.amplitudes[0] * cfg.multisine.frequencies[0]
    assert measured[k0] == pytest.approx(reference_line, rel=0.2)


def test_cartesian_broadband_stays_in_the_sphere_and_below_the_speed():
    cfg = ProbeConfig(space='cartesian', design='broadband', duration=60.0)
    probe = ProbeRuntime(cfg)
    probe.tick(0.0, Q0, np.zeros(7))
    refs = [probe.reference(k, 0) for k in range(probe.segment_ticks)]
    off = np.array([r[0] for r in refs])
    doff = np.array([r[1] for r in refs])
    assert np.linalg.norm(off, axis=1).max() <= cfg.radius * (1 - cfg.tracking_margin) + 1e-12
    assert np.linalg.norm(doff, axis=1).max() <= cfg.cartesian_speed_max + 1e-12


def test_paper_design_unchanged():
    cfg = ProbeConfig(design='paper')
    np.testing.assert_allclose(cfg.multisine.frequencies, np.arange(1.0, 11.0), rtol=1e-3)
    np.testing.assert_array_equal(cfg.multisine.line_weights, np.ones(10))
    np.testing.assert_array_equal(cfg.multisine.phases, np.linspace(0, np.pi, 10))
    probe = ProbeRuntime(ProbeConfig(duration=10.0, design='paper'))
    probe.tick(0.0, Q0, np.zeros(7))
    t = np.arange(probe.segment_ticks) * TS_PROBE
    arg = np.outer(t, cfg.multisine.frequencies) + cfg.multisine.phases
    taper_free = slice(600, probe.segment_ticks - 600)
    np.testing.assert_array_equal(probe._shape[taper_free, 0], np.sin(arg).sum(axis=1)[taper_free])
    assert probe.meta()['excitation']['design'] == 'paper'


def test_design_inputs_refused_by_field():
    for kwargs, field in (({'design': 'chirp'}, 'design'),
                          ({'design': 'broadband', 'broadband_lines': 0}, 'broadband_lines'),
                          ({'design': 'broadband', 'broadband_w_max': 0.5}, 'broadband_w_max'),
                          ({'design': 'broadband', 'broadband_lines': 200}, 'broadband_lines')):
        with pytest.raises(InputError) as err:
            ProbeConfig(**kwargs)
        assert err.value.field == field


def test_flat_velocity_weights():
    w = np.array([1.0, 2.0, 50.0])
    np.testing.assert_allclose(flat_velocity_weights(w) * w, 1.0)
