"""Theorem 1's margin as a matrix: F(theta) >= E for all theta, by a congruence of the fit.

The paper asks for F(theta) >= eps I, one margin for every direction of a MIMO controller. In
Cartesian space the directions differ: the arm's apparent mass at the flange, and with it the
damping the VRFT PID fits (Kp ~ Lambda / tau), spans a factor of about three at the training pose.
A scalar eps taken from the PID's weakest direction then asks for more than the PID's damping in the
light directions and for less in the heavy ones. ``pid_margin`` gives E = f (Kp + Kp'), the same
fraction f of the PID's own margin in every direction; for one channel it is the scalar rule.

F >= E is Theorem 1's problem in other coordinates. With L = E^(1/2) and the congruent controller
H~_k = L^-1 H_k L^-1, Gamma~ = L^-1 Gamma L^-1, F~ = L^-1 F L^-1, so F >= E is F~ >= I, and the
regression u = C(e) reads u~ = C~(e~) with e~ = L e, u~ = L^-1 u: the same Gram statistics, under the
regressor map T = I_(m+1) kron L (``congruent_gram``). Least squares in those coordinates weights the
fit's residual u - C(e) by E^-1: each direction's torque error relative to the damping asked of it.
The unconstrained optimum does not depend on that weight (every output shares the regressors), so
only the constrained fit sees it. The box ||H_k|| <= rho0 rho^k holds in the original coordinates
when rho0 is divided by ||L||^2 = lambda_max(E) (``congruent_rho0``).
"""
from dataclasses import replace

import numpy as np

from ifir_ros.core.errors import InputError


def pid_margin(kp, fraction, floor):
    """E = fraction (Kp + Kp') of a MIMO VRFT PID, or None where the scalar margin is the rule.

    Parameters
    ----------
    kp : (nc, nc) array_like
        The PID's proportional gain.
    fraction : float >= 0
    floor : float >= 0
        ``passivity.eps``, the smallest margin asked for.

    Returns
    -------
    (nc, nc) ndarray, or None for one channel, and where fraction lambda_min(Kp + Kp') is below the
    floor (the PID has no margin to share out: then the floor, eps I, is the margin in every
    direction, as the scalar rule gives).
    """
    kp = np.atleast_2d(np.asarray(kp, dtype=float))
    if kp.shape[0] == 1:
        return None
    margin = fraction * (kp + kp.T)
    if np.linalg.eigvalsh(margin)[0] < floor:
        return None
    return margin


def _sqrt_and_inverse(margin):
    w, V = np.linalg.eigh(0.5 * (margin + margin.T))
    if w[0] <= 0 or not np.all(np.isfinite(w)):
        raise InputError('margin', f'must be symmetric positive definite (eigenvalues {w})')
    return (V * np.sqrt(w)) @ V.T, (V / np.sqrt(w)) @ V.T


def congruent_gram(gram, margin):
    """The Gram of the fit in the coordinates where F >= margin is F~ >= I, and L = margin^(1/2).

    R~ = T R T', b~ = L^-1 b T' with T = I_(m+1) kron L (the layout of ``gram``: every lag block
    and the integral block hold the nc channels of e). ``uu`` (per output) stays: the synthesis
    does not use it, and the cost is taken on the original Gram afterwards.

    Returns
    -------
    (Gram, L)
    """
    L, L_inv = _sqrt_and_inverse(np.asarray(margin, dtype=float))
    if L.shape != (gram.nc, gram.nc):
        raise InputError('margin', f'expected ({gram.nc}, {gram.nc}), got {L.shape}')
    T = np.kron(np.eye(gram.m + 1), L)
    return replace(gram, R=T @ gram.R @ T.T, b=L_inv @ gram.b @ T.T), L


def from_congruent(H, Gamma, L):
    """H_k = L H~_k L and Gamma = L Gamma~ L: the controller in the original coordinates."""
    H = np.einsum('ij,kjl,lm->kim', L, np.asarray(H, dtype=float), L)
    return H, L @ np.asarray(Gamma, dtype=float) @ L


def congruent_rho0(rho0, margin):
    """rho0 for the congruent problem: ||L H~_k L|| <= lambda_max(E) ||H~_k||, so this keeps
    Theorem 1's box on the original taps."""
    return rho0 / float(np.linalg.eigvalsh(np.asarray(margin, dtype=float))[-1])
