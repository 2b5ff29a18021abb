"""Exact repair of a nearly passive FIR part by nonnegative trigonometric lifts of F.

Adding Delta H_k = c_k I (c real, k < m) to the FIR coefficients adds b(theta) I to
F(theta) = sum_k H_k e^{-jk theta} + H_k' e^{jk theta}, with b(theta) = 2 sum_k c_k cos(k theta),
and since the added term is a multiple of I,

    lambda_min(F(theta) + b(theta) I) = lambda_min F(theta) + b(theta)      exactly.

A Fejer kernel K_N(phi) = sum_{|k|<N} (1 - |k|/N) e^{jk phi} = (sin(N phi/2) / sin(phi/2))^2 / N
is a squared modulus, so the bump b = K_N(theta - theta_0) + K_N(theta + theta_0) (real
coefficients c_0 = 1, c_k = 2 (1 - k/N) cos(k theta_0)) is >= 0 on all of [0, pi]: a weighted sum
of bumps with weights alpha >= 0 can only raise F. Which weights bring lambda_min F up to a
level on a dense grid at the least increase of a quadratic cost is a small QP in alpha, with
rows that are exact (no linearisation of the eigenvalue), one per grid angle below the level.

The FIR's order m bounds the narrowest bump (N <= m: main lobe +-2 pi / m). The synthesis uses
this after a failed certificate (:mod:`.interior_point`): it costs one QP with tens of variables,
where removing the same dips with more LMIs costs a further interior-point solve.
"""
from dataclasses import dataclass

import numpy as np

from ifir_ros.core.synthesis.qp import QP, solve_qp

__all__ = ['LiftRows', 'fejer_bumps', 'bump_values', 'lift_weights']


@dataclass(frozen=True)
class LiftRows:
    """The rows of a lift QP: angles where lambda_min F must reach a level.

    Attributes
    ----------
    thetas : (r,) ndarray [rad]. The angles (only those below their level need be given).
    lam : (r,) ndarray. lambda_min F at ``thetas``.
    level : float or (r,) ndarray. The level each angle must reach.
    """

    thetas: np.ndarray
    lam: np.ndarray
    level: object


def fejer_bumps(m, centres, widths):
    """Coefficient rows c (b(theta) = 2 sum_k c_k cos k theta >= 0), the uniform lift last.

    Parameters
    ----------
    m : int. FIR order (c has m entries).
    centres : (r,) array_like [rad]. theta_0 of the bumps.
    widths : iterable of int. Kernel orders N (2 <= N <= m) used at every centre.

    Returns
    -------
    C : (r * len(widths) + 1, m) ndarray. The last row (c = e_0, b = 2) lifts F uniformly.
    """
    k = np.arange(m)
    rows = []
    for theta0 in np.asarray(centres, float):
        for n in widths:
            c = np.where(k < n, 2.0 * (1.0 - k / n) * np.cos(k * theta0), 0.0)
            c[0] = 1.0
            rows.append(c)
    uniform = np.zeros(m)
    uniform[0] = 1.0
    rows.append(uniform)
    return np.array(rows)


def bump_values(C, thetas):
    """b_i(theta_j) = 2 sum_k C[i, k] cos(k theta_j): (len(thetas), len(C))."""
    m = C.shape[1]
    return 2.0 * np.cos(np.outer(np.asarray(thetas, float), np.arange(m))) @ C.T


def lift_weights(rows, C, Q, f, coef_bounds=None, tol=1e-9):
    """Weights alpha >= 0 minimising 0.5 alpha'Q alpha + f'alpha subject to
    lam_j + sum_i alpha_i b_i(theta_j) >= level_j at every row j of ``rows``
    (and lo_k <= (C' alpha)_k <= hi_k where ``coef_bounds`` = (lo, hi) is given).

    Parameters
    ----------
    rows : LiftRows. Angles theta_j, lambda_min F there, and the levels to reach.
    C : (nb, m) ndarray. Bump coefficients (:func:`fejer_bumps`).
    Q, f : (nb, nb), (nb,) ndarray. The cost's quadratic model in alpha (Q positive definite).
    coef_bounds : ((m,), (m,)) ndarray, optional. Room for the added coefficients c_k (the
        controller's box bounds less its own diagonal entries); +-inf where there is none.
    tol : float. DAQP's tolerance.

    Returns
    -------
    alpha : (nb,) ndarray, or None if the QP solver failed.
    """
    lam = rows.lam
    B = bump_values(C, rows.thetas)
    nb = len(C)
    # Bumps at nearby centres are nearly collinear: a relative ridge keeps Q definite for DAQP.
    Q = Q + 1e-10 * max(float(np.trace(Q)) / nb, 1e-300) * np.eye(nb)
    A, lo, hi = B, rows.level - np.asarray(lam, float), np.full(len(lam), np.inf)
    if coef_bounds is not None:
        clo, chi = (np.asarray(v, float) for v in coef_bounds)
        room = np.flatnonzero(np.isfinite(clo) | np.isfinite(chi))
        A, lo, hi = np.vstack([A, C.T[room]]), np.concatenate([lo, clo[room]]), np.concatenate([hi, chi[room]])
    qp = QP(Q, f, A, lo, hi, np.zeros(nb), np.full(nb, np.inf))
    res = solve_qp(qp, 'daqp', tol=tol)
    if not res.ok:
        return None
    return np.maximum(res.x, 0.0)
