"""A penalty on the iFIR's gain above the loop's band: the torque it makes of measurement noise.

Over a band [w_lo, pi/ts] above M_r's, the mean of |C(e^{j w ts})|_F^2 is a quadratic form in the
taps: with v(w) = [1, z, ..., z^(m-1), ts / (1 - z)], z = e^{-j w ts}, each output row theta_i of
the Gram's layout gives sum_j |v' theta_i[., j]|^2, so the mean is sum_i theta_i' W theta_i with
W = kron(Re mean_w v v^H, I_nc). Added to the fit as weight * e_pow * W (e_pow the virtual error's
mean power per channel, so that weight 1 prices the band's gain as if the whole virtual error went
through it), it stays a convex quadratic in the same synthesis, and Theorem 1's constraints are
untouched: the result is certified as before.
"""
from dataclasses import replace

import numpy as np

__all__ = ['BAND_POINTS', 'band_start', 'band_form', 'band_gain', 'penalised_gram']

# Frequencies the band's mean is taken on (uniform in w): the form is exact for a sum over them.
BAND_POINTS = 256


def band_start(model, multiple):
    """The band's lower edge [rad/s]: ``multiple`` times M_r's fastest pole (its largest modulus)."""
    return multiple * float(np.max(np.abs(np.roots(model.den))))


def _band(w_lo, ts):
    """BAND_POINTS frequencies [rad/s] from w_lo to the Nyquist frequency pi / ts."""
    return np.linspace(w_lo, np.pi / ts, BAND_POINTS)


def band_form(m, nc, ts, w_lo):
    """W ((m+1) nc square, symmetric PSD): the band's mean |C|_F^2 is sum_i theta_i' W theta_i."""
    z = np.exp(-1j * _band(w_lo, ts) * ts)
    v = np.concatenate([z[:, None] ** np.arange(m), (ts / (1.0 - z))[:, None]], axis=1)
    scalar = (v.T @ np.conj(v)).real / len(z)
    return np.kron(scalar, np.eye(nc))


def band_gain(H, Gamma, ts, w_lo):
    """RMS over the band of |C|_F [u per unit of e], from the taps (the figure the penalty prices)."""
    H = np.asarray(H, float)
    m = H.shape[0]
    z = np.exp(-1j * _band(w_lo, ts) * ts)
    C = np.einsum('wk,kij->wij', z[:, None] ** np.arange(m), H) + \
        (ts / (1.0 - z))[:, None, None] * np.asarray(Gamma, float)
    return float(np.sqrt(np.mean(np.sum(np.abs(C) ** 2, axis=(1, 2)))))


def penalised_gram(gram, e_power, weight, w_lo):
    """``gram`` with R + n weight e_power W: its cost is the fit plus weight e_power times the
    band's mean |C|_F^2 (module docstring)."""
    W = band_form(gram.m, gram.nc, gram.ts, w_lo)
    return replace(gram, R=gram.R + gram.n * weight * e_power * W)
