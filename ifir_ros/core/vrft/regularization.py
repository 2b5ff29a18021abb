"""Kernel priors on the iFIR's FIR taps H_k, with hyperparameters chosen by marginal likelihood.

Regularised FIR identification (Pillonetto, De Nicolao 2010; Chen, Ohlsson, Ljung 2012) treats the
impulse response as a zero-mean Gaussian vector with a covariance (kernel) that encodes exponential
decay and, for TC, smoothness. The VRFT fit u ~ C(e) is an FIR regression in the same form, so the
same prior applies to the controller taps: theta_i ~ N(0, (sigma_i^2 / gamma) K kron I_nc) on the
taps H_1..H_{m-1} of output i, a flat prior on H_0 and Gamma (see FREE_LAGS). The MAP estimate is the least-squares fit with the Gram's
R replaced by R + gamma P, P = K^-1 kron I_nc on the tap block (zero on Gamma): R stays dense,
symmetric positive definite and (m+1)nc square, so the passive synthesis is unchanged.

Kernels on the regularised lags, numbered k, l = 0..m-2 (unit scale):
    DC: K[k, l] = lam^((k+l)/2) * rho^|k-l|          TC: DC with rho = sqrt(lam), i.e. lam^max(k, l)
K = D T D with D = diag(lam^(k/2)) and T[k, l] = rho^|k-l| (an AR(1) correlation), whose inverse is
tridiagonal in closed form, so P and log det K cost O(m) and never invert an ill-conditioned K.

Hyperparameters (gamma, lam[, rho]) minimise the negative log marginal likelihood of the outputs
given the Gram (restricted likelihood with the noise variances sigma_i^2 profiled out):
    sum_i (n - 2 nc) log S_i + nc (log det A - (m-1) nc log gamma + nc log det K),
    A = R + gamma P,  S_i = uu_i - b_i' A^-1 b_i.
"""
from dataclasses import dataclass, replace

import numpy as np
import scipy.linalg as sla
from scipy.optimize import minimize

from ifir_ros.core.errors import InputError

KINDS = ('none', 'tc', 'dc')

# H_0 is left free, like Gamma: the ideal controller M_r / (P (1 - M_r)) of a velocity plant with an
# inertia has a direct term J / tau (as the PID's kp), a jump at lag 0 that a smooth kernel would
# shrink. The kernel describes the tail H_1, H_2, ... that the plant's own dynamics add.
FREE_LAGS = 1
# The decay is bounded so that the prior variance at lag m is at least this fraction of the variance
# at lag 0: a faster decay makes P's tail entries so large that the passive solvers see a badly
# conditioned R, while the taps there are already held at ~1e-4 of the first one.
MIN_TAIL_VARIANCE = 1e-8
# gamma is searched relative to the tap block's mean diagonal of R, over this range of log10.
LOG10_GAMMA_RANGE = (-10.0, 4.0)
MAX_EVALUATIONS = 60


@dataclass(frozen=True)
class KernelPrior:
    """A fitted prior: kind, gamma (precision weight), lam (decay per sample), rho (DC correlation)."""

    kind: str
    gamma: float
    lam: float
    rho: float
    neg_log_likelihood: float
    evaluations: int

    def to_dict(self, ts):
        """Report entry; the decay also as a time constant tau = -ts / ln(lam) [s]."""
        return {'kind': self.kind, 'gamma': self.gamma, 'decay': self.lam, 'corr': self.rho,
                'decay_time_s': float(-ts / np.log(self.lam)), 'neg_log_likelihood': self.neg_log_likelihood,
                'evaluations': self.evaluations}


def dc_precision(m, lam, rho):
    """Diagonal and first off-diagonal of K^-1 for the unit-scale DC kernel, and log det K.

    Parameters
    ----------
    m : int
        Number of lags.
    lam : float in (0, 1)
        Decay per lag of the variance.
    rho : float in [0, 1)
        Correlation of neighbouring taps (after removing the decay).

    Returns
    -------
    diag : (m,) ndarray
    off : (m-1,) ndarray
        Entry (k, k+1) of K^-1.
    logdet : float
        log det K.
    """
    if not (0.0 < lam < 1.0):
        raise InputError('decay', f'must be in (0, 1), got {lam!r}')
    if not (0.0 <= rho < 1.0):
        raise InputError('corr', f'must be in [0, 1), got {rho!r}')
    k = np.arange(m)
    inv_d = lam ** (-0.5 * k)                       # D^-1
    t_diag = np.full(m, 1.0 + rho * rho)
    t_diag[0] = t_diag[-1] = 1.0
    if m == 1:
        t_diag[0] = 1.0 - rho * rho
    scale = 1.0 / (1.0 - rho * rho)
    diag = scale * t_diag * inv_d * inv_d
    off = -scale * rho * inv_d[:-1] * inv_d[1:]
    logdet = float(np.log(lam) * k.sum() + (m - 1) * np.log1p(-rho * rho))
    return diag, off, logdet


def tap_precision(m, nc, lam, rho):
    """P ((m+1)nc square): K^-1 kron I_nc on the taps H_1..H_{m-1} (lag-major), zero on H_0 and Gamma.

    Returns P and log det K (of the (m-1)-lag kernel).
    """
    diag, off, logdet = dc_precision(m - FREE_LAGS, lam, rho)
    p = (m + 1) * nc
    P = np.zeros((p, p))
    idx = np.arange(FREE_LAGS * nc, m * nc)
    P[idx, idx] = np.repeat(diag, nc)
    P[idx[:-nc], idx[nc:]] = np.repeat(off, nc)
    P[idx[nc:], idx[:-nc]] = np.repeat(off, nc)
    return P, logdet


def negative_log_likelihood(gram, gamma, lam, rho):
    """The restricted negative log marginal likelihood (module doc) at one set of hyperparameters."""
    m, nc = gram.m, gram.nc
    P, logdet_k = tap_precision(m, nc, lam, rho)
    A = gram.R + gamma * P
    try:
        L = sla.cholesky(A, lower=True, check_finite=False)
    except sla.LinAlgError:
        return np.inf
    z = sla.solve_triangular(L, gram.b.T, lower=True, check_finite=False)      # (p, nc)
    S = gram.uu - np.sum(z * z, axis=0)
    if np.any(S <= 0):
        return np.inf
    dof = gram.n - (FREE_LAGS + 1) * nc
    logdet_a = 2.0 * np.sum(np.log(np.diag(L)))
    n_reg = (m - FREE_LAGS) * nc
    return float(dof * np.sum(np.log(S)) + nc * (logdet_a - n_reg * np.log(gamma) + nc * logdet_k))


def fit_prior(gram, kind):
    """Hyperparameters of a TC or DC prior by marginal likelihood (Nelder-Mead on a bounded box).

    Parameters
    ----------
    gram : Gram
        Least-squares Gram of the VRFT fit.
    kind : {'tc', 'dc'}

    Returns
    -------
    KernelPrior
    """
    if kind not in ('tc', 'dc'):
        raise InputError('vrft.regularization', f"must be one of {', '.join(KINDS)}, got {kind!r}")
    m, nc = gram.m, gram.nc
    if m <= FREE_LAGS + 1:
        raise InputError('order', f'a kernel prior needs order >= {FREE_LAGS + 2}, got {m}')
    taps = slice(FREE_LAGS * nc, m * nc)
    r_scale = float(np.mean(np.diag(gram.R)[taps]))
    log_lam_min = np.log(MIN_TAIL_VARIANCE) / (m - FREE_LAGS - 1)   # lam^(m-2) >= MIN_TAIL_VARIANCE
    # lam = exp(log_lam_min * s), s in (0, 1]; rho = sigmoid(x); gamma = r_scale 10^g
    lo = np.array([LOG10_GAMMA_RANGE[0], 1e-3] + ([-6.0] if kind == 'dc' else []))
    hi = np.array([LOG10_GAMMA_RANGE[1], 1.0] + ([6.0] if kind == 'dc' else []))
    count = [0]

    def unpack(x):
        x = np.clip(x, lo, hi)
        lam = float(np.exp(log_lam_min * x[1]))
        rho = float(np.sqrt(lam)) if kind == 'tc' else float(1.0 / (1.0 + np.exp(-x[2])))
        return r_scale * 10.0 ** x[0], lam, min(rho, 1.0 - 1e-9)

    def objective(x):
        count[0] += 1
        return negative_log_likelihood(gram, *unpack(x))

    x0 = np.array([-3.0, 0.5] + ([0.0] if kind == 'dc' else []))
    res = minimize(objective, x0, method='Nelder-Mead',
                   options={'maxfev': MAX_EVALUATIONS, 'xatol': 1e-2, 'fatol': 1e-3,
                            'initial_simplex': _simplex(x0, kind)})
    gamma, lam, rho = unpack(res.x)
    return KernelPrior(kind=kind, gamma=gamma, lam=lam, rho=rho, neg_log_likelihood=float(res.fun),
                       evaluations=count[0])


def _simplex(x0, kind):
    steps = [2.0, 0.3] + ([2.0] if kind == 'dc' else [])
    return np.vstack([x0] + [x0 + np.eye(len(x0))[i] * s for i, s in enumerate(steps)])


def regularized_gram(gram, prior):
    """The Gram with R + gamma P: least squares on it is the MAP estimate under the prior."""
    P, _ = tap_precision(gram.m, gram.nc, prior.lam, prior.rho)
    return replace(gram, R=gram.R + prior.gamma * P)


def pack_taps(H, Gamma):
    """theta (nc, (m+1)nc) in the Gram's layout [H_0[i,:], ..., H_{m-1}[i,:], Gamma[i,:]]."""
    H = np.asarray(H, float)
    m, nc = H.shape[0], H.shape[1]
    return np.concatenate([H.transpose(1, 0, 2).reshape(nc, m * nc), np.asarray(Gamma, float)], axis=1)
