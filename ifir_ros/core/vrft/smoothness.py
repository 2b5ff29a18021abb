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

__all__ = ['BAND_POINTS', 'band_start', 'band_frequencies', 'band_form', 'penalised_gram']

# Frequencies the band's mean is taken on (uniform in w): the form is exact for a sum over them.
BAND_POINTS = 256


def band_start(model, multiple):
    """The band's lower edge [rad/s]: ``multiple`` times M_r's fastest pole."""
    return multiple * model.fastest_pole


def band_frequencies(w_lo, w_hi):
    """The band's BAND_POINTS frequencies [rad/s], w_lo to w_hi: the grid both the price and every
    controller's reported band gain (``controllers.spec.band_gains``) are taken on."""
    return np.linspace(w_lo, w_hi, BAND_POINTS)


def band_form(m, nc, ts, w_lo):
    """W ((m+1) nc square, symmetric PSD): the band's mean |C|_F^2 is sum_i theta_i' W theta_i."""
    z = np.exp(-1j * band_frequencies(w_lo, np.pi / ts) * ts)
    v = np.concatenate([z[:, None] ** np.arange(m), (ts / (1.0 - z))[:, None]], axis=1)
    scalar = (v.T @ np.conj(v)).real / len(z)
    return np.kron(scalar, np.eye(nc))


def penalised_gram(gram, e_power, weight, w_lo):
    """``gram`` with R + n weight e_power W: its cost is the fit plus weight e_power times the
    band's mean |C|_F^2 (module docstring)."""
    W = band_form(gram.m, gram.nc, gram.ts, w_lo)
    return replace(gram, R=gram.R + gram.n * weight * e_power * W)
