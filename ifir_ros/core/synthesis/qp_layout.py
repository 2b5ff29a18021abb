"""Theorem 1's QP in the stacked variable x = [theta_0; ...; theta_{nc-1}].

:class:`Layout` holds the index maps, the box bounds |H_k[i,j]| <= rho0 rho^k / nc, the Gamma
symmetry rows and the cut rows linear in x; :func:`project_feasible` projects a solver's x onto
the box and Gamma >= 0 before it is certified, and :func:`wrap_result` turns the last iterate into
a :class:`~.types.SynthesisResult`. Both solution methods (:mod:`.exchange`,
:mod:`.interior_point`) share these.
"""
import time
from dataclasses import dataclass

import numpy as np

from ifir_ros.core.errors import InputError
from ifir_ros.core.passivity.certificate import certify, certify_detail
from ifir_ros.core.synthesis.types import SynthesisResult, unpack_theta

__all__ = ['VIOLATION_FRACTION', 'Layout', 'project_feasible', 'certify_projected', 'cholesky_jittered',
           'MethodEnd', 'wrap_result']

VIOLATION_FRACTION = 1e-2     # an F row counts as violated below eps (1 - this) - tiny


class Layout:
    """Index maps and Theorem 1 data for x = [theta_0; ...; theta_{nc-1}]."""

    def __init__(self, gram, options):
        self.nc, self.m = gram.nc, gram.m
        self.p = gram.n_params
        self.nv = self.nc * self.p
        nc, m = self.nc, self.m
        k = np.arange(m)
        hb = options.rho0 * options.rho ** k / nc
        blocks_lb, blocks_ub = [], []
        for _ in range(nc):
            ub = np.concatenate([np.repeat(hb, nc), np.full(nc, np.inf)])
            lb = np.concatenate([-np.repeat(hb, nc), np.full(nc, -np.inf)])
            blocks_lb.append(lb)
            blocks_ub.append(ub)
        self.lb, self.ub = np.concatenate(blocks_lb), np.concatenate(blocks_ub)
        if nc == 1:
            self.lb[-1] = 0.0                         # SISO: Gamma = g >= 0 as a bound
        self.E = self._symmetry_rows()

    def h_index(self, i, k, j):
        return i * self.p + k * self.nc + j

    def g_index(self, i, j):
        return i * self.p + self.m * self.nc + j

    def _symmetry_rows(self):
        rows = []
        for i in range(self.nc):
            for j in range(i + 1, self.nc):
                r = np.zeros(self.nv)
                r[self.g_index(i, j)], r[self.g_index(j, i)] = 1.0, -1.0
                rows.append(r)
        return np.array(rows).reshape(-1, self.nv)

    def unpack(self, x):
        return unpack_theta(x.reshape(self.nc, self.p), self.nc, self.m)

    def f_cut(self, theta, v):
        """Row c with c'x = Re v^H F(theta) v for unit v (nc,)."""
        ph = np.exp(-1j * np.arange(self.m) * theta)                  # (m,)
        w = np.conj(v)[:, None] * v[None, :]                           # (i, j)
        coef = 2.0 * np.real(ph[:, None, None] * w[None])              # (k, i, j)
        c = np.zeros((self.nc, self.p))
        c[:, :self.m * self.nc] = coef.transpose(1, 0, 2).reshape(self.nc, -1)
        return c.ravel()

    def gamma_cut(self, v):
        """Row c with c'x = v' Gamma v for real unit v."""
        c = np.zeros((self.nc, self.p))
        c[:, self.m * self.nc:] = np.outer(v, v)
        return c.ravel()


def project_feasible(lay, x):
    """Project the solver's x exactly onto the box and the symmetric PSD cone for Gamma.

    The solver meets its rows to a tolerance only; the certificate is computed on the projected
    controller, so the projection can only help it (and the box then holds exactly).
    """
    x = np.clip(x, lay.lb, lay.ub)
    H, G = lay.unpack(x)
    G = 0.5 * (G + G.T)
    w, V = np.linalg.eigh(G)
    if w[0] < 0:
        floor = 1e-14 * max(1.0, float(np.max(np.abs(w))))
        G = (V * np.where(w < floor, floor, w)) @ V.T
        G = 0.5 * (G + G.T)
    return H, G


def certify_projected(lay, x, options, timings):
    """H of the projected controller, its certificate and failing angles (timed)."""
    H, G = project_feasible(lay, x)
    t0 = time.perf_counter()
    cert, failing = certify_detail(H, G, options.certificate_grid)
    timings['certificate'] += time.perf_counter() - t0
    return H, cert, failing


def cholesky_jittered(Pb):
    """Lower Cholesky factor; a tiny diagonal jitter rescues a numerically singular Gram."""
    jitter = 0.0
    base = max(float(np.trace(Pb)) / len(Pb), 1e-300)
    for _ in range(8):
        try:
            return np.linalg.cholesky(Pb + jitter * np.eye(len(Pb)) if jitter else Pb)
        except np.linalg.LinAlgError:
            jitter = base * (1e-14 if jitter == 0 else 100 * jitter / base)
    raise InputError('gram', 'Gram matrix is not positive definite; add ridge regularisation')


@dataclass(frozen=True)
class MethodEnd:
    """Where a solution method stopped, for :func:`wrap_result`.

    Attributes
    ----------
    x : (nv,) ndarray or None. The last iterate; None when the solver failed before giving one.
    cert : Certificate or None. The certificate of the projected x, if the method computed it.
    status : str. 'certified' or why not (:class:`~.types.SynthesisResult`).
    rounds : int. Solves performed.
    n_constraints : int. Rows in the last solve.
    solver : str. The result's ``solver``: 'ipm', or backend/method such as 'daqp/dual'.
    """

    x: np.ndarray
    cert: object
    status: str
    rounds: int
    n_constraints: int
    solver: str


def wrap_result(gram, lay, options, end, timings):
    """Project the last iterate of ``end`` (a :class:`MethodEnd`), certify it (unless already
    done) and wrap it up as a SynthesisResult with the ``timings`` dict."""
    x, cert, status = end.x, end.cert, end.status
    failed = x is None
    if failed:
        x = np.zeros(lay.nv)
    H, G = project_feasible(lay, x)
    if cert is None or status != 'certified':
        t2 = time.perf_counter()
        cert = certify(H, G, options.certificate_grid)
        timings['certificate'] += time.perf_counter() - t2
    # Without a solution (the solver failed first) zero gains are passive but not a result.
    status = 'certified' if cert.certified and not failed else status
    return SynthesisResult(H=H, Gamma=G, certificate=cert,
                           objective=gram.cost(x.reshape(lay.nc, lay.p)), status=status,
                           rounds=end.rounds, n_constraints=end.n_constraints, timings=timings,
                           solver=end.solver)
