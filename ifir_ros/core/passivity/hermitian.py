"""F(theta) of an FIR filter and the smallest eigenvalue of its Hermitian values.

F(theta) = sum_k (H_k e^{-jk theta} + H_k' e^{jk theta}) is evaluated on uniform grids by one real
FFT (:func:`fir_hermitian`) or at arbitrary angles by direct sums (:func:`direct_hermitian`);
:func:`lam_min` takes lambda_min of a stack (closed form for 3x3). The passivity certificate
(:mod:`.passivity`) and the synthesis build on these.
"""
import numpy as np

from ifir_ros.core.errors import InputError

__all__ = ['as_fir_array', 'grid_intervals', 'fir_hermitian', 'direct_hermitian', 'lam_min',
           'lam_min_lower', 'lam_min_3x3', 'min_eig_grid', 'local_minima', 'refine_minima']

_DIRECT_CHUNK = 2048         # angles per direct-sum block (bounds memory at r x m)

def as_fir_array(H):
    """FIR coefficients as an (m, nc, nc) float array; (m,) is read as SISO."""
    H = np.asarray(H, dtype=float)
    if H.ndim == 1:
        H = H[:, None, None]
    if H.ndim != 3 or H.shape[1] != H.shape[2] or H.shape[0] < 1:
        raise InputError('H', f'expected shape (m,) or (m, nc, nc), got {H.shape}')
    if not np.all(np.isfinite(H)):
        raise InputError('H', 'contains NaN or inf')
    return H


def grid_intervals(n_grid):
    if int(n_grid) != n_grid or n_grid < 2:
        raise InputError('grid', f'must be an integer >= 2, got {n_grid}')
    return int(n_grid)


def _folded_rfft(X, length):
    """rfft along axis 0 of length ``length``; rows beyond ``length`` are folded (aliased)
    rather than truncated, because e^{-jk theta_q} is periodic in k with period ``length``."""
    m = X.shape[0]
    if m > length:
        pad = (-m) % length
        X = np.concatenate([X, np.zeros((pad,) + X.shape[1:])]).reshape((-1, length) + X.shape[1:])
        X = X.sum(axis=0)
    return np.fft.rfft(X, n=length, axis=0)


def _hermitian_part(G):
    if G.shape[1] == 1:
        return 2.0 * G.real                      # SISO: F is real
    return G + np.conj(np.swapaxes(G, 1, 2))


def fir_hermitian(H, n_grid, derivative=False):
    """F(theta) (and dF/dtheta) on theta = linspace(0, pi, n_grid + 1) by one real FFT.

    With theta_q = pi q / n, sum_k H_k e^{-jk theta_q} is the length-2n DFT of H at bin q.

    Parameters
    ----------
    H : (m,) or (m, nc, nc) array_like. FIR coefficients H_k.
    n_grid : int. Number of intervals n (n + 1 points including 0 and pi).
    derivative : bool. Also return dF/dtheta.

    Returns
    -------
    theta : (n+1,) ndarray [rad].
    F : (n+1, nc, nc) ndarray. Real for nc == 1, complex Hermitian otherwise.
    dF : (n+1, nc, nc) ndarray, only when ``derivative``. dF/dtheta [1/rad].
    """
    H = as_fir_array(H)
    n = grid_intervals(n_grid)
    theta = np.linspace(0.0, np.pi, n + 1)
    F = _hermitian_part(_folded_rfft(H, 2 * n))
    if not derivative:
        return theta, F
    k = np.arange(H.shape[0], dtype=float)[:, None, None]
    dG = -1j * _folded_rfft(k * H, 2 * n)      # d/dtheta e^{-jk theta} = -jk e^{-jk theta}
    return theta, F, _hermitian_part(dG)


def lam_min(F):
    """Smallest eigenvalue of each Hermitian matrix in a (N, nc, nc) stack (closed form for 3x3)."""
    if F.shape[1] == 1:
        return np.real(F[:, 0, 0]).copy()
    if F.shape[1] == 3:
        return lam_min_3x3(F)[0]
    return np.linalg.eigvalsh(F)[:, 0]


def lam_min_lower(F):
    """Rigorous-in-practice lower bounds of lambda_min for a (N, nc, nc) Hermitian stack, (N,).

    SISO and LAPACK (nc != 3) values are returned as they are (their round-off is covered by
    the certificate's round-off allowance); the closed-form 3x3 values minus their own allowance.
    """
    if F.shape[1] == 3:
        lam, err = lam_min_3x3(F)
        return lam - err
    return lam_min(F)


def lam_min_3x3(F):
    """Smallest eigenvalue of each 3x3 Hermitian matrix by the trigonometric (Cardano) method.

    With q = tr(A)/3, B = A - qI, p = sqrt(||B||_F^2 / 6) and r = det(B) / (2 p^3) in [-1, 1],
    the eigenvalues are q + 2p cos(phi + 2 pi j / 3), phi = acos(r) / 3, and the smallest is j = 1.

    Floating-point allowance. q, B, p and det(B) are computed with errors of a few u ||A||_F
    (u the unit round-off), and lambda_min is 1-Lipschitz in A (Weyl), so the smooth part of the
    error is bounded by c1 u ||A||_F. Where the two smallest eigenvalues coincide (r -> 1) the map
    r -> lambda has a square-root singularity: an error |dr| <= c u in r moves lambda by at most
    0.82 p sqrt(c u). The returned allowance is 2^10 u ||A||_F + 16 sqrt(u) p, far above both
    terms (test_passivity compares with LAPACK's eigvalsh on random and clustered matrices).

    Parameters
    ----------
    F : (N, 3, 3) complex or real ndarray, Hermitian.

    Returns
    -------
    lam : (N,) ndarray. lambda_min.
    err : (N,) ndarray. Allowance: |lam - true lambda_min| <= err.
    """
    a00, a11, a22 = F[:, 0, 0].real, F[:, 1, 1].real, F[:, 2, 2].real
    a01, a02, a12 = F[:, 0, 1], F[:, 0, 2], F[:, 1, 2]
    q = (a00 + a11 + a22) / 3.0
    b00, b11, b22 = a00 - q, a11 - q, a22 - q
    off = np.abs(a01) ** 2 + np.abs(a02) ** 2 + np.abs(a12) ** 2
    p2 = (b00 ** 2 + b11 ** 2 + b22 ** 2 + 2.0 * off) / 6.0
    p = np.sqrt(p2)
    det = (b00 * b11 * b22 + 2.0 * np.real(a01 * a12 * np.conj(a02))
           - b00 * np.abs(a12) ** 2 - b11 * np.abs(a02) ** 2 - b22 * np.abs(a01) ** 2)
    safe = p > 0
    r = np.where(safe, det / (2.0 * np.where(safe, p, 1.0) ** 3), 0.0)
    phi = np.arccos(np.clip(r, -1.0, 1.0)) / 3.0
    lam = q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)
    u = np.finfo(float).eps
    norm_f = np.sqrt(a00 ** 2 + a11 ** 2 + a22 ** 2 + 2.0 * off)
    return lam, 1024.0 * u * norm_f + 16.0 * np.sqrt(u) * p


def min_eig_grid(H, n_grid):
    """theta (n+1,) and lambda_min(F(theta)) (n+1,) on the grid (no inter-grid bound)."""
    theta, F = fir_hermitian(H, n_grid)
    return theta, lam_min(F)


def local_minima(theta, lam):
    """Indices of the grid's local minima of ``lam``, most negative first.

    F is even and 2 pi periodic, so theta = 0 and theta = pi are interior points of the circle:
    an end point is a local minimum when its single neighbour is not lower.

    Parameters
    ----------
    theta : (n+1,) ndarray [rad]. Only its length is used.
    lam : (n+1,) ndarray. Values on the grid.

    Returns
    -------
    (r,) int ndarray.
    """
    lam = np.asarray(lam, float)
    if len(lam) != len(theta) or len(lam) < 2:
        raise InputError('lam', 'must have the length of theta (>= 2)')
    left = np.concatenate([[np.inf], lam[:-1]])
    right = np.concatenate([lam[1:], [np.inf]])
    left[0], right[-1] = lam[1], lam[-2]            # mirror symmetry at 0 and pi
    idx = np.flatnonzero((lam <= left) & (lam < right) | (lam < left) & (lam <= right))
    return idx[np.argsort(lam[idx], kind='stable')]


def refine_minima(theta, lam, idx):
    """Parabolic refinement of grid minima: the vertex of the parabola through three neighbours.

    Returns (r,) angles in [0, pi]; ends stay at 0 or pi (F is even there, so they are exact
    stationary points).
    """
    theta = np.asarray(theta, float)
    idx = np.asarray(idx, int)
    out = theta[idx].copy()
    inner = (idx > 0) & (idx < len(theta) - 1)
    i = idx[inner]
    a, b, c = lam[i - 1], lam[i], lam[i + 1]
    den = a - 2 * b + c
    h = theta[1] - theta[0]
    step = np.where(den > 0, 0.5 * (a - c) / np.where(den > 0, den, 1.0), 0.0)
    out[inner] = theta[i] + h * np.clip(step, -0.5, 0.5)
    return out


def direct_hermitian(H, thetas, derivative=True):
    """F(theta) and dF/dtheta at arbitrary angles by direct sums, O(m nc^2) per angle.

    Parameters
    ----------
    H : (m, nc, nc) ndarray.
    thetas : (r,) ndarray [rad].
    derivative : bool.

    Returns
    -------
    F : (r, nc, nc) ndarray (real for nc == 1). dF : same, only when ``derivative``.
    """
    H = as_fir_array(H)
    m, nc, _ = H.shape
    k = np.arange(m, dtype=float)
    Hf = H.reshape(m, nc * nc)
    Fs, dFs = [], []
    for lo in range(0, len(thetas), _DIRECT_CHUNK):
        ph = _phases(thetas[lo:lo + _DIRECT_CHUNK], m)                          # (r, m)
        Fs.append(_hermitian_part((ph @ Hf).reshape(-1, nc, nc)))
        if derivative:
            dFs.append(_hermitian_part((-1j * (ph * k) @ Hf).reshape(-1, nc, nc)))
    empty = np.zeros((0, nc, nc))
    F = np.concatenate(Fs) if Fs else empty
    if not derivative:
        return F
    return F, (np.concatenate(dFs) if dFs else empty)


def _phases(thetas, m):
    """e^{-jk theta} (r, m) by a running product along k: one complex multiply per term instead
    of an exponential; the relative error after k products is <= 3 k u (covered by
    the certificate's direct-sum allowance)."""
    ph = np.empty((len(thetas), m), complex)
    ph[:, 0] = 1.0
    if m > 1:
        ph[:, 1:] = np.exp(-1j * np.asarray(thetas, float))[:, None]
    return np.cumprod(ph, axis=1)
