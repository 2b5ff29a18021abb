"""Kernel priors: closed-form precision, marginal likelihood, and the regularised Gram."""
import numpy as np
import pytest

from ifir_ros.core.vrft import regularization as reg
from ifir_ros.core.errors import InputError
from ifir_ros.core.vrft.gram import Gram, dense_gram
from ifir_ros.core.synthesis.passive_ifir import pack_theta


def dense_dc(m, lam, rho):
    k = np.arange(m)
    return lam ** ((k[:, None] + k[None, :]) / 2.0) * rho ** np.abs(k[:, None] - k[None, :])


@pytest.mark.parametrize('lam, rho', [(0.9, 0.5), (0.97, 0.0), (0.8, np.sqrt(0.8))])
def test_dc_precision_is_the_inverse_kernel(lam, rho):
    m = 12
    diag, off, logdet = reg.dc_precision(m, lam, rho)
    Q = np.diag(diag) + np.diag(off, 1) + np.diag(off, -1)
    K = dense_dc(m, lam, rho)
    np.testing.assert_allclose(Q @ K, np.eye(m), atol=1e-9)
    assert logdet == pytest.approx(np.linalg.slogdet(K)[1], rel=1e-10)


def test_tc_is_dc_with_rho_sqrt_lam():
    m, lam = 9, 0.85
    k = np.arange(m)
    tc = lam ** np.maximum(k[:, None], k[None, :])
    np.testing.assert_allclose(dense_dc(m, lam, np.sqrt(lam)), tc, rtol=1e-12)


def test_tap_precision_leaves_h0_and_gamma_free_and_is_block_per_channel():
    m, nc = 5, 2
    P, _ = reg.tap_precision(m, nc, 0.9, 0.3)
    assert P.shape == ((m + 1) * nc,) * 2
    np.testing.assert_array_equal(P[:nc], 0.0)            # H_0 rows
    np.testing.assert_array_equal(P[m * nc:], 0.0)        # Gamma rows
    # channel 0 and channel 1 never couple
    assert np.all(P[nc::nc, nc + 1::nc] == 0.0)
    np.testing.assert_allclose(P, P.T)


def _regression(seed=0, n=3000, m=8, noise=0.05):
    rng = np.random.default_rng(seed)
    e = rng.standard_normal(n)
    taps = 0.8 ** np.arange(m)
    u = np.convolve(e, taps)[:n] + 0.3 * 0.01 * np.cumsum(e) + noise * rng.standard_normal(n)
    return e, u, m


def test_negative_log_likelihood_matches_the_dense_restricted_likelihood():
    e, u, m = _regression(n=400, m=6)
    gram = dense_gram(e, u, m, 0.01)
    gamma, lam, rho = 3.0, 0.8, 0.4
    from ifir_ros.core.vrft.gram import regressor_rows
    phi, t = regressor_rows(e, m, 0.01)
    y = u[t]
    # profile sigma^2 out of the restricted likelihood with a flat prior on H_0 and Gamma
    P, logdet_k = reg.tap_precision(m, 1, lam, rho)
    A = phi.T @ phi + gamma * P
    S = y @ y - y @ phi @ np.linalg.solve(A, phi.T @ y)
    dof = len(y) - 2
    expected = dof * np.log(S) + np.linalg.slogdet(A)[1] - (m - 1) * np.log(gamma) + logdet_k
    assert reg.negative_log_likelihood(gram, gamma, lam, rho) == pytest.approx(expected, rel=1e-9)


def test_fit_prior_improves_the_likelihood_and_regularised_gram_is_map():
    e, u, m = _regression(m=30, noise=0.5)
    gram = dense_gram(e, u, m, 0.01)
    prior = reg.fit_prior(gram, 'tc')
    assert 0.0 < prior.lam < 1.0 and prior.gamma > 0.0
    start = reg.negative_log_likelihood(gram, 1e-3 * np.mean(np.diag(gram.R)), 0.5, np.sqrt(0.5))
    assert prior.neg_log_likelihood < start
    g2 = reg.regularized_gram(gram, prior)
    assert g2.R.shape == gram.R.shape
    assert np.linalg.eigvalsh(g2.R)[0] > 0
    theta = np.linalg.solve(g2.R, g2.b.T).T
    truth = np.concatenate([0.8 ** np.arange(m), [0.3]])
    plain = np.linalg.solve(gram.R, gram.b.T).T
    # the prior pulls the noisy least-squares taps towards the smooth truth
    assert np.linalg.norm(theta[0] - truth) < np.linalg.norm(plain[0] - truth)


def test_pack_taps_matches_the_synthesis_layout():
    rng = np.random.default_rng(1)
    H, G = rng.standard_normal((4, 3, 3)), rng.standard_normal((3, 3))
    np.testing.assert_array_equal(reg.pack_taps(H, G), pack_theta(H, G))


def test_bad_kind_and_order_name_their_field():
    g = Gram(R=np.eye(4), b=np.zeros((1, 4)), uu=np.ones(1), n=10, nc=1, m=3, ts=0.01)
    with pytest.raises(InputError, match='vrft.regularization'):
        reg.fit_prior(g, 'ss')
    g1 = Gram(R=np.eye(3), b=np.zeros((1, 3)), uu=np.ones(1), n=10, nc=1, m=2, ts=0.01)
    with pytest.raises(InputError, match='order'):
        reg.fit_prior(g1, 'tc')
