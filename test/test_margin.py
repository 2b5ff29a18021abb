"""Theorem 1's margin as a matrix, F >= E, by the congruence of core/synthesis/margin.py."""
import numpy as np
import pytest

from ifir_ros.core.synthesis import margin
from ifir_ros.core.errors import InputError, SynthesisError
from ifir_ros.core.passivity.certificate import certify
from ifir_ros.core.probe_data import ProbeData
from ifir_ros.core.synthesis.passive_ifir import SynthesisOptions, synthesize_ifir
from ifir_ros.core.synthesis.types import pack_theta
from ifir_ros.core.training.pipeline import train
from ifir_ros.core.passivity.controller_certificate import certify_controller
from ifir_ros.experiment.report import margin_line

from test_synthesis import mimo_gram
from test_training import config


def F_on(H, thetas):
    """F(theta) = sum_k H_k e^{-jk theta} + its conjugate transpose, by direct sums."""
    ph = np.exp(-1j * np.outer(thetas, np.arange(H.shape[0])))
    G = np.einsum('rk,kij->rij', ph, H)
    return G + np.conj(np.swapaxes(G, 1, 2))


def rotated(eigenvalues, seed=0):
    Q, _ = np.linalg.qr(np.random.default_rng(seed).normal(size=(len(eigenvalues),) * 2))
    return (Q * np.asarray(eigenvalues, float)) @ Q.T


def test_pid_margin_is_the_fraction_of_kp_plus_its_transpose_and_none_where_the_scalar_rule_holds():
    kp = np.array([[144.2, -1.1, -47.7], [-1.1, 83.5, -0.2], [-47.7, -0.2, 89.7]])
    np.testing.assert_array_equal(margin.pid_margin(kp, 2.0, 1e-4), 2.0 * (kp + kp.T))
    assert np.linalg.eigvalsh(margin.pid_margin(kp, 0.5, 1e-4))[0] == pytest.approx(
        0.5 * 2.0 * np.linalg.eigvalsh(kp)[0])
    assert margin.pid_margin([[2.0]], 0.5, 1e-4) is None                  # one channel: the scalar rule
    assert margin.pid_margin(np.diag([1e-9, 1.0, 2.0]), 0.5, 1e-4) is None   # no margin to share: eps I


def test_the_congruent_fit_mapped_back_is_the_least_squares_fit_and_f_transforms_by_congruence():
    g = mimo_gram(nc=3, m=10, n=3000, seed=2)
    E = rotated([0.5, 1.0, 3.0])
    cg, L = margin.congruent_gram(g, E)
    np.testing.assert_allclose(L @ L, E, rtol=1e-12, atol=1e-12)
    # Unconstrained, the fit does not depend on the coordinates (every output shares the regressors).
    free = synthesize_ifir(g, SynthesisOptions(enforce_passivity=False))
    tilde = synthesize_ifir(cg, SynthesisOptions(enforce_passivity=False))
    H, G = margin.from_congruent(tilde.H, tilde.Gamma, L)
    np.testing.assert_allclose(H, free.H, rtol=1e-8, atol=1e-10 * np.abs(free.H).max())
    np.testing.assert_allclose(G, free.Gamma, rtol=1e-8, atol=1e-10 * np.abs(free.Gamma).max())
    # F of the mapped controller is L F~ L at every angle.
    th = np.linspace(0.0, np.pi, 37)
    np.testing.assert_allclose(F_on(H, th), np.einsum('ij,rjk,kl->ril', L, F_on(tilde.H, th), L),
                               rtol=1e-9, atol=1e-9 * np.abs(F_on(H, th)).max())


@pytest.fixture(scope='module')
def anisotropic():
    """A strongly non-passive 3x3 fit (min eig F about -6.9) and a margin spanning a factor of 5."""
    g = mimo_gram(nc=3, m=40, n=4000, seed=4)
    return g, rotated([0.2, 0.5, 1.0], seed=1), dict(rho0=2.0, rho=0.95, max_rounds=80)


def test_synthesis_with_a_matrix_margin_holds_f_above_it_at_every_sample(anisotropic):
    g, E, opts = anisotropic
    res = synthesize_ifir(g, SynthesisOptions(eps=1e-3, **opts), margin=E)
    assert res.status == 'certified' and res.certificate.certified
    assert certify(res.H, res.Gamma).certified                                  # independent re-check
    th = np.linspace(0.0, np.pi, SynthesisOptions().grid_M + 1)
    L_inv = inverse_sqrt(E)
    scaled = np.einsum('ij,rjk,kl->ril', L_inv, F_on(res.H, th), L_inv)
    assert np.linalg.eigvalsh(scaled)[:, 0].min() >= 1.0 - 1e-6                 # F >= E, as F~ >= I
    # Theorem 1's box on the original taps, Gamma symmetric PSD, the cost that of the original fit.
    norms = np.linalg.norm(res.H, 2, axis=(1, 2))
    assert np.all(norms <= opts['rho0'] * opts['rho'] ** np.arange(g.m) * (1 + 1e-9))
    np.testing.assert_array_equal(res.Gamma, res.Gamma.T)
    assert np.linalg.eigvalsh(res.Gamma)[0] >= 0.0
    assert res.objective == pytest.approx(g.cost(pack_theta(res.H, res.Gamma)), rel=1e-12)
    # The scalar margin at E's smallest eigenvalue does not hold F above E: the matrix is what binds.
    scalar = synthesize_ifir(g, SynthesisOptions(eps=float(np.linalg.eigvalsh(E)[0]), **opts))
    scaled = np.einsum('ij,rjk,kl->ril', L_inv, F_on(scalar.H, th), L_inv)
    assert np.linalg.eigvalsh(scaled)[:, 0].min() < 0.9


def test_a_margin_above_rho0_is_refused_naming_rho0(anisotropic):
    g, E, opts = anisotropic
    with pytest.raises(SynthesisError, match='passivity.rho0'):
        synthesize_ifir(g, SynthesisOptions(eps=1e-3, **opts), margin=10.0 * E)


def test_the_margin_must_be_positive_definite(anisotropic):
    g, E, opts = anisotropic
    with pytest.raises(InputError, match='margin'):
        synthesize_ifir(g, SynthesisOptions(eps=1e-3, **opts), margin=np.diag([1.0, 0.0, 1.0]))


def inverse_sqrt(E):
    w, V = np.linalg.eigh(E)
    return (V / np.sqrt(w)) @ V.T


def two_axis_probe(seconds=20.0, seed=0, inertias=(0.1, 0.4), b=0.2, harmonics=tuple(range(1, 11))):
    """Two decoupled rigid axes of different inertia, each P-probed at 1 kHz as ``plant_data``
    (u = kp (q_ref - q) - kd dq, gains scaled with the inertia) on its own multisine (independent
    phases), so both channels and their cross terms are excited."""
    ts, n = 0.001, int(seconds / 0.001)
    t = np.arange(n) * ts
    period = 2 * np.pi
    harm = np.asarray(harmonics, float)
    w = harm * 2 * np.pi / period
    amp = 0.05 * np.minimum(1.0, 10.0 / harm)
    rng = np.random.default_rng(seed)
    u, y = np.zeros((n, 2)), np.zeros((n, 2))
    for axis, J in enumerate(inertias):
        q_ref = (amp * np.sin(np.outer(t, w) + rng.uniform(0, 2 * np.pi, w.size))).sum(axis=1)
        kp, kd = 200.0 * J, 20.0 * J
        q = dq = 0.0
        for k in range(n):
            y[k, axis] = dq + 1e-4 * rng.normal()
            u[k, axis] = kp * (q_ref[k] - q) - kd * y[k, axis]
            dq += ts * (u[k, axis] - b * dq) / J
            q += ts * dq
    meta = {'excitation': {'period_s': period, 'frequencies_rad_s': w.tolist(), 'w_min': float(w.min()),
                           'w_max': float(w.max()), 'n_sines': int(w.size)}}
    return ProbeData(u=u, y=y, ts=ts, meta=meta)


@pytest.fixture(scope='module')
def two_axes():
    return two_axis_probe()


@pytest.mark.parametrize('shape', ['pid', 'isotropic'])
def test_the_pid_rule_asks_a_mimo_ifir_for_the_same_fraction_of_the_pids_damping_in_every_direction(
        two_axes, shape):
    """Fraction 2: F >= 2 (Kp + Kp'), more than the ideal PI's own F = 2 Kp, so it binds on both
    axes; eps I at 2 lambda_min binds on the light axis only and leaves the heavy one below E."""
    res = train(two_axes, config(passivity={'eps': 1e-4, 'eps_rule': 'pid', 'eps_fraction': 2.0,
                                            'eps_shape': shape}))
    kp = np.asarray(res.specs['pid'].kp)
    w = np.linalg.eigvalsh(kp + kp.T)
    assert w[-1] > 3.0 * w[0]                        # the heavy axis: about 4 times the light one's kp
    eps = res.report['eps']
    assert eps['value'] == pytest.approx(2.0 * w[0])
    ifir = res.specs['ifir']
    assert certify_controller(ifir).certified
    F = F_on(np.asarray(ifir.H), np.linspace(0, np.pi, 257))
    L_inv = inverse_sqrt(2.0 * (kp + kp.T))
    relative = np.linalg.eigvalsh(np.einsum('ij,rjk,kl->ril', L_inv, F, L_inv))[:, 0]
    line = margin_line(res.report)                  # the report's sentence on it
    assert f'ε = {eps["value"]:.4g}' in line
    if shape == 'pid':
        assert eps['margin_eigenvalues'] == pytest.approx(list(2.0 * w))
        assert relative.min() >= 1.0 - 1e-2         # F >= E to the exchange method's tolerance
        assert f'eigenvalues {2.0 * w[0]:.4g} / {2.0 * w[1]:.4g}' in line
    else:
        assert 'margin_eigenvalues' not in eps and 'eigenvalues' not in line
        assert np.linalg.eigvalsh(F)[:, 0].min() >= eps['value'] * (1 - 1e-2)
        assert relative.min() < 0.9                 # eps I alone leaves F below E on the heavy axis


def test_the_predicted_rule_passes_over_a_margin_the_box_cannot_hold():
    """Lines up to 60 rad/s (past twice M_r's pole), so the prediction chooses; a fraction whose
    margin exceeds rho0 is recorded as failed and the other candidate kept."""
    data = two_axis_probe(harmonics=(1, 2, 3, 5, 8, 13, 21, 34, 60))
    res = train(data, config(passivity={'eps': 1e-4, 'eps_rule': 'predicted', 'eps_fractions': [0.5, 1e4],
                                        'rho0': 1e3}))
    kp = np.asarray(res.specs['pid'].kp)
    w = np.linalg.eigvalsh(kp + kp.T)
    eps = res.report['eps']
    assert 'fallback' not in eps and len(eps['candidates']) == 2
    small, large = eps['candidates']
    assert large['predicted_nrmse'] is None and 1e4 * w[-1] > 1e3      # beyond the box: skipped
    assert small['predicted_nrmse'] is not None
    assert eps['value'] == pytest.approx(0.5 * w[0])
    assert eps['margin_eigenvalues'] == pytest.approx(list(0.5 * w))
    assert certify_controller(res.specs['ifir']).certified
