"""Where lambda_min F(theta) dips between grid angles: search grids, dips, Newton refinement.

Sampled constraints say nothing between their samples; these helpers find how low lambda_min F
goes there. :func:`find_dips` scans a fine FFT grid and refines each low local minimum by
safeguarded Newton steps on the exact F (:func:`newton_refine`); :func:`inter_grid_fall` bounds
how far F can fall between two grid angles; :func:`sample_violations` lists Theorem 1's samples
q pi / M that miss eps.
"""
import numpy as np

from ifir_ros.core.passivity.hermitian import fir_hermitian, lam_min, local_minima

__all__ = ['coefficient_scale', 'search_intervals', 'power_of_two_at_least', 'find_dips', 'newton_refine',
           'inter_grid_fall', 'sample_violations']

_NEWTON_STEPS = 4              # safeguarded Newton steps refining each search-grid minimum


def coefficient_scale(H):
    """Size of F's coefficients, 2 sum_k ||H_k||_F: the scale of round-off in F."""
    return 2.0 * float(np.sum(np.sqrt(np.sum(H ** 2, axis=(1, 2))))) + 1e-300


def search_intervals(m, options):
    """Intervals of the search grid between Theorem 1's samples: the power of two >= search_factor * m."""
    return max(power_of_two_at_least(options.search_factor * m), 2 * options.grid_M)


def power_of_two_at_least(n):
    return int(2 ** np.ceil(np.log2(n)))


def find_dips(H, eps, n_search, tol, cap):
    """Angles where lambda_min F(theta) < eps - tol, the worst ``cap`` local minima first.

    A grid minimum above eps can hide a dip below it: within half a step h/2 of the grid
    point, F can fall by up to about L2 h^2 / 8 (L2 = 2 sum k^2 ||H_k||, as in the
    certificate), so every local minimum below eps + that slack is refined on the exact F.

    Returns
    -------
    angles : (r,) ndarray [rad]. F : (r, nc, nc) ndarray at those angles.
    """
    th, F = fir_hermitian(H, n_search)
    lam = lam_min(F)
    slack = inter_grid_fall(H, th[1] - th[0])
    idx = local_minima(th, lam)
    idx = idx[lam[idx] < eps + slack][:4 * cap]
    if not len(idx):
        return np.zeros(0), np.zeros((0,) + H.shape[1:])
    angles, la, Fa = newton_refine(H, th[np.maximum(idx - 1, 0)], th[np.minimum(idx + 1, len(th) - 1)])
    keep = np.flatnonzero(la < eps - tol)
    keep = keep[np.argsort(la[keep], kind='stable')][:cap]
    return angles[keep], Fa[keep]


def _lam_derivatives(H, thetas):
    """lambda_min F, its first and second derivative in theta, and F, at each angle.

    The phases e^{-jk theta} come from a running product along k (one complex multiply per
    term, error O(k u): fine for locating minima; the certificate uses exact direct sums).
    Derivatives of the smallest eigenvalue (simple, eigenvector v_0): lambda' = v_0^H F' v_0,
    lambda'' = v_0^H F'' v_0 + 2 sum_{j>0} |v_j^H F' v_0|^2 / (lambda_0 - lambda_j).

    Returns
    -------
    lam, dlam, d2lam : (r,) ndarray. F : (r, nc, nc) ndarray.
    """
    m, nc, _ = H.shape
    k = np.arange(m, dtype=float)
    ph = np.empty((len(thetas), m), complex)
    ph[:, 0] = 1.0
    ph[:, 1:] = np.exp(-1j * thetas)[:, None]
    ph = np.cumprod(ph, axis=1)
    Hf = H.reshape(m, nc * nc)
    G = (ph @ np.stack([Hf, -1j * k[:, None] * Hf, -(k ** 2)[:, None] * Hf], axis=1).reshape(m, -1))
    G = G.reshape(len(thetas), 3, nc, nc)
    F, F1, F2 = (G[:, i] + np.conj(np.swapaxes(G[:, i], 1, 2)) for i in range(3))
    if nc == 1:
        return F[:, 0, 0].real, F1[:, 0, 0].real, F2[:, 0, 0].real, F.real
    w, V = np.linalg.eigh(F)
    v0 = V[:, :, 0]
    a1 = np.einsum('ri,rij,rjk->rk', np.conj(v0), F1, V)          # v_0^H F' v_j
    gap = np.minimum(w[:, :1] - w[:, 1:], -1e-300)
    d2 = np.einsum('ri,rij,rj->r', np.conj(v0), F2, v0).real + 2.0 * np.sum(np.abs(a1[:, 1:]) ** 2 / gap, axis=1)
    return w[:, 0], a1[:, 0].real, d2, F


def newton_refine(H, lo, hi, steps=_NEWTON_STEPS):
    """Safeguarded Newton minimisation of lambda_min F(theta) inside each bracket [lo_i, hi_i].

    Vectorised over brackets; a step is taken only where the curvature is positive and is
    clipped to the bracket; the best point seen is returned.

    Parameters
    ----------
    H : (m, nc, nc) ndarray.
    lo, hi : (r,) ndarray [rad]. Brackets, each around one search-grid minimum.

    Returns
    -------
    theta : (r,) ndarray [rad]. lam : (r,) ndarray. F : (r, nc, nc) ndarray at theta.
    """
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    t = 0.5 * (lo + hi)
    best_t, best_l, best_F = t, None, None
    for _ in range(steps + 1):
        lam, d1, d2, F = _lam_derivatives(H, t)
        if best_l is None:
            best_t, best_l, best_F = t.copy(), lam, F
        else:
            better = lam < best_l
            best_t = np.where(better, t, best_t)
            best_l = np.where(better, lam, best_l)
            best_F = np.where(better[:, None, None], F, best_F)
        step = np.where(d2 > 0, -d1 / np.where(d2 > 0, d2, 1.0), np.sign(-d1) * (hi - lo) / 4)
        t = np.clip(t + step, lo, hi)
    return best_t, best_l, best_F


def inter_grid_fall(H, h):
    """How far F can fall within h/2 of a grid angle: L2 h^2 / 8, L2 = 2 sum_k k^2 ||H_k||_2 (a
    bound on ||F''||, as in the certificate)."""
    k = np.arange(H.shape[0], dtype=float)
    return 2.0 * float(np.sum(k ** 2 * np.linalg.norm(H, ord=2, axis=(1, 2)))) * h ** 2 / 8.0


def sample_violations(H, options):
    """Theorem 1's angles q pi / M where lambda_min F < eps: (angles, lambda).

    To 1e-7 eps (plus F's round-off), above the interior-point method's residuals where the
    samples are its LMIs (~1e-8 of the levels' norm) and within what the tests hold it to (1e-6).
    """
    th, F = fir_hermitian(H, options.grid_M)
    lam = lam_min(F)
    bad = np.flatnonzero(lam < options.eps * (1.0 - 1e-7) - 1e-12 * coefficient_scale(H))
    return th[bad], lam[bad]
