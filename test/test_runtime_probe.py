"""ProbeRuntime: multisine amplitudes inside joint / velocity / workspace limits, recorded PD data."""
import json

import numpy as np
import pytest

from ifir_ros.core.robot import kinematics as kin
from ifir_ros.core.errors import InputError
from ifir_ros.runtime.lockstep import run_probe
from ifir_ros.core.signals.excitation import icosahedron_axes
from ifir_ros.runtime.probe import ProbeConfig, ProbeRuntime
from plant_doubles import DecoupledPlant

Q0 = np.array([0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 2.5])   # joint 7 near its upper limit 3.0159


def offsets(probe, seg=0):
    refs = [probe.reference(k, seg) for k in range(probe.segment_ticks)]
    return np.array([r[0] for r in refs]), np.array([r[1] for r in refs])


def test_icosahedron_axes_evenly_spread():
    d = icosahedron_axes()
    cos = np.abs(d @ d.T)[~np.eye(6, dtype=bool)]
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0)
    np.testing.assert_allclose(cos, 1 / np.sqrt(5))   # every pair of axes at the same angle


def test_joint_amplitude_respects_position_and_velocity_limits():
    cfg = ProbeConfig(joints=('fr3_joint7', 'fr3_joint4'), duration=20.0)
    probe = ProbeRuntime(cfg)
    probe.tick(0.0, Q0, np.zeros(7))
    off, doff = offsets(probe)
    idx = [6, 3]
    q = Q0[idx] + off
    assert np.all(q >= kin.Q_MIN[idx] + cfg.limit_margin - 1e-12)
    assert np.all(q <= kin.Q_MAX[idx] - cfg.limit_margin + 1e-12)
    vmax = cfg.velocity_fraction * kin.DQ_MAX[idx]
    assert np.all(np.abs(doff) <= vmax + 1e-12)
    # Each channel uses its whole allowance: one of the two limits is reached.
    room = np.minimum(Q0[idx] - kin.Q_MIN[idx], kin.Q_MAX[idx] - Q0[idx]) - cfg.limit_margin
    reached = np.maximum(np.abs(off).max(0) / room, np.abs(doff).max(0) / vmax)
    np.testing.assert_allclose(reached, 1.0, rtol=1e-9)
    # The rate is the derivative of the offset (central differences, 1 ms).
    np.testing.assert_allclose(np.gradient(off, 0.001, axis=0)[1:-1], doff[1:-1], atol=2e-3)


def test_frequencies_and_phases_as_in_the_paper():
    cfg = ProbeConfig(design='paper')
    # Uniformly spaced in [1, 10] rad/s as the paper, snapped (< 0.1 %) to an exact common period.
    np.testing.assert_allclose(cfg.multisine.frequencies, np.arange(1.0, 11.0), rtol=1e-3)
    np.testing.assert_allclose(np.diff(cfg.multisine.frequencies), 2 * np.pi / cfg.multisine.period)
    np.testing.assert_allclose(cfg.multisine.phases, np.linspace(0, np.pi, 10))
    assert cfg.duration == 180.0 and ProbeConfig(space='cartesian').duration == 60.0


def test_amplitude_or_pose_outside_limits_refused():
    probe = ProbeRuntime(ProbeConfig(duration=5.0, amplitude=1.0))
    with pytest.raises(InputError) as err:
        probe.tick(0.0, Q0, np.zeros(7))
    assert err.value.field == 'amplitude'
    q = Q0.copy()
    q[6] = kin.Q_MAX[6] - 0.1
    with pytest.raises(InputError) as err:
        ProbeRuntime(ProbeConfig(duration=5.0)).tick(0.0, q, np.zeros(7))
    assert err.value.field == 'pose'


def test_joint_probe_records_pd_output_and_velocity():
    cfg = ProbeConfig(duration=4.0, payload='none')
    probe = ProbeRuntime(cfg)
    plant = DecoupledPlant(Q0)
    result = run_probe(plant, probe)
    assert probe.done and result.error is None and probe.n == 4000
    off, doff = offsets(probe)
    u_expected = cfg.kp[6] * (Q0[6] + off[:, 0] - probe.q[:, 6]) + cfg.kd[6] * (doff[:, 0]
                                                                                - probe.dq[:, 6])
    np.testing.assert_allclose(probe.u[:, 0], u_expected, atol=1e-12)
    np.testing.assert_allclose(probe.y[:, 0], probe.dq[:, 6])
    assert np.all(probe.q[:, 6] < kin.Q_MAX[6])
    # The PD tracks: the joint really moves with the reference.
    assert np.corrcoef(probe.q[:, 6] - Q0[6], off[:, 0])[0, 1] > 0.95
    data = probe.to_probe_data()
    assert data.u.shape == (4000, 1) and data.ts == 0.001
    assert json.loads(json.dumps(data.meta))['joints'] == ['fr3_joint7']
    assert not data.has_joint_record          # a joint record's u and y are the joint's own


def test_cartesian_probe_stays_in_sphere_and_records_force():
    cfg = ProbeConfig(space='cartesian', duration=6.0, settle_time=0.3, taper_time=0.2)
    probe = ProbeRuntime(cfg)
    q0 = kin.HOME.copy()
    plant = DecoupledPlant(q0)
    run_probe(plant, probe)
    assert probe.done and probe.n == 6000
    np.testing.assert_array_equal(probe.segments, np.arange(6) * 1000)
    p_c = kin.flange_position(q0)
    for seg in range(6):
        off, _ = offsets(probe, seg)
        assert np.linalg.norm(off, axis=1).max() <= cfg.radius + 1e-12
        # Each segment moves along its own icosahedron axis only.
        np.testing.assert_allclose(np.cross(off, icosahedron_axes()[seg]), 0.0, atol=1e-15)
    p = np.array([kin.flange_position(q) for q in probe.q[::50]])
    assert np.linalg.norm(p - p_c, axis=1).max() < cfg.radius + 0.01
    k = 2345
    seg, ks = divmod(k, probe.segment_ticks)
    off, doff = probe.reference(ks, seg)
    J = kin.jacobian(probe.q[k])
    v = J[:3] @ probe.dq[k]
    F = cfg.cartesian_kp * (p_c + off - kin.flange_position(probe.q[k])) + cfg.cartesian_kd * (doff - v)
    np.testing.assert_allclose(probe.u[k], F, atol=1e-9)
    np.testing.assert_allclose(probe.y[k], v, atol=1e-12)
    # The joint record: the state it measured and the torque it commanded on it. The double reports
    # the command it applied as its measured torque one tick later, so the two are one tick apart
    # within a segment (the settle before the next one is not recorded).
    data = probe.to_probe_data()
    np.testing.assert_array_equal(data.q, probe.q)
    np.testing.assert_array_equal(data.dq, probe.dq)
    inside = ~np.isin(np.arange(1, probe.n), probe.segments)
    np.testing.assert_array_equal(data.tau_cmd[:-1][inside], probe.tau[1:][inside])
    assert np.abs(data.tau_cmd).max() > 0.1


def test_multisine_is_exactly_periodic_on_the_sample_grid():
    """Snapped to a whole number of 10 ms, the excitation repeats sample for sample (the IV needs it)
    while the frequencies stay within 0.1 % of the paper's uniform grid in [1, 10] rad/s."""
    import numpy as np
    from ifir_ros.runtime.probe import ProbeConfig, ProbeRuntime
    cfg = ProbeConfig(duration=20.0, design='paper')
    assert abs(cfg.multisine.period / 0.001 - round(cfg.multisine.period / 0.001)) < 1e-9
    assert abs(cfg.multisine.period / 0.005 - round(cfg.multisine.period / 0.005)) < 1e-9
    np.testing.assert_allclose(cfg.multisine.frequencies, np.linspace(1.0, 10.0, 10), rtol=1e-3)
    probe = ProbeRuntime(cfg)
    shape = probe._shape[:, 0]
    P = int(round(cfg.multisine.period / 0.001))
    inner = slice(1000, len(shape) - P - 1000)       # away from the fade-in and fade-out
    np.testing.assert_allclose(shape[inner], shape[P:][inner], atol=1e-12)
