"""Passivity certificate of an iFIR controller (paper Section IV-B, Theorem 1).

The iFIR controller is passive when its integral part is (Gamma = Gamma' >= 0; the backward-Euler
integrator Ts/(1 - z^-1) has real part Ts/2 on the unit circle) and its FIR part is positive real:

    F(theta) = sum_k (H_k e^{-jk theta} + H_k' e^{jk theta}) >= 0   for all theta in [0, pi].

:func:`certify` decides the second condition rigorously from a dense grid (module doc of the bound
in :func:`interval_bound`), independently of whatever constraint set a solver saw.
"""
from dataclasses import dataclass

import numpy as np

from ifir_ros.core.errors import InputError
from ifir_ros.core.passivity.hermitian import as_fir_array, direct_hermitian, fir_hermitian, grid_intervals, lam_min, lam_min_lower, min_eig_grid

__all__ = ['Certificate', 'certify', 'certify_detail', 'interval_bound', 'fir_lipschitz_bound']

_GAMMA_SYM_RTOL = 1e-12
_SUBDIVIDE = 8               # children per failing interval
_SUBDIVIDE_DEPTH = 4         # levels: the remainder L2 delta^2 / 8 shrinks 8^(2 depth)-fold
_SUBDIVIDE_BUDGET = 2 ** 18  # sub-intervals evaluated in total (direct sums)


def _coef_norms(H):
    """||H_k||_2 for each k, (m,)."""
    if H.shape[1] == 1:
        return np.abs(H[:, 0, 0])
    return np.linalg.norm(H, ord=2, axis=(1, 2))


def interval_bound(H, theta, F, dF, lam0):
    """Rigorous lower bound of min over [0, pi] of lambda_min F(theta), from grid data.

    Math. Let Delta be the grid step and L2 = 2 sum_k k^2 ||H_k||_2, a bound on ||F''(theta)||_2
    for every theta. For theta = theta_q + d with 0 <= d <= Delta/2, Taylor's theorem with
    integral remainder gives F(theta) = F_q + d F'_q + R with ||R||_2 <= L2 d^2 / 2
    <= L2 Delta^2 / 8. Weyl's inequality: lambda_min F(theta) >= lambda_min(F_q + d F'_q) - ||R||_2.
    The function d -> lambda_min(F_q + d F'_q) = min_{|v|=1} v^H (F_q + d F'_q) v is a minimum of
    affine functions, hence concave, so on [0, Delta/2] its minimum is at an end point:
    min(lambda_min F_q, lambda_min(F_q + Delta/2 F'_q)). The half interval to the left of
    theta_{q+1} is handled the same way with -Delta/2. (SISO: the tangent line's minimum is at an
    end.) Every theta in [0, pi] lies in such a half interval, so the minimum of these
    end-point values minus L2 Delta^2/8 is a lower bound. To save eigenvalue work, the end
    values lambda_min(F_q +- Delta/2 F'_q) are first bounded below by Weyl's inequality,
    lambda_min F_q - Delta/2 ||F'_q||_F, and computed exactly only where that cheap bound
    is not already above the current exact minimum. A floating-point allowance (FFT and
    eigenvalue round-off, far below any useful margin) is subtracted at the end.

    Parameters
    ----------
    H : (m, nc, nc) ndarray.
    theta : (n+1,) ndarray [rad]. Uniform grid on [0, pi].
    F, dF : (n+1, nc, nc) ndarray. From :func:`fir_hermitian` with ``derivative=True``.
    lam0 : (n+1,) ndarray. lambda_min F on the grid.

    Returns
    -------
    float
    """
    delta = theta[1] - theta[0]
    k = np.arange(H.shape[0], dtype=float)
    norms = _coef_norms(H)
    L2 = 2.0 * np.sum(k ** 2 * norms)
    half = 0.5 * delta
    # End values at theta_q + half (q < n) and theta_q - half (q > 0), by stack index.
    lam0 = lam_min_lower(F) if F.shape[1] == 3 else lam0
    best = float(np.min(lam0))
    for sl, d in ((slice(0, -1), +half), (slice(1, None), -half)):
        # Each entry is a lower bound of lambda_min(F_q + d F'_q): cheap (Weyl) or exact.
        ends = lam0[sl] - half * np.sqrt(np.sum(np.abs(dF[sl]) ** 2, axis=(1, 2)))
        need = np.flatnonzero(ends < best)
        if len(need):
            q = np.arange(len(theta))[sl][need]
            ends[need] = lam_min_lower(F[q] + d * dF[q])
        best = min(best, float(np.min(ends)))
    fp = _roundoff_allowance(H, delta, len(theta))
    return best - L2 * delta ** 2 / 8.0 - fp


def _roundoff_allowance(H, delta, n_points):
    """Generous bound on the floating-point error of the grid values used by the bound."""
    u = np.finfo(float).eps
    k = np.arange(H.shape[0], dtype=float)
    fro = np.sqrt(np.sum(H ** 2, axis=(1, 2)))
    scale = 2.0 * np.sum((1.0 + k * delta) * fro)
    return 64.0 * u * np.log2(max(2 * n_points, 2)) * H.shape[1] * scale


def fir_lipschitz_bound(H, n_grid=2 ** 16):
    """First-order bound (the paper's proof): min_grid lambda_min F - L1 Delta / 2,
    L1 = 2 sum_k k ||H_k||_2. Rigorous but loose; kept for comparison."""
    H = as_fir_array(H)
    theta, lam = min_eig_grid(H, n_grid)
    k = np.arange(H.shape[0], dtype=float)
    L1 = 2.0 * np.sum(k * _coef_norms(H))
    return float(np.min(lam) - L1 * (theta[1] - theta[0]) / 2.0)


@dataclass(frozen=True)
class Certificate:
    """Outcome of the passivity check of an iFIR controller.

    Attributes
    ----------
    certified : bool. Gamma symmetric, Gamma >= 0 and bound >= 0.
    min_eig_F : float. min over the grid of lambda_min F(theta).
    bound : float. Rigorous lower bound of min over all theta in [0, pi] of lambda_min F(theta).
    grid : int. Number of grid intervals on [0, pi].
    gamma_min_eig : float. Smallest eigenvalue of (Gamma + Gamma')/2.
    gamma_symmetric : bool. max|Gamma - Gamma'| <= 1e-12 max(1, max|Gamma|).
    theta_min : float. Grid angle of min_eig_F [rad].
    """

    certified: bool
    min_eig_F: float
    bound: float
    grid: int
    gamma_min_eig: float
    gamma_symmetric: bool
    theta_min: float

    def to_dict(self):
        """The controller file's ``passivity`` block (docs/interfaces.md keys)."""
        return {'certified': bool(self.certified), 'min_eig_F': float(self.min_eig_F),
                'bound': float(self.bound), 'grid': int(self.grid)}


def certify(H, Gamma, grid=2 ** 16, max_depth=_SUBDIVIDE_DEPTH):
    """Passivity certificate of the iFIR controller (H, Gamma).

    The second-order bound of :func:`interval_bound` is evaluated per grid interval; intervals
    whose bound is below half the grid minimum (or below 0) are subdivided ``_SUBDIVIDE``-fold,
    with F and F' evaluated exactly at the sub-points by direct sums, until their bound clears
    that level or ``max_depth`` is reached. Every leaf bound is rigorous, so their minimum is.

    Parameters
    ----------
    H : (m,) or (m, nc, nc) array_like. FIR coefficients.
    Gamma : (nc, nc) array_like or scalar. Integral gain.
    grid : int. Number of grid intervals on [0, pi] (>= 2; 2**16 by default).
    max_depth : int >= 0. Subdivision levels of failing intervals (0: grid bound only).

    Returns
    -------
    Certificate
    """
    return certify_detail(H, Gamma, grid, max_depth)[0]


def certify_detail(H, Gamma, grid=2 ** 16, max_depth=_SUBDIVIDE_DEPTH):
    """:func:`certify` plus the angles where the bound still fails.

    Returns
    -------
    cert : Certificate
    failing : (r,) ndarray [rad]. Centres of the leaf intervals whose bound is < 0 (empty when
        certified on F); the synthesis adds cuts there.
    """
    H = as_fir_array(H)
    nc = H.shape[1]
    G = np.atleast_2d(np.asarray(Gamma, dtype=float))
    if G.shape != (nc, nc) or not np.all(np.isfinite(G)):
        raise InputError('Gamma', f'expected finite ({nc}, {nc}), got shape {G.shape}')
    n = grid_intervals(grid)
    if int(max_depth) != max_depth or max_depth < 0:
        raise InputError('max_depth', 'must be an integer >= 0')
    asym = float(np.max(np.abs(G - G.T)))
    symmetric = asym <= _GAMMA_SYM_RTOL * max(1.0, float(np.max(np.abs(G))))
    g_min = float(np.linalg.eigvalsh(0.5 * (G + G.T))[0])
    theta, F, dF = fir_hermitian(H, n, derivative=True)
    lam0 = lam_min(F)
    i_min = int(np.argmin(lam0))
    grid_min = float(lam0[i_min])
    if grid_min <= 0 or max_depth == 0:
        bound = interval_bound(H, theta, F, dF, lam0)
        failing = theta[[i_min]] if bound < 0 else np.zeros(0)
    else:
        bound, failing = _subdivided_bound(H, theta, F, dF, 0.5 * grid_min, int(max_depth))
    ok = bool(symmetric and g_min >= 0.0 and bound >= 0.0)
    cert = Certificate(certified=ok, min_eig_F=grid_min, bound=float(bound), grid=n,
                       gamma_min_eig=g_min, gamma_symmetric=bool(symmetric),
                       theta_min=float(theta[i_min]))
    return cert, failing

@dataclass(frozen=True)
class _PointValues:
    """F, F' and a lower bound of lambda_min F at a set of angles (the ends of intervals).

    Attributes
    ----------
    F, dF : (r, nc, nc) ndarray.
    lam : (r,) ndarray. A lower bound of lambda_min F (:func:`lam_min_lower`).
    """

    F: np.ndarray
    dF: np.ndarray
    lam: np.ndarray

    def at(self, idx):
        """The values at the angles ``idx`` (an index array or a slice)."""
        return _PointValues(self.F[idx], self.dF[idx], self.lam[idx])


def _pair_bounds(left, right, delta, L2, target):
    """Second-order lower bound on each interval [a, b] of width ``delta`` (see interval_bound),
    from the :class:`_PointValues` at its left ends a and its right ends b.

    The tangent end values lambda_min(F_a + delta/2 F'_a) and lambda_min(F_b - delta/2 F'_b) are
    bounded cheaply by Weyl (lambda_min F - delta/2 ||F'||_F) and computed exactly only where the
    cheap bound would put the interval below ``target``.
    """
    half = 0.5 * delta
    rem = L2 * delta ** 2 / 8.0
    low = np.minimum(left.lam, right.lam)
    for end, d in ((left, half), (right, -half)):
        ends = end.lam - half * np.sqrt(np.sum(np.abs(end.dF) ** 2, axis=(1, 2)))
        need = np.flatnonzero(ends - rem < target)
        if len(need):
            ends[need] = lam_min_lower(end.F[need] + d * end.dF[need])
        low = np.minimum(low, ends)
    return low - rem


def _subdivided_bound(H, theta, F, dF, target, max_depth):
    """min over leaf intervals of their rigorous bounds, subdividing those below ``target``.

    Returns (bound, failing angles). The grid values use the FFT allowance, the sub-point values
    the direct-sum allowance; each interval's final bound is the larger of its own bound and the
    minimum of its children's (both are rigorous).
    """
    m = H.shape[0]
    k = np.arange(m, dtype=float)
    L2 = 2.0 * np.sum(k ** 2 * _coef_norms(H))
    delta = theta[1] - theta[0]
    grid = _PointValues(F, dF, lam_min_lower(F))
    fp_grid = _roundoff_allowance(H, delta, len(theta))
    fp_direct = _direct_allowance(H)
    b = _pair_bounds(grid.at(slice(None, -1)), grid.at(slice(1, None)), delta, L2, target + fp_grid)
    b -= fp_grid
    left = theta[:-1]
    leaves, failing = [], []
    budget = _SUBDIVIDE_BUDGET
    for _ in range(max_depth):
        bad = np.flatnonzero(b < target)
        if not len(bad) or len(bad) * _SUBDIVIDE > budget:
            break
        budget -= len(bad) * _SUBDIVIDE
        leaves.append(np.delete(b, bad))
        a0, parent = left[bad], b[bad]
        delta /= _SUBDIVIDE
        pts = (a0[:, None] + delta * np.arange(_SUBDIVIDE + 1)[None, :]).ravel()
        Fp, dFp = direct_hermitian(H, pts)
        sub = _PointValues(Fp, dFp, lam_min_lower(Fp))
        i0 = (np.arange(len(bad))[:, None] * (_SUBDIVIDE + 1) + np.arange(_SUBDIVIDE)[None, :]).ravel()
        child = _pair_bounds(sub.at(i0), sub.at(i0 + 1), delta, L2, target + fp_direct) - fp_direct
        child = child.reshape(len(bad), _SUBDIVIDE)
        # A parent whose own bound beats all its children's stays a leaf with its own bound.
        keep = parent >= child.min(axis=1)
        leaves.append(parent[keep])
        failing.append(a0[keep & (parent < 0)] + 0.5 * delta * _SUBDIVIDE)
        b = child[~keep].ravel()
        left = (a0[~keep, None] + delta * np.arange(_SUBDIVIDE)[None, :]).ravel()
    leaves.append(b)
    failing.append(left[b < 0] + 0.5 * delta)
    return float(np.min(np.concatenate(leaves))), np.concatenate(failing)


def _direct_allowance(H):
    """Floating-point allowance of direct-sum values: the running-product phase of term k carries
    a relative error <= 3 k u <= 3 m u, and the m-term sums <= m u sum |terms| (derivative terms
    weighted by the step); 8 (m + 8)(pi + 1) u per unit of scale covers both with room."""
    u = np.finfo(float).eps
    m = H.shape[0]
    k = np.arange(m, dtype=float)
    fro = np.sqrt(np.sum(H ** 2, axis=(1, 2)))
    scale = 2.0 * np.sum((1.0 + k) * fro)
    return 8.0 * u * (m + 8) * (np.pi + 1.0) * H.shape[1] * scale
