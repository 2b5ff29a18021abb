"""Passive iFIR synthesis (paper Theorem 1) from the Gram statistics of the VRFT fit.

Decision variable: x stacks theta_i (i = 0..nc-1, DESIGN.md layout) so the cost is
(1/n) sum_i (theta_i' R theta_i - 2 b_i' theta_i + uu_i), a QP with Hessian blockdiag(R).
Constraints of Theorem 1:

* box |H_k[i,j]| <= rho0 rho^k / nc (sufficient for ||H_k||_2 <= rho0 rho^k, since
  ||A||_2 <= ||A||_F <= nc max|a_ij|; for SISO exactly |h_k| <= rho0 rho^k);
* Gamma = Gamma' (equality rows) and Gamma >= 0 (SISO: g >= 0; MIMO: cuts v'Gamma v >= 0);
* F(q pi / M) >= eps I for q = 0..M: SISO the linear rows 2 sum_k h_k cos(k theta_q) >= eps,
  MIMO the eigenvector cuts Re v^H F(theta_q) v >= eps, both linear in x.

Sampled constraints do not certify passivity between the samples, so an exchange loop adds,
after each solve, cuts at the most violated local minima of lambda_min F on the dense grid and
re-solves warm, until :func:`ifir_ros.core.passivity.certify` (the ONLY source of ``certified``)
succeeds or ``max_rounds`` is reached.

Two solution methods share the same rows: ``dual`` (the default) factors blockdiag(R) once,
adds box rows lazily and lets DAQP (a dual active-set method) solve the identity-Hessian form
y = L'x, whose dual over the working set is the small dual 0.5 lam'Z'Z lam + f'lam (measured
faster than handing the dense Z'Z to DAQP, which is singular once rows outnumber variables);
``primal`` assembles one full :class:`~.qp.QP` per round for any backend (OSQP included).

MIMO convergence (measured on 60 s of Cartesian probe data, 3x3, m = 200): eigenvector cuts
aimed exactly at eps zig-zag (Kelley) and never met the loop's tolerance within 40 rounds; cuts
aimed at eps (1 + deep_cut) end the loop in ~25-30 rounds for a cost ~deep_cut * eps * dJ/deps
higher. The dual engine drops rows idle for ``prune_rounds`` solves and warm-starts DAQP from
the previous multipliers, which keeps each round's DAQP work bounded by the active set.

When many directions bind (second-order M_r: F pinned at eps over most of [0.5, pi], ~1200 active
cuts for 1809 variables) each DAQP round costs ~1.5 s and 40 rounds 46 s. The third method,
``ipm``, imposes the sampled LMIs exactly as Hermitian 3x3 cones (no eigenvector linearisation,
so no zig-zag) in a primal-dual interior-point method whose normal matrix Theorem 1's structure
assembles in O(m^2 nc^4) (:mod:`.lmi_map`): 15-25 iterations of one dense Cholesky each, 1.2-1.6 s
on that case against 45-62 s for the exchange method. ``auto`` starts with ``dual`` and hands MIMO
problems over once the working set outgrows max(nv/8, 200) rows.

Between its LMIs the interior-point optimum can dip below eps (it pins F at the LMIs and F falls
between them by up to L2 h^2 / 8). Rather than solve again with LMIs at the dips (each solve
~25 Cholesky factorisations), :mod:`.lift` adds nonnegative Fejer bumps c_k I to the diagonal of
H_k, which raise lambda_min F by exactly their value: one small QP for the cheapest such lift.
It is kept when its cost is within ``lift_gap`` of the first solve's lower bound (measured on
the bench's synthetic 3x3 case: 1 solve and +0.04 % cost against the 2^14-angle optimum, where
repair LMIs took 4 solves for the same cost).
"""
import time
from dataclasses import dataclass, field, replace

import numpy as np
import scipy.linalg as sla

from .errors import InputError
from .passivity import (certify, certify_detail, direct_hermitian, fir_hermitian, local_minima,
                        min_eig_grid, _lam_min)
from .lift import fejer_bumps, lift_weights
from .lmi_ipm import solve_lmi_qp
from .lmi_map import Theorem1Map
from .qp import QP, SOLVERS, solve_qp

__all__ = ['SynthesisOptions', 'SynthesisResult', 'synthesize_ifir', 'unpack_theta', 'pack_theta']

METHODS = ('auto', 'primal', 'dual', 'ipm')
_VIOLATION_FRACTION = 1e-2    # an F row counts as violated below eps (1 - this) - tiny
_NEWTON_STEPS = 4              # safeguarded Newton steps refining each search-grid minimum
_MARGIN_GROWTH = 2.0           # local eps multiplier after a failed certificate
_SAMPLE_DEPTH = 0.05           # sampled-row cuts go deep_cut * this beyond eps (measured: ends the tail)
_IPM_ROUNDS = 6                # interior-point solves at most (each ~15-30 iterations)
_DIP_LIFT = 2.0                # level of a dip's new LMI: eps + this x the dip's depth below eps
_IPM_FEAS_TOL = 1e-8           # relative residuals (F >= eps I holds to this x ||levels||)
_IPM_GAP_TOL = 1e-4            # relative duality gap; measured on cartesian_mimo_mr2: cost within
                               # 3e-6 of the 1e-6 solution, 3 fewer iterations (every iterate is
                               # strictly inside the LMIs, so stopping early never costs passivity)
_LIFT_ROWS = 8192             # lift QP rows at most (angles below eps on the certificate grid)
_SWITCH_FRACTION = 0.125       # 'auto': exchange -> interior point once rows > this x variables
_SWITCH_ROWS = 200             # ... and more than this many rows (measured: cartesian_mimo_mr1,
                               # certified by the exchange, peaks at 27; the cases the IPM serves
                               # hold 250-400 after their first round)
_GAMMA_TOL = 1e-7              # relative: Gamma eigenvalues above -this x max|eig| count as >= 0


@dataclass(frozen=True)
class SynthesisOptions:
    """Options of :func:`synthesize_ifir`.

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
        (:mod:`.lmi_ipm`). 'auto': 'dual', and for MIMO a hand-over to 'ipm' once the exchange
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
        unless that grid is at least as fine (0: the samples only; see :func:`lmi_angles`).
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
    """Outcome of :func:`synthesize_ifir`.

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


# ------------------------------------------------------------------------------- parameter layout
def unpack_theta(theta, nc, m):
    """(nc, (m+1)nc) stacked theta_i -> H (m, nc, nc), Gamma (nc, nc)."""
    theta = np.asarray(theta, float).reshape(nc, m + 1, nc)
    return np.ascontiguousarray(theta[:, :m, :].transpose(1, 0, 2)), theta[:, m, :].copy()


def pack_theta(H, Gamma):
    """Inverse of :func:`unpack_theta`: (nc, (m+1)nc)."""
    H = np.asarray(H, float)
    m, nc, _ = H.shape
    return np.concatenate([H.transpose(1, 0, 2), np.asarray(Gamma, float)[:, None, :]], axis=1).reshape(nc, -1)


# ----------------------------------------------------------------------------------- entry point
def synthesize_ifir(gram, options=None):
    """Fit an iFIR controller to the VRFT statistics, passive by Theorem 1 when asked.

    Parameters
    ----------
    gram : gram.Gram. Normal equations (R, b, uu, n, nc, m, ts).
    options : SynthesisOptions, optional.

    Returns
    -------
    SynthesisResult
    """
    options = SynthesisOptions() if options is None else options
    if not isinstance(options, SynthesisOptions):
        raise InputError('options', 'must be a SynthesisOptions')
    _check_gram(gram)
    R = gram.R + options.ridge * np.trace(gram.R) / gram.n_params * np.eye(gram.n_params)
    if not options.enforce_passivity:
        return _unconstrained(gram, R, options)
    return _passive(gram, R, options)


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


# ------------------------------------------------------------------------------ constraint model
class _Layout:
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


def _scale_of(H):
    """Size of F's coefficients, 2 sum_k ||H_k||_F: the scale of round-off in F."""
    return 2.0 * float(np.sum(np.sqrt(np.sum(H ** 2, axis=(1, 2))))) + 1e-300


class _Cuts:
    """Violated rows c'x >= d of Theorem 1 at the current iterate x.

    Kinds: box bounds (only for engines that keep them implicit), Gamma PSD, Theorem 1's sampled
    rows F(q pi / M) >= eps I, and cuts at the minima of lambda_min F between samples.
    """

    def __init__(self, lay, options, implicit_box):
        self.lay, self.options = lay, options
        self.implicit_box = implicit_box
        self.box_seen = set()
        self.sample_seen = set()          # SISO: a sampled row, once in, is never violated again
        self.n_search = search_intervals(lay.m, options)
        # MIMO cuts are tangent planes of the concave lambda_min: aimed exactly at eps, the next
        # iterate lands just below eps again (Kelley's zig-zag). Aimed a little deeper, a cut
        # leaves its neighbourhood satisfied with room to spare. SISO rows are exact: no need.
        # The sampled rows must hold to 1e-6 eps (not 1 %), so their cuts need far less depth.
        deep = options.deep_cut if lay.nc > 1 else 0.0
        self.cut_level = options.eps * (1.0 + deep)
        self.cut_level_q = options.eps * (1.0 + _SAMPLE_DEPTH * deep)

    def violated(self, x, H, G):
        """(C, d) of all violated rows of every kind (empty when none)."""
        tol_f = self.options.eps * _VIOLATION_FRACTION + 1e-12 * _scale_of(H)
        # Theorem 1's own sampled rows are met to solver accuracy, the cuts between them to a
        # fraction of eps (the certificate needs F >= 0 there, not F >= eps).
        tol_q = max(1e-9, 1e-6 * self.options.eps) + 1e-12 * _scale_of(H)
        parts = [self._box(x), self._gamma(G), self._samples(H, tol_q), self._search(H, tol_f)]
        return np.vstack([p[0] for p in parts]), np.concatenate([p[1] for p in parts])

    def _box(self, x):
        lay = self.lay
        if not self.implicit_box:
            return np.zeros((0, lay.nv)), np.zeros(0)
        tol = 1e-10 * np.maximum(1.0, np.abs(np.where(np.isfinite(lay.ub), lay.ub, 0.0)))
        hits = [(j, -1.0, lay.ub[j]) for j in np.flatnonzero(x > lay.ub + tol)]
        hits += [(j, 1.0, lay.lb[j]) for j in np.flatnonzero(x < lay.lb - tol)]
        hits = [h for h in hits if (h[0], h[1]) not in self.box_seen]
        C = np.zeros((len(hits), lay.nv))
        for r, (j, sign, _) in enumerate(hits):
            C[r, j] = sign
            self.box_seen.add((j, sign))
        return C, np.array([s * b for _, s, b in hits], float)

    def _gamma(self, G):
        lay = self.lay
        if lay.nc == 1:
            return np.zeros((0, lay.nv)), np.zeros(0)      # g >= 0 is a box bound
        w, V = np.linalg.eigh(0.5 * (G + G.T))
        # A cut already in is met to solver accuracy only; re-adding it would stall the loop,
        # and _finalise projects such a tiny negative eigenvalue away at no visible cost.
        neg = np.flatnonzero(w < -_GAMMA_TOL * max(1.0, float(np.max(np.abs(w)))))
        return np.array([lay.gamma_cut(V[:, i]) for i in neg]).reshape(-1, lay.nv), np.zeros(len(neg))

    def _samples(self, H, tol_f):
        M, eps = self.options.grid_M, self.options.eps
        thq, Fq = fir_hermitian(H, M)
        lam = _lam_min(Fq)
        if self.lay.nc == 1:
            # SISO rows are exact: once in, a sampled row holds at every later iterate.
            q = np.array([i for i in np.flatnonzero(lam < eps - tol_f) if i not in self.sample_seen], int)
            self.sample_seen.update(int(i) for i in q)
        else:
            # MIMO eigenvector cuts are tangent planes: cut the worst local minima only, the
            # others move with them (all samples are re-checked every round).
            q = local_minima(thq, lam)
            q = q[lam[q] < eps - tol_f][:self.options.max_cuts_per_round]
        return self._f_rows(thq[q], Fq[q], np.full(len(q), self.cut_level_q))

    def _search(self, H, tol_f):
        angles, Fa = find_dips(H, self.options.eps, self.n_search, tol_f, self.options.max_cuts_per_round)
        return self._f_rows(angles, Fa, np.full(len(angles), self.cut_level))

    def at_angles(self, H, angles, margin):
        """Rows F(theta) >= margin at the given angles (after a failed certificate)."""
        Fa = direct_hermitian(H, np.asarray(angles, float), derivative=False)
        return self._f_rows(np.asarray(angles, float), Fa, np.full(len(angles), margin))

    def _f_rows(self, angles, Fa, d):
        lay = self.lay
        if not len(angles):
            return np.zeros((0, lay.nv)), np.zeros(0)
        if lay.nc == 1:
            C = np.zeros((len(angles), lay.nv))
            C[:, :lay.m] = 2.0 * np.cos(np.outer(angles, np.arange(lay.m)))
            return C, d
        # One cut per eigenvalue below the row's level (a tangent plane of lambda_j at v_j).
        w, V = np.linalg.eigh(Fa)
        C, dd = [], []
        for a, wa, Va, da in zip(angles, w, V, d):
            for j in np.flatnonzero(wa < da)[:lay.nc] if wa[0] < da else [0]:
                C.append(lay.f_cut(a, Va[:, j]))
                dd.append(da)
        return np.array(C).reshape(-1, lay.nv), np.array(dd, float)


def search_intervals(m, options):
    """Intervals of the search grid between Theorem 1's samples: the power of two >= search_factor * m."""
    return max(_power_of_two_at_least(options.search_factor * m), 2 * options.grid_M)


def _power_of_two_at_least(n):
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
    lam = _lam_min(F)
    slack = _inter_grid_fall(H, th[1] - th[0])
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


# ----------------------------------------------------------------------------------- engines
class _PrimalEngine:
    """One QP per round on a backend: all box bounds explicit, rows appended, warm started."""

    implicit_box = False

    def __init__(self, lay, R, b, options):
        self.lay, self.options = lay, options
        self.P = sla.block_diag(*([R] * lay.nc))
        self.q = -b.ravel()
        self.C = np.zeros((0, lay.nv))
        self.d = np.zeros(0)
        self.prev = None
        self.n_constraints = 0

    @property
    def n_rows(self):
        """Inequality and equality rows held (cuts and Gamma symmetry)."""
        return len(self.d)

    def add(self, C, d):
        scale = np.maximum(np.linalg.norm(C, axis=1), 1e-300)    # unit rows: scale-free tolerances
        self.C = np.vstack([self.C, C / scale[:, None]])
        self.d = np.concatenate([self.d, d / scale])

    def solve(self):
        lay = self.lay
        A = np.vstack([lay.E, self.C])
        ne = lay.E.shape[0]
        lo = np.concatenate([np.zeros(ne), self.d])
        up = np.concatenate([np.zeros(ne), np.full(len(self.d), np.inf)])
        qp = QP(self.P, self.q, A, lo, up, lb=lay.lb, ub=lay.ub)
        res = solve_qp(qp, self.options.solver, warm_start=self.prev, tol=self.options.tol,
                       time_limit=self.options.time_limit)
        self.n_constraints = qp.n_rows + int(np.sum(np.isfinite(lay.lb) | np.isfinite(lay.ub)))
        if not res.ok:
            return None, res.status
        self.prev = res
        return res.x, res.status


class _DualEngine:
    """Exchange method through its small dual; P = blockdiag(R) factored once (R = L L').

    With y = L' x (block-wise) the cost is 0.5 ||y - y0||^2 + const, y0 = L^-1 b, and a row
    c'x >= d reads z'y >= d with z = L^-1 c (computed once per row, only for new rows; each row
    is scaled to ||z|| = 1). DAQP, a dual active-set method, then works on the dual of this
    identity-Hessian QP: min 0.5 lam' W lam + f' lam over lam >= 0 (free for the Gamma symmetry
    rows), W = Z'Z, f = Z'y0 - d, restricted to its working set, and returns
    y = y0 + Z lam, x = L^-T y. Warm starts keep the previous working set.
    """

    implicit_box = True

    def __init__(self, lay, R, b, options):
        self.lay, self.options = lay, options
        self.L = _cholesky(R)
        self.eye = np.eye(lay.nv)             # the identity Hessian, once (26 MB at nv = 1809)
        self.y0 = self._l_solve(b.ravel()[:, None])[:, 0]
        self.Z = np.zeros((lay.nv, 0))
        self.d = np.zeros(0)
        self.free = np.zeros(0, bool)
        self.idle = np.zeros(0, int)          # consecutive solves with a zero multiplier, per row
        self.prev = None
        self.n_constraints = 0
        self._append(lay.E, np.zeros(lay.E.shape[0]), free=True)

    def _blocks(self, X):
        p = self.lay.p
        return [X[i * p:(i + 1) * p] for i in range(self.lay.nc)]

    def _l_solve(self, X, trans='N'):
        """Block-wise L^-1 X (or L^-T X), X (nv, r)."""
        return np.vstack([sla.solve_triangular(self.L, blk, lower=True, trans=trans, check_finite=False)
                          for blk in self._blocks(X)])

    def _append(self, C, d, free=False):
        if not len(d):
            return
        Zn = self._l_solve(np.ascontiguousarray(C.T))
        s = 1.0 / np.maximum(np.linalg.norm(Zn, axis=0), 1e-300)
        self.Z = np.hstack([self.Z, Zn * s])
        self.d = np.concatenate([self.d, d * s])
        self.free = np.concatenate([self.free, np.full(len(d), free)])

    @property
    def n_rows(self):
        """Rows held in the working set (cuts, box rows and Gamma symmetry)."""
        return len(self.d)

    def add(self, C, d):
        self._append(C, d)

    def solve(self):
        up = np.where(self.free, self.d, np.inf)
        qp = QP(self.eye, -self.y0, np.ascontiguousarray(self.Z.T), self.d, up)
        res = solve_qp(qp, self.options.solver, warm_start=self.prev, tol=self.options.tol,
                       time_limit=self.options.time_limit)
        self.n_constraints = len(self.d)
        if not res.ok:
            return None, res.status
        self.prev = res
        x = self._l_solve(res.x[:, None], trans='T')[:, 0]
        self._prune(res)
        return x, res.status

    def _prune(self, res):
        """Drop inequality rows whose multiplier has been zero for ``prune_rounds`` solves.

        DAQP's work per iteration grows with the rows it checks, and most cuts of the early
        rounds are inactive at the optimum. A dropped row that is violated again is found
        and cut again by the next search (the last solution stays optimal without it).
        """
        before = np.zeros(len(res.y), int)          # rows appended since the last solve: 0
        before[:len(self.idle)] = self.idle
        self.idle = np.where(res.y == 0.0, before + 1, 0)    # DAQP: exact 0 off the working set
        keep = self.free | (self.idle < self.options.prune_rounds)
        if not self.options.prune_rounds or keep.all():
            return
        self.Z, self.d, self.free, self.idle = self.Z[:, keep], self.d[keep], self.free[keep], self.idle[keep]
        self.prev = replace(res, y=res.y[keep])


def _cholesky(Pb):
    """Lower Cholesky factor; a tiny diagonal jitter rescues a numerically singular Gram."""
    jitter = 0.0
    base = max(float(np.trace(Pb)) / len(Pb), 1e-300)
    for _ in range(8):
        try:
            return np.linalg.cholesky(Pb + jitter * np.eye(len(Pb)) if jitter else Pb)
        except np.linalg.LinAlgError:
            jitter = base * (1e-14 if jitter == 0 else 100 * jitter / base)
    raise InputError('gram', 'Gram matrix is not positive definite; add ridge regularisation')


# ---------------------------------------------------------------------------------- passive loop
def _passive(gram, R, options):
    method = 'dual' if options.method == 'auto' else options.method
    lay = _Layout(gram, options)
    if method == 'ipm':
        return _passive_ipm(gram, R, lay, options)
    # 'auto', MIMO: the exchange method while few rows bind (it is fastest then), the interior
    # point method once the working set outgrows both nv * _SWITCH_FRACTION and _SWITCH_ROWS rows
    # (DAQP's work per round grows with the rows; the interior point's does not).
    switch_at = max(lay.nv * _SWITCH_FRACTION, _SWITCH_ROWS) if options.method == 'auto' and lay.nc > 1 else np.inf
    timings = {'solve': 0.0, 'cuts': 0.0, 'certificate': 0.0}
    t0 = time.perf_counter()
    engine = (_PrimalEngine if method == 'primal' else _DualEngine)(lay, R, gram.b, options)
    cuts = _Cuts(lay, options, engine.implicit_box)
    timings['solve'] += time.perf_counter() - t0
    state = _LoopState(options.eps)
    x, cert, rounds = None, None, 0
    for rounds in range(1, options.max_rounds + 1):
        t0 = time.perf_counter()
        x_new, qst = engine.solve()
        t1 = time.perf_counter()
        timings['solve'] += t1 - t0
        if x_new is None:
            state.status = f'solver_failed: {qst.value}'
            break
        x = x_new
        H, G = lay.unpack(x)
        C, d = cuts.violated(x, H, G)
        if not len(d):
            # Nothing violated beyond tolerance: certify the projected controller.
            Hf, cert, failing = _certified(lay, x, options, timings)
            if cert.certified:
                state.status = 'certified'
                break
            C, d = state.after_failed_certificate(cuts, Hf, cert, failing, options.max_cuts_per_round)
            if state.stalled:
                break
        engine.add(C, d)
        timings['cuts'] += time.perf_counter() - t1
        if engine.n_rows > switch_at:
            switch_at = np.inf                      # once: if the IPM fails, the exchange goes on
            res = _passive_ipm(gram, R, lay, options)
            for k in timings:
                timings[k] += res.timings[k]
            if res.status == 'certified':
                return replace(res, rounds=rounds + res.rounds, timings=timings,
                               solver=f'auto: {options.solver}/dual, then {res.solver}')
    else:
        state.status = f'not_certified: no certificate after {options.max_rounds} rounds'
    return _result(gram, lay, options, x, cert, state, rounds, engine.n_constraints, timings, method)


def lmi_angles(m, options):
    """Angles where the interior-point method imposes F >= eps I from the start, and their grids.

    A uniform grid of the power of two >= ipm_grid_factor * m intervals, and Theorem 1's q pi / M
    unless that grid is already at least as fine (then the samples are kept by the lift or by
    repair LMIs, see :func:`_passive_ipm`; their extra blocks would cost per iteration and stop
    nothing the finer grid does not). ipm_grid_factor = 0: Theorem 1's samples alone.

    Returns
    -------
    angles : (na,) ndarray [rad]. grids : tuple of int (the L of the grids pi q / L).
    """
    grid = np.linspace(0.0, np.pi, options.grid_M + 1)
    if not options.ipm_grid_factor:
        return grid, (options.grid_M,)
    n = _power_of_two_at_least(options.ipm_grid_factor * m)
    uniform = np.linspace(0.0, np.pi, n + 1)
    if n >= options.grid_M:
        return uniform, (n,)
    far = np.min(np.abs(uniform[:, None] - grid[None, :]), axis=1) > 1e-9 * np.pi / n
    return np.concatenate([grid, uniform[far]]), (options.grid_M, n)


def _sample_violations(H, options):
    """Theorem 1's angles q pi / M where lambda_min F < eps: (angles, lambda).

    To 1e-7 eps (plus F's round-off), above the interior-point method's residuals where the
    samples are its LMIs (~1e-8 of the levels' norm) and within what the tests hold it to (1e-6).
    """
    th, F = fir_hermitian(H, options.grid_M)
    lam = _lam_min(F)
    bad = np.flatnonzero(lam < options.eps * (1.0 - 1e-7) - 1e-12 * _scale_of(H))
    return th[bad], lam[bad]


def _passive_ipm(gram, R, lay, options):
    """Theorem 1's sampled LMIs solved as exact 3x3 cones by the interior-point method (:mod:`.lmi_ipm`).

    The LMIs start at :func:`lmi_angles`. An exchange method that hands over passes neither its
    cut angles (they cost per iteration and saved none on three bench data sets: 24-28 iterations
    against 23-26) nor its iterate (no better a start than the IPM's own). A solution is taken
    when it is certified and meets Theorem 1's samples (which need not be LMIs here). Otherwise
    it is lifted (:func:`_lifted`) if that costs at most (1 + lift_gap) x the first solve's lower
    bound; failing that, :func:`_repair_lmis` adds LMIs at the dips, failing angles and violated
    samples, and the problem is solved again (a new round).
    """
    timings = {'solve': 0.0, 'cuts': 0.0, 'certificate': 0.0}
    t0 = time.perf_counter()
    n_search = search_intervals(lay.m, options)
    tol_f = options.eps * _VIOLATION_FRACTION
    angles, grids = lmi_angles(lay.m, options)
    op = Theorem1Map(lay.m, lay.nc, angles, np.full(len(angles), options.eps), grids)
    perm = op.perm                                                   # x_layout[perm] = x_op
    # The cost scaled to unit mean curvature: the IPM's starting point and tolerances are then
    # on the scale of F (the solution does not change).
    scale = max(float(np.trace(R)) / len(R), 1e-300)
    # blockdiag(R, ..., R) in the operator's order (k, i, j), Gamma as k = m: delta_ia R[(k, j), (l, b)]
    R4 = (R / scale).reshape(lay.m + 1, lay.nc, lay.m + 1, lay.nc)
    P6 = np.zeros((lay.m + 1, lay.nc, lay.nc, lay.m + 1, lay.nc, lay.nc))
    for i in range(lay.nc):
        P6[:, i, :, :, i, :] = R4
    P = P6.reshape(lay.nv, lay.nv)
    q = -gram.b.ravel()[perm] / scale
    E, lb, ub = lay.E[:, perm], lay.lb[perm], lay.ub[perm]
    L = _cholesky(R)                        # the unconstrained fit, block by block: the IPM's start
    x_free = sla.cho_solve((L, True), gram.b.T, check_finite=False).T.ravel()[perm]
    timings['solve'] += time.perf_counter() - t0
    state = _LoopState(options.eps)
    x, cert, rounds, lower, lifted = None, None, 0, np.nan, False
    for rounds in range(1, min(options.max_rounds, _IPM_ROUNDS) + 1):
        t0 = time.perf_counter()
        res = solve_lmi_qp(P, q, E, op, lb, ub, tol=max(options.tol, _IPM_FEAS_TOL), gap_tol=_IPM_GAP_TOL,
                           x0=x_free)
        timings['solve'] += time.perf_counter() - t0
        if not res.ok:
            state.status = f'solver_failed: {res.status}'
            x = None
            break
        x = np.empty(lay.nv)
        x[perm] = res.x
        if rounds == 1:
            # Every LMI of the first solve is at eps, so it relaxes F >= eps I on all of [0, pi]:
            # its cost less the duality gap (in cost units) bounds that problem's optimum below.
            lower = gram.cost(x.reshape(lay.nc, lay.p)) - 2.0 * scale * res.gap / gram.n
        outcome, x, verdict = _examine(gram, lay, x, options, timings, (1.0 + options.lift_gap) * lower)
        cert = verdict.cert
        if outcome != 'repair':
            state.status, lifted = 'certified', outcome == 'lifted'
            break
        t1 = time.perf_counter()
        angles, levels = _repair_lmis(verdict.H, verdict.failing, op.angles, options, n_search, tol_f)
        samples = verdict.samples
        fresh = _new_angles(np.concatenate([op.angles, angles]), samples, np.pi / n_search)
        angles = np.concatenate([angles, samples[fresh]])
        levels = np.concatenate([levels, np.full(len(fresh), options.eps)])
        timings['cuts'] += time.perf_counter() - t1
        if not len(angles):
            state.status = (f'not_certified: certificate bound {cert.bound:.3g} and no dip or failing '
                            f'angle left to add')
            break
        op = op.extended(angles, levels)
    else:
        state.status = f'not_certified: no certificate after {rounds} interior-point solves'
    n_rows = (op.n_blocks - 1) * lay.nc + int(np.sum(np.isfinite(lay.lb)) + np.sum(np.isfinite(lay.ub)))
    out = _result(gram, lay, options, x, cert, state, rounds, n_rows, timings, 'ipm')
    return replace(out, lower_bound=float(lower), solver='ipm + lift' if lifted else out.solver)


@dataclass(frozen=True)
class _Verdict:
    """A controller's certificate, its failing angles and Theorem 1's samples it violates."""

    H: np.ndarray
    cert: object
    failing: np.ndarray
    samples: np.ndarray

    @property
    def ok(self):
        return self.cert.certified and not len(self.samples)


def _verdict(lay, x, options, timings):
    H, cert, failing = _certified(lay, x, options, timings)
    return _Verdict(H, cert, failing, _sample_violations(H, options)[0])


def _examine(gram, lay, x, options, timings, max_cost):
    """An interior-point solution's outcome: ('certified' | 'lifted' | 'repair', x, verdict).

    Taken as it is when certified and meeting Theorem 1's samples; else lifted (:func:`_lifted`)
    when the lifted controller passes at a cost <= max_cost; else 'repair' with x's own verdict.
    """
    t0 = time.perf_counter()
    H, G = _finalise(lay, x)
    th, lam = min_eig_grid(H, options.certificate_grid)
    timings['cuts'] += time.perf_counter() - t0
    verdict = None
    if lam.min() >= 0.0:                     # below 0 on the grid the certificate fails for sure
        verdict = _verdict(lay, x, options, timings)
        if verdict.ok:
            return 'certified', x, verdict
    if options.lift_gap > 0:
        x_lift = _lifted(gram, lay, H, G, th, lam, options, timings, max_cost)
        if x_lift is not None:
            lifted = _verdict(lay, x_lift, options, timings)
            if lifted.ok:
                return 'lifted', x_lift, lifted
    return 'repair', x, verdict or _verdict(lay, x, options, timings)


def _lifted(gram, lay, H, G, th, lam, options, timings, max_cost):
    """The controller (H, G) with its dips lifted by Fejer bumps (:mod:`.lift`), as a layout x, if
    that costs at most max_cost; else None (also when nothing needs lifting).

    ``th``, ``lam``: lambda_min F of H on the certificate's grid. The bumps sit at the rows'
    local minima and the violated samples (:func:`_lift_rows`), with widths m, m/2, m/4, m/8,
    and a uniform lift; they go on the diagonal of H_k within its box bounds.
    """
    t0 = time.perf_counter()
    rows, levels, lam_rows, centres = _lift_rows(H, th, lam, options)
    out = None
    if len(rows):
        widths = sorted({n for n in (lay.m, lay.m // 2, lay.m // 4, lay.m // 8) if n >= 2})
        C = fejer_bumps(lay.m, centres, widths)
        theta = pack_theta(H, G)
        # Delta theta_i = C' alpha at the diagonal entries H_k[i, i]: positions k nc + i of theta_i.
        idx = [np.arange(lay.m) * lay.nc + i for i in range(lay.nc)]
        Q = sum(C @ gram.R[np.ix_(j, j)] @ C.T for j in idx) * (2.0 / gram.n)
        f = sum(C @ (gram.R @ theta[i] - gram.b[i])[j] for i, j in enumerate(idx)) * (2.0 / gram.n)
        # Room for the added coefficients within the box (a clipped lift would not lift).
        diag = np.array([theta[i, j] for i, j in enumerate(idx)])
        lb = np.array([lay.lb[i * lay.p + j] for i, j in enumerate(idx)])
        ub = np.array([lay.ub[i * lay.p + j] for i, j in enumerate(idx)])
        alpha = lift_weights(lam_rows, rows, levels, C, Q, f, tol=options.tol,
                             coef_bounds=(np.max(lb - diag, axis=0), np.min(ub - diag, axis=0)))
        if alpha is not None:
            lifted = theta.copy()
            for i, j in enumerate(idx):
                lifted[i, j] += C.T @ alpha
            if gram.cost(lifted) <= max_cost:
                out = lifted.ravel()
    timings['cuts'] += time.perf_counter() - t0
    return out


def _lift_rows(H, th, lam, options):
    """Rows of the lift QP: (angles, levels, lambda_min F there, bump centres).

    The certificate-grid angles below eps (1 - _VIOLATION_FRACTION), to reach eps plus the most
    F can fall between two grid angles (so that the certificate, which bounds F between them,
    can pass), every few of them where there are very many; and Theorem 1's samples below eps,
    to reach eps. F pinned at about eps over a band (second-order M_r) is left as it is: the
    certificate decides there, and lifting it would cost without need. Bumps are centred at
    the local minima below that threshold, the deepest first, then at the samples.
    """
    low = options.eps * (1.0 - _VIOLATION_FRACTION)
    below = np.flatnonzero(lam < low)
    minima = local_minima(th, lam)
    minima = minima[lam[minima] < low]
    if len(below) > _LIFT_ROWS:
        below = np.union1d(below[::-(-len(below) // _LIFT_ROWS)], minima)
    samples, lam_samples = _sample_violations(H, options)
    level = options.eps + _inter_grid_fall(H, th[1] - th[0])
    cap = options.max_cuts_per_round
    centres = th[minima[np.argsort(lam[minima], kind='stable')][:cap]]
    centres = np.concatenate([centres, samples[:max(0, cap - len(centres))]])
    return (np.concatenate([th[below], samples]),
            np.concatenate([np.full(len(below), level), np.full(len(samples), options.eps)]),
            np.concatenate([lam[below], lam_samples]), centres)


def _inter_grid_fall(H, h):
    """How far F can fall within h/2 of a grid angle: L2 h^2 / 8, L2 = 2 sum_k k^2 ||H_k||_2 (a
    bound on ||F''||, as in the certificate)."""
    k = np.arange(H.shape[0], dtype=float)
    return 2.0 * float(np.sum(k ** 2 * np.linalg.norm(H, ord=2, axis=(1, 2)))) * h ** 2 / 8.0


def _certified(lay, x, options, timings):
    """H of the projected controller, its certificate and failing angles (timed)."""
    H, G = _finalise(lay, x)
    t0 = time.perf_counter()
    cert, failing = certify_detail(H, G, options.certificate_grid)
    timings['certificate'] += time.perf_counter() - t0
    return H, cert, failing


def _repair_lmis(H, failing, have, options, n_search, tol_f):
    """New LMI angles and levels after a failed certificate.

    Every dip of lambda_min F below eps on the search grid (refined) and the certificate's worst
    failing angles join. A dip of depth d = eps - lambda there shows how far F falls next to the
    LMIs, so its new LMI asks for eps + _DIP_LIFT d, leaving that room (measured on the bench's
    synthetic case, eps 1e-4: the dips shrank 7x per round with the lift, 2x without).
    """
    cap = options.max_cuts_per_round
    dips, Fd = find_dips(H, options.eps, n_search, tol_f + 1e-12 * _scale_of(H), 4 * cap)
    fail = np.asarray(failing, float)
    Ff = direct_hermitian(H, fail, derivative=False)
    fail_lam = _lam_min(Ff)
    fail, fail_lam = fail[np.argsort(fail_lam, kind='stable')[:cap]], np.sort(fail_lam)[:cap]
    angles = np.concatenate([dips, fail])
    lam = np.concatenate([_lam_min(Fd), fail_lam]) if len(dips) else fail_lam
    keep = _new_angles(have, angles, np.pi / n_search)
    depth = np.maximum(0.0, options.eps - lam[keep])
    return angles[keep], options.eps + _DIP_LIFT * depth


def _new_angles(have, extra, spacing):
    """Indices of the angles of ``extra`` (once each) farther than spacing / 16 from ``have`` and
    from each other: nearly repeated LMIs only make the interior-point method's problem degenerate."""
    out = []
    taken = np.sort(np.asarray(have, float))
    for idx in np.argsort(np.asarray(extra, float), kind='stable'):
        a = extra[idx]
        i = np.searchsorted(taken, a)
        near = [taken[j] for j in (i - 1, i) if 0 <= j < len(taken)]
        if all(abs(a - t) > spacing / 16 for t in near):
            out.append(idx)
            taken = np.insert(taken, i, a)
    return np.array(out, int)


def _result(gram, lay, options, x, cert, state, rounds, n_constraints, timings, method):
    """Project the last iterate, certify it (unless already done) and wrap it up."""
    failed = x is None
    if failed:
        x = np.zeros(lay.nv)
    H, G = _finalise(lay, x)
    if cert is None or state.status != 'certified':
        t2 = time.perf_counter()
        cert = certify(H, G, options.certificate_grid)
        timings['certificate'] += time.perf_counter() - t2
    # Without a solution (the solver failed first) zero gains are passive but not a result.
    status = 'certified' if cert.certified and not failed else state.status
    return SynthesisResult(H=H, Gamma=G, certificate=cert,
                           objective=gram.cost(x.reshape(lay.nc, lay.p)), status=status,
                           rounds=rounds, n_constraints=n_constraints, timings=timings,
                           solver='ipm' if method == 'ipm' else f'{options.solver}/{method}')


class _LoopState:
    """Status and the locally raised margin of the exchange loop after failed certificates."""

    def __init__(self, eps):
        self.eps = eps
        self.margin = eps
        self.status = 'not_certified'
        self.stalled = False

    def after_failed_certificate(self, cuts, H, cert, failing, max_cuts):
        """Cuts F >= margin where the certificate failed, with the margin raised each time."""
        if cert.gamma_min_eig < 0 or not cert.gamma_symmetric:
            return self._stall('Gamma is not symmetric PSD after projection')
        if not len(failing):
            return self._stall(f'certificate bound {cert.bound:.3g} without failing intervals')
        scale = _scale_of(H)
        self.margin = max(_MARGIN_GROWTH * self.margin, self.eps + 2.0 * abs(cert.bound), 1e-9 * scale)
        if self.margin > 1e-2 * scale:
            return self._stall(f'certificate bound {cert.bound:.3g}; margin {self.margin:.3g} needed '
                               f'is too large')
        lam = _lam_min(direct_hermitian(H, failing, derivative=False))
        pick = failing[np.argsort(lam, kind='stable')[:max_cuts]]
        return cuts.at_angles(H, pick, self.margin)

    def _stall(self, reason):
        self.stalled = True
        self.status = f'not_certified: {reason}'
        return np.zeros((0, 0)), np.zeros(0)


def _finalise(lay, x):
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

