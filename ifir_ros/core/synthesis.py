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

Two solution methods share the same rows: ``primal`` assembles one :class:`~.qp.QP` per round for
the selected backend; ``dual`` factors blockdiag(R) once, adds box rows lazily, and solves the
small dual QP (one multiplier per active-candidate row) on the selected backend.
"""
import time
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla

from .errors import InputError
from .passivity import certify, fir_hermitian, local_minima, refine_minima, _lam_min
from .qp import QP, SOLVERS, solve_qp

__all__ = ['SynthesisOptions', 'SynthesisResult', 'synthesize_ifir', 'unpack_theta', 'pack_theta']

METHODS = ('auto', 'primal', 'dual')
_DENSE_CUT_FRACTION = 0.99     # dense-grid minima below eps * this get a cut (see _cut_rows)
_GRID_ESCALATION = (1, 4, 16)  # certificate grid multipliers tried when only the bound fails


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
    solver : {'daqp', 'osqp', 'piqp', 'clarabel'}. QP backend.
    method : {'auto', 'primal', 'dual'}. 'auto': primal for SISO, dual for MIMO (measured in
        bench/train_speed.py).
    max_rounds : int >= 1. Exchange rounds before giving up.
    certificate_grid : int >= 1024. Dense grid (intervals on [0, pi]) of the certificate.
    tol : float > 0. QP tolerance.
    max_cuts_per_round : int >= 1.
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
    max_cuts_per_round: int = 50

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
    status : str. 'certified', 'unconstrained', 'not_certified' (rounds exhausted or the bound
        failed on every grid tried) or 'solver_failed: <QP status>'.
    rounds : int. Solves performed.
    n_constraints : int. Rows in the last solve (box rows counted only where explicit).
    timings : dict. Seconds by stage ('solve', 'certificate', 'cuts').
    solver : str. e.g. 'daqp/primal'.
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
class _Rows:
    """Growing set of inequality rows C x >= d (plus fixed equality rows E x = 0)."""

    def __init__(self, nv):
        self.C = np.zeros((0, nv))
        self.d = np.zeros(0)
        self.sample_done = set()       # Theorem 1 sample indices q already present

    def add(self, C, d):
        if len(d):
            self.C = np.vstack([self.C, C])
            self.d = np.concatenate([self.d, d])


class _Layout:
    """Index maps and Theorem 1 data for x = [theta_0; ...; theta_{nc-1}]."""

    def __init__(self, gram, options):
        self.nc, self.m = gram.nc, gram.m
        self.p = gram.n_params
        self.nv = self.nc * self.p
        nc, m, p = self.nc, self.m, self.p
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


def _f_at(H, thetas):
    """F(theta) (r, nc, nc) at arbitrary angles by direct sums (r small)."""
    ph = np.exp(-1j * np.outer(thetas, np.arange(H.shape[0])))        # (r, m)
    G = np.einsum('rk,kij->rij', ph, H)
    return G + np.conj(np.swapaxes(G, 1, 2))


def _cut_rows(lay, H, Gamma, rows, options):
    """New violated rows (C, d): Theorem 1 samples, dense-grid minima, Gamma PSD."""
    eps = options.eps
    C, d = [], []
    # Theorem 1's sampled constraints, enforced to solver tolerance.
    thq, Fq = fir_hermitian(H, options.grid_M)
    lam_q = _lam_min(Fq)
    tol_q = max(1e-9, 1e-6 * eps)
    for q in np.flatnonzero(lam_q < eps - tol_q):
        if lay.nc == 1 and q in rows.sample_done:
            continue
        w, V = np.linalg.eigh(Fq[q])
        C.append(lay.f_cut(thq[q], V[:, 0].astype(complex)))
        d.append(eps)
        rows.sample_done.add(int(q))
    # Dense grid: local minima of lambda_min below a slightly relaxed eps (relaxed so a cut that
    # is already active at the solver's tolerance does not reappear).
    th, F = fir_hermitian(H, options.certificate_grid)
    lam = _lam_min(F)
    idx = local_minima(th, lam)
    idx = idx[lam[idx] < _DENSE_CUT_FRACTION * eps - 1e-14][:options.max_cuts_per_round]
    if len(idx):
        angles = refine_minima(th, lam, idx)
        for a, Fa in zip(angles, _f_at(H, angles)):
            w, V = np.linalg.eigh(Fa)
            C.append(lay.f_cut(a, V[:, 0]))
            d.append(eps)
    if lay.nc > 1:
        w, V = np.linalg.eigh(0.5 * (Gamma + Gamma.T))
        scale = max(1.0, float(np.max(np.abs(w))))
        for i in np.flatnonzero(w < -1e-10 * scale):
            C.append(lay.gamma_cut(V[:, i]))
            d.append(0.0)
    C = np.array(C).reshape(-1, lay.nv)
    return C, np.array(d, float)


def _initial_rows(lay, options):
    """SISO: Theorem 1's M + 1 sampled rows up front (the exchange loop adds the rest)."""
    rows = _Rows(lay.nv)
    if lay.nc == 1:
        thq = np.linspace(0.0, np.pi, options.grid_M + 1)
        C = np.zeros((len(thq), lay.nv))
        C[:, :lay.m] = 2.0 * np.cos(np.outer(thq, np.arange(lay.m)))
        rows.add(C, np.full(len(thq), options.eps))
        rows.sample_done.update(range(len(thq)))
    return rows


# ----------------------------------------------------------------------------------- solvers
class _PrimalEngine:
    """One QP per round on a backend: all box bounds explicit, rows appended, warm started."""

    def __init__(self, lay, Pb, qv, options):
        self.lay, self.options = lay, options
        self.P = sla.block_diag(*([Pb] * lay.nc))
        self.q = qv
        self.prev = None
        self.n_constraints = 0

    def solve(self, rows):
        lay = self.lay
        A = np.vstack([lay.E, rows.C])
        ne = lay.E.shape[0]
        l = np.concatenate([np.zeros(ne), rows.d])
        u = np.concatenate([np.zeros(ne), np.full(len(rows.d), np.inf)])
        qp = QP(self.P, self.q, A, l, u, lb=lay.lb, ub=lay.ub)
        res = solve_qp(qp, self.options.solver, warm_start=self.prev, tol=self.options.tol)
        self.n_constraints = qp.n_rows + int(np.sum(np.isfinite(lay.lb) | np.isfinite(lay.ub)))
        if not res.ok:
            return None, res.status
        self.prev = res
        return res.x, res.status


class _DualEngine:
    """Cutting planes through the dual: P = blockdiag(Pb) factored once, box rows added lazily.

    For rows C x >= d (multipliers lam >= 0) and E x = 0 (free), x(lam) = x_u + P^-1 C' lam with
    x_u = -P^-1 q, and lam minimises 0.5 lam' W lam - lam' (d - C x_u), W = C P^-1 C' = Z'Z with
    Z = L^-1 C' (Pb = L L'). Only rows ever found violated enter, so W stays small.
    """

    def __init__(self, lay, Pb, qv, options):
        self.lay, self.options = lay, options
        self.L = _cholesky(Pb)
        self.x_u = -self._pinv(qv)
        self.Z = np.zeros((lay.nv, 0))
        self.C = np.zeros((0, lay.nv))
        self.d = np.zeros(0)
        self.free = np.zeros(0, bool)
        self.n_rows_seen = 0
        self.box = set()
        self.lam = np.zeros(0)
        self._append(lay.E, np.zeros(lay.E.shape[0]), free=True)
        self.n_constraints = 0

    def _lsolve(self, X):
        """Block-wise L^-1 X for X (nv, r)."""
        p = self.lay.p
        return np.vstack([sla.solve_triangular(self.L, X[i * p:(i + 1) * p], lower=True)
                          for i in range(self.lay.nc)])

    def _pinv(self, v):
        p = self.lay.p
        return np.concatenate([sla.cho_solve((self.L, True), v[i * p:(i + 1) * p])
                               for i in range(self.lay.nc)])

    def _append(self, C, d, free=False):
        if not len(d):
            return
        self.C = np.vstack([self.C, C])
        self.d = np.concatenate([self.d, d])
        self.free = np.concatenate([self.free, np.full(len(d), free)])
        self.Z = np.hstack([self.Z, self._lsolve(C.T)])
        self.lam = np.concatenate([self.lam, np.zeros(len(d))])

    def _box_rows(self, x):
        lay = self.lay
        tol = 1e-9 * np.maximum(1.0, np.abs(lay.ub))
        up = np.flatnonzero(x > lay.ub + tol)
        lo = np.flatnonzero(x < lay.lb - tol)
        C, d = [], []
        for j, sign, bound in [(j, -1.0, lay.ub[j]) for j in up] + [(j, 1.0, lay.lb[j]) for j in lo]:
            if (j, sign) in self.box:
                continue
            self.box.add((j, sign))
            r = np.zeros(lay.nv)
            r[j] = sign
            C.append(r)
            d.append(sign * bound)
        return np.array(C).reshape(-1, lay.nv), np.array(d)

    def _dual_solve(self):
        W = self.Z.T @ self.Z
        W[np.diag_indices_from(W)] += 1e-13 * max(1.0, float(np.max(np.diag(W), initial=1.0)))
        f = -(self.d - self.C @ self.x_u)
        lb = np.where(self.free, -np.inf, 0.0)
        res = solve_qp(QP(W, f, lb=lb, ub=np.full(len(f), np.inf)), self.options.solver,
                       warm_start=self.lam, tol=self.options.tol)
        if res.ok:
            self.lam = np.where(self.free, res.x, np.maximum(res.x, 0.0))
        return res

    def solve(self, rows):
        new = slice(self.n_rows_seen, len(rows.d))
        self._append(rows.C[new], rows.d[new])
        self.n_rows_seen = len(rows.d)
        for _ in range(200):
            res = self._dual_solve()
            if not res.ok:
                return None, res.status
            x = self.x_u + self._pinv(self.C.T @ self.lam)
            Cb, db = self._box_rows(x)
            if not len(db):
                break
            self._append(Cb, db)
        self.n_constraints = len(self.d)
        return x, res.status


def _cholesky(Pb):
    """Lower Cholesky factor; a tiny diagonal jitter rescues a numerically singular Gram."""
    jitter = 0.0
    base = max(float(np.trace(Pb)) / len(Pb), 1e-300)
    for _ in range(8):
        try:
            return np.linalg.cholesky(Pb + jitter * np.eye(len(Pb)))
        except np.linalg.LinAlgError:
            jitter = base * (1e-14 if jitter == 0 else 100 * jitter / base)
    raise InputError('gram', 'Gram matrix is not positive definite; add ridge regularisation')


# ---------------------------------------------------------------------------------- passive loop
def _passive(gram, R, options):
    lay = _Layout(gram, options)
    method = options.method
    if method == 'auto':
        method = 'primal' if gram.nc == 1 else 'dual'
    Pb = 2.0 * R / gram.n                       # 0.5 x'Px + q'x + uu/n = mean squared cost
    qv = (-2.0 * gram.b / gram.n).ravel()
    timings = {'solve': 0.0, 'cuts': 0.0, 'certificate': 0.0}
    t0 = time.perf_counter()
    engine = (_PrimalEngine if method == 'primal' else _DualEngine)(lay, Pb, qv, options)
    rows = _initial_rows(lay, options)
    timings['solve'] += time.perf_counter() - t0
    status, x, rounds = 'not_certified', None, 0
    for rounds in range(1, options.max_rounds + 1):
        t0 = time.perf_counter()
        x_new, qst = engine.solve(rows)
        t1 = time.perf_counter()
        timings['solve'] += t1 - t0
        if x_new is None:
            status = f'solver_failed: {qst.value}'
            break
        x = x_new
        H, G = _finalise(lay, x)
        C, d = _cut_rows(lay, H, G, rows, options)
        timings['cuts'] += time.perf_counter() - t1
        if not len(d):
            break
        rows.add(C, d)
    if x is None:
        x = np.zeros(lay.nv)
    H, G = _finalise(lay, x)
    t0 = time.perf_counter()
    cert = _certify_escalating(H, G, options.certificate_grid)
    timings['certificate'] = time.perf_counter() - t0
    if cert.certified:
        status = 'certified'
    return SynthesisResult(H=H, Gamma=G, certificate=cert,
                           objective=gram.cost(x.reshape(lay.nc, lay.p)), status=status,
                           rounds=rounds, n_constraints=engine.n_constraints, timings=timings,
                           solver=f'{options.solver}/{method}')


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


def _certify_escalating(H, G, grid):
    """certify on the given grid; when the grid values pass but the inter-grid bound does not,
    retry on finer grids (the bound's remainder shrinks with the square of the step)."""
    cert = None
    for mult in _GRID_ESCALATION:
        cert = certify(H, G, grid * mult)
        if cert.certified or cert.min_eig_F <= 0:
            break
    return cert
