"""Passive iFIR synthesis (paper Theorem 1) from the Gram statistics of the VRFT fit.

The cost is (1/n) sum_i (theta_i' R theta_i - 2 b_i' theta_i + uu_i), a QP in the stacked theta
(:mod:`.types`) with Hessian blockdiag(R). Theorem 1's constraints (:mod:`.qp_layout`):

* box |H_k[i,j]| <= rho0 rho^k / nc (sufficient for ||H_k||_2 <= rho0 rho^k, since
  ||A||_2 <= ||A||_F <= nc max|a_ij|; for SISO exactly |h_k| <= rho0 rho^k);
* Gamma = Gamma' (equality rows) and Gamma >= 0 (SISO: g >= 0; MIMO: cuts v'Gamma v >= 0);
* F(q pi / M) >= eps I for q = 0..M.

Sampled constraints do not certify passivity between the samples, so each method checks its
solution with :func:`ifir_ros.core.passivity.certificate.certify` (the ONLY source of ``certified``) and adds
constraints where F dips (:mod:`.spectral`) until the certificate passes:

* ``dual`` / ``primal``: the exchange method (:mod:`.exchange`), linear cuts added round by round;
* ``ipm``: the interior-point rounds (:mod:`.interior_point`), the sampled LMIs as exact Hermitian
  cones, the dips lifted by Fejer bumps or repaired by further LMIs;
* ``auto`` (the default): ``dual``, with a MIMO problem handed to ``ipm`` once many directions
  bind (the exchange method's rounds grow with its working set, the interior point's do not).

A matrix margin F >= E (:mod:`.margin`) is the same problem solved in congruent coordinates, where
it reads F~ >= I; the result is mapped back and certified again as it is.
"""
from dataclasses import replace
import time

import numpy as np
import scipy.linalg as sla

from ifir_ros.core.synthesis import margin as margins
from ifir_ros.core.errors import InputError, SynthesisError
from ifir_ros.core.synthesis.exchange import solve_exchange
from ifir_ros.core.synthesis.interior_point import solve_interior_point
from ifir_ros.core.passivity.certificate import certify
from ifir_ros.core.synthesis.qp_layout import Layout
from ifir_ros.core.synthesis.types import SynthesisOptions, SynthesisResult, pack_theta, unpack_theta

__all__ = ['SynthesisOptions', 'SynthesisResult', 'synthesize_ifir', 'unpack_theta', 'pack_theta']


def synthesize_ifir(gram, options=None, margin=None):
    """Fit an iFIR controller to the VRFT statistics, passive by Theorem 1 when asked.

    Parameters
    ----------
    gram : gram.Gram. Normal equations (R, b, uu, n, nc, m, ts).
    options : SynthesisOptions, optional.
    margin : (nc, nc) symmetric positive definite array, optional. Theorem 1's margin as a matrix,
        F >= margin in place of F >= options.eps I (:mod:`.margin`); ignored without passivity.

    Returns
    -------
    SynthesisResult
        With ``margin``, ``objective`` is the unweighted fit cost of the returned controller and
        ``lower_bound`` NaN (the congruent problem's bound is on its weighted cost).
    """
    options = SynthesisOptions() if options is None else options
    if not isinstance(options, SynthesisOptions):
        raise InputError('options', 'must be a SynthesisOptions')
    _check_gram(gram)
    if margin is not None and options.enforce_passivity:
        return _with_margin(gram, options, margin)
    R = gram.R + options.ridge * np.trace(gram.R) / gram.n_params * np.eye(gram.n_params)
    if not options.enforce_passivity:
        return _unconstrained(gram, R, options)
    if options.method == 'ipm':
        return solve_interior_point(gram, R, Layout(gram, options), options)
    return solve_exchange(gram, R, options)


def _with_margin(gram, options, margin):
    congruent, L = margins.congruent_gram(gram, margin)
    rho0 = margins.congruent_rho0(options.rho0, margin)
    if rho0 < 1.0:
        # Infeasible as asked, like a scalar eps beyond what the box allows: a synthesis failure
        # (the predicted eps rule goes on with its other candidates), naming the parameter.
        raise SynthesisError(f'passivity.rho0 {options.rho0:g} is below the margin\'s largest eigenvalue '
                             f'{options.rho0 / rho0:.4g}; Theorem 1\'s box needs rho0 >= it')
    sol = synthesize_ifir(congruent, replace(options, eps=1.0, rho0=rho0))
    t0 = time.perf_counter()
    H, G = margins.from_congruent(sol.H, sol.Gamma, L)
    G = 0.5 * (G + G.T)
    cert = certify(H, G, options.certificate_grid)
    timings = dict(sol.timings)
    timings['certificate'] = timings.get('certificate', 0.0) + time.perf_counter() - t0
    status = sol.status
    if sol.certificate.certified and not cert.certified:
        status = f'not_certified: certified in the congruent coordinates only (bound {cert.bound:.3g})'
    return replace(sol, H=H, Gamma=G, certificate=cert, objective=gram.cost(pack_theta(H, G)), status=status,
                   timings=timings, lower_bound=float('nan'))


def _check_gram(gram):
    p = gram.n_params
    if gram.R.shape != (p, p) or gram.b.shape != (gram.nc, p):
        raise InputError('gram', f'R {gram.R.shape} / b {gram.b.shape} do not match m={gram.m}, nc={gram.nc}')
    if gram.n <= 0:
        raise InputError('gram', 'no regressor rows (n = 0)')
    if not (np.all(np.isfinite(gram.R)) and np.all(np.isfinite(gram.b))):
        raise InputError('gram', 'R or b contains NaN or inf')


def _unconstrained(gram, R, options):
    t0 = time.perf_counter()
    try:
        theta = sla.solve(R, gram.b.T, assume_a='pos').T
    except (sla.LinAlgError, ValueError):
        theta = np.linalg.lstsq(R, gram.b.T, rcond=None)[0].T   # rank-deficient R: minimum norm
    t1 = time.perf_counter()
    H, G = unpack_theta(theta, gram.nc, gram.m)
    cert = certify(H, G, options.certificate_grid)
    t2 = time.perf_counter()
    return SynthesisResult(H=H, Gamma=G, certificate=cert, objective=gram.cost(theta),
                           status='unconstrained', rounds=1, n_constraints=0,
                           timings={'solve': t1 - t0, 'certificate': t2 - t1}, solver='cholesky')
