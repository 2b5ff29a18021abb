"""Tests of the passivity certificate: closed forms, rigour against brute force, tightness."""
import numpy as np
import pytest

from ifir_ros.core.errors import InputError
from ifir_ros.core.passivity.hermitian import (direct_hermitian, fir_hermitian, lam_min_3x3, local_minima,
                                     min_eig_grid)
from ifir_ros.core.passivity.certificate import certify, certify_detail, fir_lipschitz_bound


def brute_F(H, theta):
    """F(theta) by direct sums, (r, nc, nc)."""
    H = np.asarray(H, float)
    if H.ndim == 1:
        H = H[:, None, None]
    ph = np.exp(-1j * np.outer(theta, np.arange(len(H))))
    G = np.einsum('rk,kij->rij', ph, H)
    return G + np.conj(np.swapaxes(G, 1, 2))


def test_fir_hermitian_matches_direct_sum_and_derivative():
    rng = np.random.default_rng(0)
    H = rng.normal(size=(7, 2, 2))
    theta, F, dF = fir_hermitian(H, 64, derivative=True)
    np.testing.assert_allclose(F, brute_F(H, theta), atol=1e-12)
    h = 1e-6
    num = (brute_F(H, theta + h) - brute_F(H, theta - h)) / (2 * h)
    np.testing.assert_allclose(dF, num, atol=1e-7)


def test_fir_hermitian_folds_long_filters():
    h = np.random.default_rng(1).normal(size=40)
    theta, F = fir_hermitian(h, 8)          # 2n = 16 < m = 40: aliasing must be summed
    np.testing.assert_allclose(F[:, 0, 0], brute_F(h, theta)[:, 0, 0].real, atol=1e-12)


def test_closed_form_passive_siso():
    cert = certify([1.0, -0.5], 0.0)
    # F = 2(1 - 0.5 cos theta), minimum 1 at theta = 0.
    assert cert.certified
    assert cert.min_eig_F == pytest.approx(1.0, abs=1e-12)
    assert cert.theta_min == pytest.approx(0.0)
    assert 1.0 - 1e-6 < cert.bound <= 1.0


def test_closed_form_non_passive_siso():
    cert = certify([1.0, 1.2], 0.0)
    # F(pi) = 2(1 - 1.2) = -0.4.
    assert not cert.certified
    assert cert.min_eig_F == pytest.approx(-0.4, abs=1e-12)
    assert cert.theta_min == pytest.approx(np.pi)
    assert cert.bound <= -0.4


def narrow_dip_fir(M=50, m=400):
    """h with F >= 0 at theta = q pi / M but negative between two samples.

    F = c - a * Fejer-like bump centred half-way between samples q0 and q0 + 1, built from a
    windowed cosine series so its width is below the sample spacing.
    """
    theta0 = (10.5) * np.pi / M
    k = np.arange(1, m)
    w = np.exp(-0.5 * (k / (0.35 * m)) ** 2)            # smooth window -> narrow positive bump
    bump = lambda th: 2 * np.sum(w * np.cos(np.outer(th, k) - 0 * k) * np.cos(k * theta0)[None], axis=1)
    h = np.zeros(m)
    h[1:] = -w * np.cos(k * theta0)
    samples = np.linspace(0, np.pi, M + 1)
    peak = -bump(np.array([theta0]))[0]
    at_samples = -bump(samples)
    # choose h_0 so F = 2 h_0 + sum(...) is exactly +0.05 above zero at the worst sample.
    h[0] = 0.5 * (0.05 - at_samples.min())
    return h, samples, peak


def test_sampled_check_passes_but_dense_certificate_rejects():
    h, samples, _ = narrow_dip_fir()
    F_samples = brute_F(h, samples)[:, 0, 0].real
    assert F_samples.min() >= 0.049                       # Theorem 1's sampled check passes
    cert = certify(h, 0.0)
    assert not cert.certified and cert.min_eig_F < -0.1     # negative between the samples


@pytest.mark.parametrize('seed', range(4))
def test_bound_is_rigorous_on_random_firs(seed):
    rng = np.random.default_rng(seed)
    m = int(rng.integers(20, 300))
    h = rng.normal(size=m) * rng.uniform(0.8, 0.99) ** np.arange(m)
    h[0] += rng.uniform(-1, 3)
    for grid in (2 ** 10, 2 ** 13):
        cert = certify(h, 0.0, grid)
        true_min = min_eig_grid(h, 2 ** 21)[1].min()
        assert cert.bound <= true_min
        assert cert.min_eig_F >= true_min


def test_bound_is_tight_and_beats_first_order():
    k = np.arange(500)
    h = 0.3 * 0.99 ** k * np.cos(0.05 * k)
    h[0] = 0.0
    theta, lam = min_eig_grid(h, 2 ** 22)
    h[0] = 0.5 * (1e-3 - lam.min())                        # true min F = 1e-3
    cert = certify(h, 0.0)
    true_min = min_eig_grid(h, 2 ** 22)[1].min()
    assert true_min == pytest.approx(1e-3, abs=1e-9)
    # Tight: the bound loses at most the second-order remainder L2 Delta^2 / 8 at a smooth minimum.
    L2 = 2 * np.sum(k ** 2 * np.abs(h))
    remainder = L2 * (np.pi / 2 ** 16) ** 2 / 8
    assert cert.certified and true_min - remainder - 1e-6 <= cert.bound <= true_min
    assert remainder < 2e-4
    assert fir_lipschitz_bound(h) < cert.bound


@pytest.mark.parametrize('seed', range(3))
def test_mimo_certificate_vs_brute_force(seed):
    rng = np.random.default_rng(10 + seed)
    m = 60
    H = rng.normal(size=(m, 3, 3)) * 0.9 ** np.arange(m)[:, None, None]
    H[0] += rng.uniform(1, 4) * np.eye(3)
    cert = certify(H, np.eye(3), 2 ** 12)
    theta = np.linspace(0, np.pi, 2 ** 18 + 1)
    lam = np.linalg.eigvalsh(brute_F(H, theta))[:, 0]
    assert cert.min_eig_F == pytest.approx(lam[::2 ** 6].min(), abs=1e-10)
    assert cert.bound <= lam.min()
    assert cert.certified == (cert.bound >= 0)
    assert lam.min() - cert.bound < 0.05


def test_gamma_checks():
    H = [1.0 * np.eye(2), 0.1 * np.eye(2)]
    assert certify(H, np.eye(2)).certified
    assert not certify(H, [[1.0, 0.2], [0.0, 1.0]]).gamma_symmetric
    c = certify(H, [[1.0, 0.0], [0.0, -1e-3]])
    assert not c.certified and c.gamma_min_eig == pytest.approx(-1e-3)
    d = certify(H, np.eye(2)).to_dict()
    assert set(d) == {'certified', 'min_eig_F', 'bound', 'grid'} and d['grid'] == 2 ** 16


def test_local_minima_finds_interior_and_end_minima():
    theta = np.linspace(0, np.pi, 101)
    lam = np.cos(3 * theta) + 0.1 * theta
    idx = local_minima(theta, lam)
    expect = [i for i in range(101) if lam[i] <= lam[max(i - 1, 0) if i else 1]
              and lam[i] <= lam[min(i + 1, 100) if i < 100 else 99]]
    assert sorted(idx) == sorted(expect)
    assert lam[idx[0]] == lam[idx].min()


def test_bad_input_names_field():
    with pytest.raises(InputError, match='H'):
        certify(np.zeros((3, 2, 3)), np.eye(2))
    with pytest.raises(InputError, match='Gamma'):
        certify([1.0, 0.0], np.eye(2))
    with pytest.raises(InputError, match='grid'):
        certify([1.0], 0.0, grid=1)


def test_closed_form_3x3_smallest_eigenvalue_matches_lapack():
    rng = np.random.default_rng(7)
    A = rng.normal(size=(4000, 3, 3)) + 1j * rng.normal(size=(4000, 3, 3))
    A = A + np.conj(np.swapaxes(A, 1, 2))
    # Clustered spectra (double smallest, double largest, triple) in random unitary bases: the
    # hard cases of the trigonometric formula.
    Q = np.linalg.qr(rng.normal(size=(300, 3, 3)) + 1j * rng.normal(size=(300, 3, 3)))[0]
    spectra = np.array([[1.0, 1.0, 3.0], [-2.0, 5.0, 5.0], [0.7, 0.7, 0.7]])
    D = np.repeat(spectra, 100, axis=0) * (1 + 1e-9 * rng.normal(size=(300, 3)))
    B = np.einsum('rij,rj,rkj->rik', Q, D, np.conj(Q))
    F = np.concatenate([A, B, np.zeros((1, 3, 3)), np.diag([3.0, -1.0, 2.0])[None].astype(complex)])
    lam, err = lam_min_3x3(F)
    ref = np.linalg.eigvalsh(F)[:, 0]
    assert np.all(np.abs(lam - ref) <= err)
    assert lam[-1] == pytest.approx(-1.0, abs=1e-14) and lam[-2] == 0.0
    assert np.max(err / np.linalg.norm(F, axis=(1, 2)).clip(1e-300)) < 1e-5     # allowance is small


@pytest.mark.parametrize('seed', range(3))
def test_subdivided_bound_is_rigorous_and_tighter(seed):
    rng = np.random.default_rng(20 + seed)
    m = int(rng.integers(150, 400))
    h = rng.normal(size=m) * rng.uniform(0.97, 0.995) ** np.arange(m)
    theta, lam = min_eig_grid(h, 2 ** 22)
    h[0] -= 0.5 * (lam.min() - 2e-3)                        # true min F = 2e-3
    true_min = min_eig_grid(h, 2 ** 22)[1].min()
    plain = certify(h, 0.0, 2 ** 10, max_depth=0)
    fine = certify(h, 0.0, 2 ** 10)
    assert plain.bound < 0 <= fine.bound <= true_min             # subdivision certifies, rigorously
    assert fine.certified and fine.bound >= 0.25 * true_min               # and tight
    cert, failing = certify_detail(h - np.r_[2e-3, np.zeros(m - 1)], 0.0, 2 ** 10)
    assert not cert.certified and cert.bound <= true_min - 4e-3 and len(failing)


def test_subdivided_bound_mimo_rigorous():
    rng = np.random.default_rng(31)
    m = 80
    H = rng.normal(size=(m, 3, 3)) * 0.95 ** np.arange(m)[:, None, None]
    lam = np.linalg.eigvalsh(brute_F(H, np.linspace(0, np.pi, 2 ** 14 + 1)))[:, 0]
    H[0] -= 0.5 * (lam.min() - 1e-2) * np.eye(3)
    cert = certify(H, np.eye(3), 2 ** 10)
    theta = np.linspace(0, np.pi, 2 ** 16 + 1)
    true_min = np.linalg.eigvalsh(brute_F(H, theta))[:, 0].min()
    assert cert.certified and 0 <= cert.bound <= true_min
    assert certify(H, np.eye(3), 2 ** 10, max_depth=0).bound <= cert.bound


def test_direct_hermitian_matches_fft():
    rng = np.random.default_rng(2)
    H = rng.normal(size=(9, 2, 2))
    theta, F, dF = fir_hermitian(H, 32, derivative=True)
    Fd, dFd = direct_hermitian(H, theta)
    np.testing.assert_allclose(Fd, F, atol=1e-12)
    np.testing.assert_allclose(dFd, dF, atol=1e-11)
