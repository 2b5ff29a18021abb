"""Fejer lifts of F: nonnegative bumps, the exact eigenvalue shift, and the weight QP."""
import numpy as np
import pytest

from ifir_ros.core.synthesis.lift import LiftRows, bump_values, fejer_bumps, lift_weights
from ifir_ros.core.passivity.hermitian import fir_hermitian


def test_fejer_bump_equals_the_closed_form_kernel_pair_and_is_nonnegative():
    """b(theta) = K_N(theta - theta0) + K_N(theta + theta0), K_N(phi) = (sin(N phi/2)/sin(phi/2))^2 / N,
    evaluated independently of the coefficient rows; >= 0 everywhere, and the last row is b = 2."""
    m, theta0 = 40, 0.7
    C = fejer_bumps(m, [theta0], [40, 9])
    th = np.linspace(1e-3, np.pi - 1e-3, 4001)
    b = bump_values(C, th)

    def kernel(phi, n):
        return (np.sin(n * phi / 2) / np.sin(phi / 2)) ** 2 / n
    for col, n in enumerate([40, 9]):
        np.testing.assert_allclose(b[:, col], kernel(th - theta0, n) + kernel(th + theta0, n), atol=1e-9)
    np.testing.assert_allclose(b[:, -1], 2.0)
    assert b.min() >= -1e-12
    assert b[np.argmin(np.abs(th - theta0)), 0] == pytest.approx(40 + kernel(2 * theta0, 40), rel=1e-3)


def test_lifting_diagonal_coefficients_shifts_lambda_min_exactly():
    """Delta H_k = c_k I adds b(theta) I to F: lambda_min moves by exactly b (and every eigenvalue)."""
    rng = np.random.default_rng(3)
    m = 30
    H = 0.3 * rng.standard_normal((m, 3, 3))
    C = fejer_bumps(m, [0.4, 2.0], [m, m // 4])
    alpha = rng.uniform(0.0, 1.0, len(C))
    lifted = H + (C.T @ alpha)[:, None, None] * np.eye(3)
    th, F = fir_hermitian(H, 512)
    _, F2 = fir_hermitian(lifted, 512)
    shift = bump_values(C, th) @ alpha
    np.testing.assert_allclose(np.linalg.eigvalsh(F2), np.linalg.eigvalsh(F) + shift[:, None], atol=1e-10)


def test_lift_weights_meet_every_row_at_least_cost():
    """One uniform lift (b = 2) and cost 0.5 q alpha^2: the cheapest alpha lifts the deepest row
    exactly to the level (closed form), and an unused bump gets no weight."""
    lam = np.array([-0.3, -1.0, 0.2])
    thetas = np.array([0.1, 0.5, 2.0])
    C = fejer_bumps(8, [3.0], [8])                       # a bump far from the rows, then uniform
    Q = np.diag([1.0, 1.0])
    alpha = lift_weights(LiftRows(thetas, lam, 0.5), C, Q, np.zeros(2))
    b = bump_values(C, thetas)
    assert np.all(lam + b @ alpha >= 0.5 - 1e-9)
    assert alpha[1] == pytest.approx((0.5 + 1.0) / 2.0 - b[1, 0] * alpha[0] / 2.0, abs=1e-9)
    # Without the far bump the answer is the closed form alpha = (level - min lam) / 2.
    alpha_u = lift_weights(LiftRows(thetas, lam, 0.5), C[-1:], Q[:1, :1], np.zeros(1))
    assert alpha_u[0] == pytest.approx(0.75, abs=1e-9)
    assert 0.5 * alpha @ Q @ alpha <= 0.5 * alpha_u @ Q[:1, :1] @ alpha_u + 1e-12
