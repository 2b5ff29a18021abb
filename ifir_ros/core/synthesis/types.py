"""The data of the iFIR synthesis: its options, its result and the stacked-theta layout.

The decision variable stacks theta_i (i = 0..nc-1): theta_i holds row i of H_0, ..., H_{m-1}
and of Gamma (DESIGN.md layout); :func:`unpack_theta` and :func:`pack_theta` convert.
"""
from dataclasses import dataclass, field

import numpy as np

from ifir_ros.core.errors import InputError
from ifir_ros.core.synthesis.qp import SOLVERS

__all__ = ['METHODS', 'SynthesisOptions', 'SynthesisResult', 'unpack_theta', 'pack_theta']

METHODS = ('auto', 'primal', 'dual', 'ipm')


@dataclass(frozen=True)
class SynthesisOptions:
    """Options of :func:`~.synthesis.synthesize_ifir`.

    Attributes
    ----------
    enforce_passivity : bool. False: plain (ridge) least squares.
    eps : float >= 0. Theorem 1's epsilon: margin on F at the sampled points.
    grid_M : int >= 2. Theorem 1's M (sampled points q pi / M, q = 0..M).
    rho0 : float >= 1, rho : float in (0, 1). Bounds ||H_k||_2 <= rho0 rho^k.
    ridge : float >= 0. Adds ridge * trace(R)/p * I to R (relative, so scale-free).
    solver : {'daqp', 'osqp', 'piqp', 'clarabel'}. QP backend of the exchange method ('ipm' has its own).
    method : {'auto', 'primal', 'dual', 'ipm'}. 'dual': exchange method solved through its small
        dual (P factored once); 'primal': one full QP per round on the backend; 'ipm': Theorem 1's
        sampled LMIs as exact Hermitian cones in a structured interior-point method
        (:mod:`.lmi_solver`). 'auto': 'dual', and for MIMO a hand-over to 'ipm' once the exchange
        method's working set grows large (many binding directions make its rounds slow); should
        the IPM not certify, the exchange method goes on where it was.
    max_rounds : int >= 1. Exchange rounds before giving up.
    certificate_grid : int >= 1024. Dense grid (intervals on [0, pi]) of the certificate.
    tol : float > 0. QP tolerance.
    max_cuts_per_round : int >= 1. Between-sample cuts added per round at most.
    search_factor : int >= 2. Search grid between samples: the power of two >= search_factor * m
        intervals (one FFT per round).
    time_limit : float >= 0. Wall-clock limit of each QP solve [s] (OSQP, DAQP); 0: none.
    deep_cut : float in [0, 1). MIMO: cuts between the samples are aimed at eps (1 + deep_cut),
        those at Theorem 1's samples at eps (1 + deep_cut / 20) (deep cuts; SISO rows are exact and
        stay at eps). 0 is the plain exchange method, whose eigenvector cuts zig-zag for dozens of
        rounds; the price is a slightly conservative optimum (cost up by about deep_cut * eps *
        d cost / d eps).
    prune_rounds : int >= 0. 'dual' method: drop a cut whose multiplier stayed zero over this
        many solves (0: keep every cut).
    ipm_grid_factor : int >= 0. 'ipm' method: F >= eps I is imposed from the start on a uniform
        grid of the power of two >= ipm_grid_factor * m intervals, and at Theorem 1's samples
        unless that grid is at least as fine (0: the samples only; see :func:`.interior_point.lmi_angles`).
    lift_gap : float >= 0. 'ipm' method, after a failed certificate: the dips are first lifted by
        nonnegative Fejer bumps (:mod:`.lift`, exact, one small QP), and the lifted controller is
        kept if its cost is within this fraction of the first solve's lower bound on Theorem 1's
        problem with F >= eps I on all of [0, pi]; otherwise dips join as LMIs and the problem is
        solved again. 0: never lift (the best cost, at the price of further solves).
    """

    enforce_passivity: bool = True
    eps: float = 1e-4
    grid_M: int = 1000
    rho0: float = 1e3
    rho: float = 0.995
    ridge: float = 0.0
    solver: str = 'daqp'
    method: str = 'auto'
    max_rounds: int = 40
    certificate_grid: int = 2 ** 16
    tol: float = 1e-9
    max_cuts_per_round: int = 64
    search_factor: int = 8
    time_limit: float = 0.0
    deep_cut: float = 0.02
    prune_rounds: int = 3
    ipm_grid_factor: int = 8
    lift_gap: float = 1e-2

    def __post_init__(self):
        _require(self.eps >= 0 and np.isfinite(self.eps), 'eps', 'must be finite and >= 0')
        _require(int(self.grid_M) == self.grid_M and self.grid_M >= 2, 'grid_M', 'must be an integer >= 2')
        _require(self.rho0 >= 1 and np.isfinite(self.rho0), 'rho0', 'Theorem 1 needs rho0 >= 1')
        _require(0 < self.rho < 1, 'rho', 'Theorem 1 needs 0 < rho < 1')
        _require(self.ridge >= 0 and np.isfinite(self.ridge), 'ridge', 'must be finite and >= 0')
        _require(self.solver in SOLVERS, 'solver', f'choose one of {SOLVERS}')
        _require(self.method in METHODS, 'method', f'choose one of {METHODS}')
        _require(int(self.max_rounds) == self.max_rounds and self.max_rounds >= 1, 'max_rounds',
                 'must be an integer >= 1')
        _require(int(self.certificate_grid) == self.certificate_grid and self.certificate_grid >= 1024,
                 'certificate_grid', 'must be an integer >= 1024')
        _require(self.tol > 0, 'tol', 'must be > 0')
        _require(int(self.max_cuts_per_round) == self.max_cuts_per_round and self.max_cuts_per_round >= 1,
                 'max_cuts_per_round', 'must be an integer >= 1')
        _require(int(self.search_factor) == self.search_factor and self.search_factor >= 2,
                 'search_factor', 'must be an integer >= 2')
        _require(self.time_limit >= 0 and np.isfinite(self.time_limit), 'time_limit', 'must be finite and >= 0')
        _require(0 <= self.deep_cut < 1, 'deep_cut', 'must be in [0, 1)')
        _require(int(self.prune_rounds) == self.prune_rounds and self.prune_rounds >= 0, 'prune_rounds',
                 'must be an integer >= 0')
        _require(int(self.ipm_grid_factor) == self.ipm_grid_factor and self.ipm_grid_factor >= 0,
                 'ipm_grid_factor', 'must be an integer >= 0')
        _require(self.lift_gap >= 0 and np.isfinite(self.lift_gap), 'lift_gap', 'must be finite and >= 0')


def _require(ok, name, message):
    if not ok:
        raise InputError(name, message)


@dataclass(frozen=True)
class SynthesisResult:
    """Outcome of :func:`~.synthesis.synthesize_ifir`.

    Attributes
    ----------
    H : (m, nc, nc) ndarray. FIR coefficients.
    Gamma : (nc, nc) ndarray. Integral gain (exactly symmetric when passivity is enforced).
    certificate : passivity.Certificate. From :func:`passivity.certify` on the returned H, Gamma.
    objective : float. Mean squared fit cost ``gram.cost`` (without the ridge term).
    status : str. 'certified', 'unconstrained', 'not_certified: <reason>' (rounds exhausted or
        the loop stalled) or 'solver_failed: <QP status>'.
    rounds : int. Solves performed.
    n_constraints : int. Rows in the last solve (box rows counted only where explicit).
    timings : dict. Seconds by stage ('solve', 'certificate', 'cuts').
    solver : str. 'daqp/dual' (backend/method), 'ipm', or 'auto: daqp/dual, then ipm' after a hand-over;
        ' + lift' when the certified controller is a lifted interior-point solution.
    lower_bound : float. A lower bound on the cost of Theorem 1's problem with F >= eps I on all
        of [0, pi] (the first interior-point solve's dual bound, to its residual tolerance), NaN
        where no method gave one; ``objective / lower_bound - 1`` bounds how far the result is
        from that optimum.
    """

    H: np.ndarray
    Gamma: np.ndarray
    certificate: object
    objective: float
    status: str
    rounds: int
    n_constraints: int
    timings: dict = field(default_factory=dict)
    solver: str = ''
    lower_bound: float = float('nan')


def unpack_theta(theta, nc, m):
    """(nc, (m+1)nc) stacked theta_i -> H (m, nc, nc), Gamma (nc, nc)."""
    theta = np.asarray(theta, float).reshape(nc, m + 1, nc)
    return np.ascontiguousarray(theta[:, :m, :].transpose(1, 0, 2)), theta[:, m, :].copy()


def pack_theta(H, Gamma):
    """Inverse of :func:`unpack_theta`: (nc, (m+1)nc)."""
    H = np.asarray(H, float)
    m, nc, _ = H.shape
    return np.concatenate([H.transpose(1, 0, 2), np.asarray(Gamma, float)[:, None, :]], axis=1).reshape(nc, -1)
