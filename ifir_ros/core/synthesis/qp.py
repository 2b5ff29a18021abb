"""Solver-independent convex quadratic programs and their backends.

Problem form (the OSQP convention)::

    minimise    0.5 x' P x + q' x
    subject to  l <= A x <= u          (equality rows: l == u)
                lb <= x <= ub          (optional simple bounds)

Duals follow the same convention for every backend: at a KKT point
``P x + q + A' y + y_bounds = 0`` with ``y > 0`` on an active upper side and ``y < 0`` on an
active lower side. Solver failure is a :class:`QPStatus` in the result; only misuse (wrong
shapes, unknown solver) raises.
"""
import enum
import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ifir_ros.core.errors import InputError

__all__ = ['QP', 'QPResult', 'QPStatus', 'solve_qp', 'SOLVERS']

SOLVERS = ('daqp', 'osqp', 'piqp', 'clarabel')
_INF = 1e20   # finite stand-in for infinity where a backend needs one (DAQP, OSQP, PIQP)


class QPStatus(enum.Enum):
    """Outcome of a QP solve, common to all backends."""

    SOLVED = 'solved'
    SOLVED_INACCURATE = 'solved_inaccurate'
    PRIMAL_INFEASIBLE = 'primal_infeasible'
    DUAL_INFEASIBLE = 'dual_infeasible'
    MAX_ITER = 'max_iter'
    FAILED = 'failed'


@dataclass(frozen=True)
class QP:
    """A convex QP ``min 0.5 x'Px + q'x  s.t.  l <= Ax <= u,  lb <= x <= ub``.

    Attributes
    ----------
    P : (n, n) ndarray or scipy.sparse matrix. Symmetric positive semidefinite.
    q : (n,) ndarray.
    A : (k, n) ndarray or scipy.sparse matrix, or None (no general rows).
    l, u : (k,) ndarray. Row bounds; +-inf allowed, ``l == u`` marks an equality row.
    lb, ub : (n,) ndarray or None. Simple bounds on x; +-inf allowed.
    """

    P: object
    q: np.ndarray
    A: object = None
    l: np.ndarray = None
    u: np.ndarray = None
    lb: np.ndarray = None
    ub: np.ndarray = None

    def __post_init__(self):
        n = len(np.asarray(self.q))
        if self.P.shape != (n, n):
            raise InputError('P', f'shape {self.P.shape} does not match q of length {n}')
        k = self.n_rows
        if k:
            if self.A.shape[1] != n:
                raise InputError('A', f'has {self.A.shape[1]} columns, expected {n}')
            for name in ('l', 'u'):
                v = getattr(self, name)
                if v is None or np.shape(v) != (k,):
                    raise InputError(name, f'must have shape ({k},)')
            if np.any(np.asarray(self.l) > np.asarray(self.u)):
                raise InputError('l', 'l > u in some row')
        for name in ('lb', 'ub'):
            v = getattr(self, name)
            if v is not None and np.shape(v) != (n,):
                raise InputError(name, f'must have shape ({n},)')

    @property
    def n(self):
        """Number of variables."""
        return len(self.q)

    @property
    def n_rows(self):
        """Number of general constraint rows."""
        return 0 if self.A is None else self.A.shape[0]

    def bounds(self):
        """Simple bounds as two (n,) arrays, +-inf where absent."""
        lb = np.full(self.n, -np.inf) if self.lb is None else np.asarray(self.lb, float)
        ub = np.full(self.n, np.inf) if self.ub is None else np.asarray(self.ub, float)
        return lb, ub

    def dense_A(self):
        """(k, n) dense copy of A (zero rows when A is None)."""
        if self.A is None:
            return np.zeros((0, self.n))
        return self.A.toarray() if sp.issparse(self.A) else np.asarray(self.A, float)

    def dense_P(self):
        """(n, n) dense copy of P."""
        return self.P.toarray() if sp.issparse(self.P) else np.asarray(self.P, float)

    def objective(self, x):
        """0.5 x'Px + q'x."""
        return float(0.5 * x @ (self.P @ x) + self.q @ x)

    def violation(self, x):
        """Largest violation of any row or bound at x (0 when feasible)."""
        lb, ub = self.bounds()
        v = max(0.0, float(np.max(lb - x, initial=0)), float(np.max(x - ub, initial=0)))
        if self.n_rows:
            ax = self.A @ x
            v = max(v, float(np.max(self.l - ax, initial=0)), float(np.max(ax - self.u, initial=0)))
        return v


@dataclass(frozen=True)
class QPResult:
    """Solution of a QP.

    Attributes
    ----------
    x : (n,) ndarray. Primal solution (NaN when the solver produced none).
    y : (k,) ndarray. Duals of the rows of A (sign convention in the module docstring).
    y_bounds : (n,) ndarray. Duals of the simple bounds.
    status : QPStatus.
    obj : float. 0.5 x'Px + q'x at x.
    iterations : int.
    seconds : float. Wall-clock time of the backend call including setup [s].
    solver : str.
    """

    x: np.ndarray
    y: np.ndarray
    y_bounds: np.ndarray
    status: QPStatus
    obj: float
    iterations: int
    seconds: float
    solver: str

    @property
    def ok(self):
        """True when the status is SOLVED."""
        return self.status is QPStatus.SOLVED


def solve_qp(qp, solver='daqp', warm_start=None, tol=1e-9, time_limit=0.0):
    """Solve ``qp`` with the named backend.

    Parameters
    ----------
    qp : QP
    solver : {'daqp', 'osqp', 'piqp', 'clarabel'}
    warm_start : QPResult or (n,) ndarray, optional. Previous solution; rows appended since
        are given zero duals. Used by DAQP (initial working set from the constraints active at
        x) and OSQP (x and y); ignored by the interior-point methods (which gain little).
    tol : float. Feasibility / optimality tolerance passed to the backend.
    time_limit : float >= 0. Wall-clock limit of the backend call [s], 0 for none (OSQP and
        DAQP honour it; the result's status then says how far it got).

    Returns
    -------
    QPResult
    """
    if solver not in _BACKENDS:
        raise InputError('solver', f'unknown QP solver {solver!r}; choose one of {SOLVERS}')
    if not tol > 0:
        raise InputError('tol', 'must be > 0')
    if not (time_limit >= 0 and np.isfinite(time_limit)):
        raise InputError('time_limit', 'must be finite and >= 0')
    x0, y0 = _warm_vectors(qp, warm_start)
    t0 = time.perf_counter()
    x, y, yb, status, iters = _BACKENDS[solver](qp, x0, y0, tol, float(time_limit))
    seconds = time.perf_counter() - t0
    x = np.asarray(x, float)
    obj = qp.objective(x) if np.all(np.isfinite(x)) else float('nan')
    return QPResult(x=x, y=np.asarray(y, float), y_bounds=np.asarray(yb, float), status=status,
                    obj=obj, iterations=int(iters), seconds=seconds, solver=solver)


def _warm_vectors(qp, warm_start):
    if warm_start is None:
        return None, None
    if isinstance(warm_start, QPResult):
        x0, y_old = warm_start.x, warm_start.y
    else:
        x0, y_old = np.asarray(warm_start, float), np.zeros(0)
    if np.shape(x0) != (qp.n,):
        raise InputError('warm_start', f'x has shape {np.shape(x0)}, expected ({qp.n},)')
    y0 = np.zeros(qp.n_rows)
    k = min(len(y_old), qp.n_rows)
    y0[:k] = y_old[:k]    # rows are only ever appended between exchange rounds
    return x0, y0


def _clip_inf(v):
    return np.clip(np.asarray(v, float), -_INF, _INF)


def _nan_result(qp, status):
    return np.full(qp.n, np.nan), np.zeros(qp.n_rows), np.zeros(qp.n), status, 0


# ---------------------------------------------------------------------------------------- DAQP
_DAQP_STATUS = {1: QPStatus.SOLVED, 2: QPStatus.SOLVED, -1: QPStatus.PRIMAL_INFEASIBLE,
                -3: QPStatus.DUAL_INFEASIBLE, -4: QPStatus.MAX_ITER}


def _solve_daqp(qp, x0, y0, tol, time_limit=0.0):
    import daqp
    lb, ub = qp.bounds()
    A = np.ascontiguousarray(qp.dense_A())
    bu = np.concatenate([_clip_inf(ub), _clip_inf(qp.u if qp.n_rows else [])])
    bl = np.concatenate([_clip_inf(lb), _clip_inf(qp.l if qp.n_rows else [])])
    sense = np.zeros(len(bu), dtype=np.int32)
    sense[bu == bl] = 5                                      # equality rows and fixed variables
    kwargs = dict(primal_tol=tol, dual_tol=tol, iter_limit=100000, time_limit=time_limit)
    if y0 is not None and np.any(y0 != 0) and np.all(np.isfinite(y0)):
        # The previous multipliers' signs give DAQP the previous working set exactly, which a
        # working set rebuilt from the constraints active at x only approximates.
        kwargs['dual_start'] = np.concatenate([np.zeros(qp.n), np.asarray(y0, float)])
    elif x0 is not None and np.all(np.isfinite(x0)):
        # DAQP builds its initial working set from the constraints active at the guess.
        kwargs['primal_start'] = np.asarray(x0, float)
    H = np.ascontiguousarray(qp.dense_P())
    x, _, flag, info = daqp.solve(H, np.asarray(qp.q, float), A, bu, bl, sense, **kwargs)
    status = _DAQP_STATUS.get(int(flag), QPStatus.FAILED)
    lam = np.asarray(info['lam'], float)
    return x, lam[qp.n:], lam[:qp.n], status, info['iterations']


# ---------------------------------------------------------------------------------------- OSQP
def _stacked_rows(qp):
    """A with the simple bounds appended as identity rows (OSQP, Clarabel have no bounds)."""
    lb, ub = qp.bounds()
    has = np.isfinite(lb) | np.isfinite(ub)
    idx = np.flatnonzero(has)
    A = sp.csc_matrix(qp.A) if qp.n_rows else sp.csc_matrix((0, qp.n))
    E = sp.csc_matrix((np.ones(len(idx)), (np.arange(len(idx)), idx)), shape=(len(idx), qp.n))
    l = np.concatenate([qp.l if qp.n_rows else [], lb[idx]])
    u = np.concatenate([qp.u if qp.n_rows else [], ub[idx]])
    return sp.vstack([A, E], format='csc'), l, u, idx


def _split_duals(qp, y_all, idx):
    yb = np.zeros(qp.n)
    yb[idx] = y_all[qp.n_rows:]
    return y_all[:qp.n_rows], yb


def _solve_osqp(qp, x0, y0, tol, time_limit=0.0):
    import osqp
    A, l, u, idx = _stacked_rows(qp)
    P = sp.triu(sp.csc_matrix(qp.P), format='csc')
    solver = osqp.OSQP()
    solver.setup(P, np.asarray(qp.q, float), A, _clip_inf(l), _clip_inf(u), eps_abs=tol,
                 eps_rel=tol, polishing=True, verbose=False, max_iter=200000,
                 **({'time_limit': time_limit} if time_limit > 0 else {}))   # OSQP rejects 0
    if x0 is not None:
        y_all = np.zeros(A.shape[0])
        y_all[:qp.n_rows] = y0
        solver.warm_start(x=x0, y=y_all)
    res = solver.solve(raise_error=False)
    st = res.info.status_val
    S = osqp.SolverStatus
    status = {S.OSQP_SOLVED: QPStatus.SOLVED, S.OSQP_SOLVED_INACCURATE: QPStatus.SOLVED_INACCURATE,
              S.OSQP_PRIMAL_INFEASIBLE: QPStatus.PRIMAL_INFEASIBLE,
              S.OSQP_DUAL_INFEASIBLE: QPStatus.DUAL_INFEASIBLE,
              S.OSQP_MAX_ITER_REACHED: QPStatus.MAX_ITER,
              S.OSQP_TIME_LIMIT_REACHED: QPStatus.MAX_ITER}.get(st, QPStatus.FAILED)
    if res.x is None or status in (QPStatus.PRIMAL_INFEASIBLE, QPStatus.DUAL_INFEASIBLE):
        return _nan_result(qp, status)
    y, yb = _split_duals(qp, np.asarray(res.y, float), idx)
    return res.x, y, yb, status, res.info.iter


# ---------------------------------------------------------------------------------------- PIQP
def _solve_piqp(qp, x0, y0, tol, time_limit=0.0):
    import piqp
    lb, ub = qp.bounds()
    A = qp.dense_A()
    eq = (qp.l == qp.u) if qp.n_rows else np.zeros(0, bool)
    solver = piqp.DenseSolver()
    solver.settings.eps_abs = tol
    solver.settings.eps_rel = tol
    solver.settings.max_iter = 500
    G = A[~eq]
    kw = {}
    if eq.any():
        kw.update(A=np.asfortranarray(A[eq]), b=np.asarray(qp.u)[eq])
    if G.shape[0]:
        kw.update(G=np.asfortranarray(G), h_l=np.asarray(qp.l)[~eq], h_u=np.asarray(qp.u)[~eq])
    solver.setup(np.asfortranarray(qp.dense_P()), np.asarray(qp.q, float), x_l=lb, x_u=ub, **kw)
    st = solver.solve()
    S = piqp.Status
    status = {S.PIQP_SOLVED: QPStatus.SOLVED, S.PIQP_MAX_ITER_REACHED: QPStatus.MAX_ITER,
              S.PIQP_PRIMAL_INFEASIBLE: QPStatus.PRIMAL_INFEASIBLE,
              S.PIQP_DUAL_INFEASIBLE: QPStatus.DUAL_INFEASIBLE}.get(st, QPStatus.FAILED)
    r = solver.result
    y = np.zeros(qp.n_rows)
    if eq.any():
        y[eq] = np.asarray(r.y)
    if G.shape[0]:
        y[~eq] = np.asarray(r.z_u) - np.asarray(r.z_l)
    yb = np.asarray(r.z_bu) - np.asarray(r.z_bl)
    return np.asarray(r.x), y, yb, status, r.info.iter


# ------------------------------------------------------------------------------------ Clarabel
def _solve_clarabel(qp, x0, y0, tol, time_limit=0.0):
    import clarabel
    A, l, u, idx = _stacked_rows(qp)
    eq = l == u
    up = ~eq & np.isfinite(u)
    lo = ~eq & np.isfinite(l)
    # Cone form A_c x + s = b, s in (zero cone for equalities) x (nonnegative orthant).
    blocks = [A[eq], A[up], -A[lo]]
    Ac = sp.vstack(blocks, format='csc')
    b = np.concatenate([u[eq], u[up], -l[lo]])
    cones = []
    if eq.any():
        cones.append(clarabel.ZeroConeT(int(eq.sum())))
    if up.any() or lo.any():
        cones.append(clarabel.NonnegativeConeT(int(up.sum() + lo.sum())))
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_feas = settings.tol_gap_abs = settings.tol_gap_rel = tol
    settings.max_iter = 500
    P = sp.triu(sp.csc_matrix(qp.P), format='csc')
    sol = clarabel.DefaultSolver(P, np.asarray(qp.q, float), Ac, b, cones, settings).solve()
    S = clarabel.SolverStatus
    status = {S.Solved: QPStatus.SOLVED, S.AlmostSolved: QPStatus.SOLVED_INACCURATE,
              S.PrimalInfeasible: QPStatus.PRIMAL_INFEASIBLE,
              S.DualInfeasible: QPStatus.DUAL_INFEASIBLE,
              S.MaxIterations: QPStatus.MAX_ITER}.get(sol.status, QPStatus.FAILED)
    z = np.asarray(sol.z, float)
    y_all = np.zeros(A.shape[0])
    ne, nu = int(eq.sum()), int(up.sum())
    y_all[eq] = z[:ne]
    y_all[up] += z[ne:ne + nu]
    y_all[lo] -= z[ne + nu:]
    y, yb = _split_duals(qp, y_all, idx)
    return np.asarray(sol.x, float), y, yb, status, sol.iterations


_BACKENDS = {'daqp': _solve_daqp, 'osqp': _solve_osqp, 'piqp': _solve_piqp,
             'clarabel': _solve_clarabel}
