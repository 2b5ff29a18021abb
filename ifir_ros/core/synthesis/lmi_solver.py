"""Primal-dual interior-point method for convex QPs with small Hermitian PSD constraints.

Problem::

    minimise    0.5 x' P x + q' x
    subject to  E x = 0
                A_b(x) - C_b  >= 0    (Hermitian n x n, b = 0..nb-1: the LMIs)
                lb <= x <= ub         (finite entries only)

Method (as CVXOPT's ``coneqp``, Vandenberghe 2010): infeasible primal-dual path following with
Nesterov-Todd scaling, Mehrotra predictor-corrector, one step length for primal and dual, and the
normal equations ``K = P + A*(W^-1 . W^-1) A + diag(z / s)`` solved by Cholesky (the few equality
rows by a Schur complement). The start is centred (Z = mu0 S^-1) at the cost's minimiser (or a
given x0), each block of S raised into its cone on its own (:func:`_shifted`), so that the start's
residual sits only where x violates an LMI. The LMI operator
``A`` is supplied by the caller with ``apply``, ``adjoint`` and ``schur``, so a structured
problem (Theorem 1's trigonometric LMIs, :mod:`.lmi_map`) forms K from FFT-like sums instead of
n_blocks dense rank updates.

Operator protocol (``lmi``): ``n_blocks``, ``size``; ``apply(x) -> (nb, n, n)`` complex Hermitian;
``adjoint(Z) -> (nv,)`` with ``<Z, A(x)> = x' adjoint(Z)`` (``<X, Y> = Re tr(XY)``);
``schur(T, base) -> (nv, nv)`` the matrix of ``x -> adjoint(T A(x) T)`` for Hermitian PD blocks T,
plus ``base`` (only its lower triangle is read; the solver overwrites it).
"""
from contextlib import nullcontext
from dataclasses import dataclass
import os

import numpy as np
import scipy.linalg as sla
from threadpoolctl import ThreadpoolController

from ifir_ros.core.passivity.hermitian import lam_min_3x3

__all__ = ['LmiProblem', 'IpmSettings', 'IpmResult', 'solve_lmi_qp']

_STEP_FRACTION = 0.99     # of the distance to the cone boundary
_MIN_STEP = 1e-6          # a shorter step means round-off has taken over
_ACCEPT = 1e2             # the best iterate within this x the tolerances counts as 'optimal_inaccurate'
_JITTER = 1e-13           # relative diagonal regularisation of K (its trace / nv)
_THREADED_FACTOR = 1024   # K of at least this order is factored on two BLAS threads (see _Kkt)


@dataclass(frozen=True)
class LmiProblem:
    """The problem of the module docstring.

    Attributes
    ----------
    P : (nv, nv) ndarray. Symmetric positive semidefinite, best scaled to O(1) curvature.
    q : (nv,) ndarray.
    E : (ne, nv) array_like. Equality rows (E x = 0); ne may be 0. Stored as a float (ne, nv) array.
    lmi : operator (see the module docstring), with right-hand sides ``lmi.C`` (nb, n, n).
    lb, ub : (nv,) array_like. Simple bounds (+-inf where absent). Stored as float arrays.
    """

    P: np.ndarray
    q: np.ndarray
    E: np.ndarray
    lmi: object
    lb: np.ndarray
    ub: np.ndarray

    def __post_init__(self):
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731 (frozen dataclass)
        set_('E', np.asarray(self.E, float).reshape(-1, len(self.q)))
        set_('lb', np.asarray(self.lb, float))
        set_('ub', np.asarray(self.ub, float))


@dataclass(frozen=True)
class IpmSettings:
    """When :func:`solve_lmi_qp` stops, and where it starts.

    Attributes
    ----------
    tol : float. Relative primal and dual residuals at which the iterate is optimal.
    gap_tol : float. Relative duality gap at which it is optimal: the cost's relative accuracy
        (the LMIs hold strictly at every iterate, up to the primal residual).
    max_iter : int. Iterations at most.
    mu0 : float. Complementarity of the (centred) starting point.
    """

    tol: float = 1e-8
    gap_tol: float = 1e-6
    max_iter: int = 60
    mu0: float = 1.0


@dataclass(frozen=True)
class IpmResult:
    """Outcome of :func:`solve_lmi_qp`.

    Attributes
    ----------
    x : (nv,) ndarray. Last iterate.
    status : str. 'optimal'; 'optimal_inaccurate' (round-off stopped the iterations with the best
        iterate within 100 x tol); 'max_iterations' or 'numerical_error: <what>'.
    iterations : int.
    gap : float. Complementarity <S, Z> + s'z at x.
    primal_residual, dual_residual : float. Relative residual norms at x.
    Z : (nb, n, n) ndarray. LMI multipliers (Hermitian PSD).
    """

    x: np.ndarray
    status: str
    iterations: int
    gap: float
    primal_residual: float
    dual_residual: float
    Z: np.ndarray

    @property
    def ok(self):
        return self.status in ('optimal', 'optimal_inaccurate')


def _herm(X):
    return 0.5 * (X + np.conj(np.swapaxes(X, -1, -2)))


def _ct(X):
    return np.conj(np.swapaxes(X, -1, -2))


def _inner(X, Y):
    """Sum over blocks of Re tr(X Y) for Hermitian X, Y."""
    return float(np.sum(np.real(X * np.swapaxes(Y, -1, -2))))


@dataclass(frozen=True)
class _Iterate:
    """A primal-dual point of the module docstring's problem.

    Attributes
    ----------
    x : (nv,) ndarray. Primal variables.
    nu : (ne,) ndarray. Multipliers of E x = 0.
    S, Z : (nb, n, n) ndarray. LMI slacks A(x) - C and their multipliers (Hermitian PD).
    s, z : (nl,) ndarray. Slacks of the finite simple bounds and their multipliers (> 0).
    """

    x: np.ndarray
    nu: np.ndarray
    S: np.ndarray
    Z: np.ndarray
    s: np.ndarray
    z: np.ndarray

    def moved(self, d, a):
        """The point a step of length ``a`` along the :class:`_Direction` ``d`` away (S, Z kept Hermitian)."""
        return _Iterate(x=self.x + a * d.dx, nu=self.nu + a * d.dnu, S=_herm(self.S + a * d.lmi.dS),
                        Z=_herm(self.Z + a * d.lmi.dZ), s=self.s + a * d.ds, z=self.z + a * d.dz)


@dataclass(frozen=True)
class _Residuals:
    """Residuals of the KKT conditions at an :class:`_Iterate`.

    Attributes
    ----------
    rd : (nv,) ndarray. Dual: P x + q + E' nu - A*(Z) - G'z.
    re : (ne,) ndarray. Equality rows: E x.
    rpM : (nb, n, n) ndarray. LMIs: A(x) - S - C.
    rpl : (nl,) ndarray. Simple bounds: G x - s - h.
    """

    rd: np.ndarray
    re: np.ndarray
    rpM: np.ndarray
    rpl: np.ndarray


class _Linear:
    """The finite simple bounds as rows sgn * x[idx] - s = h, s >= 0."""

    def __init__(self, lb, ub, nv):
        lo, up = np.flatnonzero(np.isfinite(lb)), np.flatnonzero(np.isfinite(ub))
        self.idx = np.concatenate([lo, up])
        self.sgn = np.concatenate([np.ones(len(lo)), -np.ones(len(up))])
        self.h = np.concatenate([lb[lo], -ub[up]])
        self.nv = nv

    def apply(self, x):
        return self.sgn * x[self.idx]

    def adjoint(self, z):
        return np.bincount(self.idx, weights=self.sgn * z, minlength=self.nv)

    def diag(self, w):
        return np.bincount(self.idx, weights=w, minlength=self.nv)


class _Scaling:
    """Nesterov-Todd scaling of each LMI block: W = r r^H with r^H Z r = r^-1 S r^-H = diag(lam)."""

    def __init__(self, S, Z):
        # With S = Ls Ls^H and Ls^H Z Ls = V diag(lam^2) V^H: r = Ls V diag(lam^-1/2) and, from
        # r^H Z r = diag(lam), r^-H = Z r diag(lam^-1). (An SVD of Lz^H Ls gives the same r at
        # twice the cost; the eigenvalues' squared condition is harmless here: along the central
        # path Ls^H Z Ls is similar to S Z ~ mu I.)
        Ls = np.linalg.cholesky(S)
        lam2, V = np.linalg.eigh(_herm(_ct(Ls) @ Z @ Ls))
        if lam2.min() <= 0:
            raise np.linalg.LinAlgError('Z is not positive definite')
        lam = np.sqrt(lam2)
        self.r = (Ls @ V) / np.sqrt(lam)[:, None, :]
        self.rti = (Z @ self.r) / lam[:, None, :]              # r^-H
        self.lam = lam
        self.Winv = self.rti @ _ct(self.rti)

    def scale_s(self, dS):
        return _ct(self.rti) @ dS @ self.rti             # r^-1 dS r^-H

    def max_step(self, dS_scaled):
        """Largest t with diag(lam) + t dS_scaled >= 0 (inf when none binds)."""
        isq = 1.0 / np.sqrt(self.lam)
        M = dS_scaled * isq[:, :, None] * isq[:, None, :]
        if M.shape[1] == 3:
            lam, err = lam_min_3x3(M)                # reads the diagonal and upper triangle only
            w = lam - err                          # a lower bound: the step stays inside
        else:
            w = np.linalg.eigvalsh(_herm(M))[:, 0]
        worst = float(np.max(-w, initial=0.0))
        return np.inf if worst <= 0 else 1.0 / worst


def _lin_step(s, ds):
    neg = ds < 0
    return float(np.min(-s[neg] / ds[neg], initial=np.inf))


def _normal_matrix(P, lmi, Winv, diag):
    """K = P + A*(W^-1 A W^-1) + diag(diag), in the operator's storage (the lower triangle counts)."""
    K = lmi.schur(Winv, base=P)
    K[np.diag_indices_from(K)] += diag
    return K


class _Kkt:
    """Factored [K E'; E 0] for one iteration: K = U'U (Cholesky), E by a Schur complement.

    ``build()`` returns K (its lower triangle counts), which the factorisation overwrites: a failed
    attempt has destroyed part of it, so each retry with a larger diagonal jitter builds it anew.
    With Y = U^-T E' the Schur complement E K^-1 E' is Y'Y; Y is zero above the first variable
    E touches (Gamma's, last in Theorem 1's order), so it costs a small triangular solve, and each
    solve stays one forward and one backward substitution.
    """

    def __init__(self, build, E, threads=nullcontext):
        jitter = None
        for _ in range(6):
            K = build()
            d = np.diag_indices_from(K)
            if jitter is None:
                jitter = _JITTER * max(float(np.sum(K[d])) / len(K), 1e-300)
            K[d] += jitter
            try:
                # K.T is the Fortran-ordered matrix LAPACK wants (no copy); its upper triangle is
                # K's lower one, the only part the caller must have written.
                with threads():
                    self.U, _ = sla.cho_factor(K.T, lower=False, overwrite_a=True, check_finite=False)
                break
            except np.linalg.LinAlgError:
                jitter *= 100.0
        else:
            raise np.linalg.LinAlgError('normal equations are not positive definite')
        self.jitter = jitter
        self.E = E
        if len(E):
            self.j0 = int(np.flatnonzero(np.any(E != 0, axis=0)).min())
            U2 = self.U[self.j0:, self.j0:]
            self.Y = sla.solve_triangular(U2, E.T[self.j0:], trans='T', lower=False, check_finite=False)
            self.schur = sla.cho_factor(self.Y.T @ self.Y, lower=True, check_finite=False)

    def solve(self, r, re):
        """dx with K dx + E' dnu = r, E dx = re; returns (dx, dnu)."""
        w = sla.solve_triangular(self.U, r, trans='T', lower=False, check_finite=False)
        if not len(self.E):
            dnu = np.zeros(0)
        else:
            dnu = sla.cho_solve(self.schur, self.Y.T @ w[self.j0:] - re, check_finite=False)
            w[self.j0:] -= self.Y @ dnu
        return sla.solve_triangular(self.U, w, lower=False, check_finite=False), dnu


def solve_lmi_qp(problem, settings=IpmSettings(), x0=None):
    """Solve the problem of the module docstring.

    Parameters
    ----------
    problem : LmiProblem.
    settings : IpmSettings, optional.
    x0 : (nv,) ndarray, optional. Primal start; by default the minimiser of the cost on E x = 0
        (a caller that knows P's structure can supply it for less than a dense factorisation).

    Returns
    -------
    IpmResult
    """
    P, q, E, lmi = problem.P, problem.q, problem.E, problem.lmi
    nv = len(q)
    lin = _Linear(problem.lb, problem.ub, nv)
    n = lmi.size
    eye = np.eye(n)
    q_norm = max(1.0, float(np.linalg.norm(q)))
    pt = _initial_point(problem, lin, settings.mu0, x0)
    threads = _factor_threads(nv)
    status, it = 'max_iterations', 0
    gap, pres, dres = np.inf, np.inf, np.inf
    best = None                     # (measure, x, Z, gap, pres, dres): returned if the end stalls
    C = lmi.C
    degree = lmi.n_blocks * n + len(lin.h)
    data_norm = max(1.0, np.sqrt(np.sum(np.abs(C) ** 2) + lin.h @ lin.h))
    for it in range(1, settings.max_iter + 1):
        x, S, Z, s, z = pt.x, pt.S, pt.Z, pt.s, pt.z
        Px = P @ x
        res = _Residuals(rd=Px + q + E.T @ pt.nu - lmi.adjoint(Z) - lin.adjoint(z), re=E @ x,
                         rpM=lmi.apply(x) - S - C, rpl=lin.apply(x) - s - lin.h)
        gap = _inner(S, Z) + float(s @ z)
        pcost = 0.5 * x @ Px + q @ x
        pres = np.sqrt(np.sum(np.abs(res.rpM) ** 2) + res.rpl @ res.rpl + res.re @ res.re) / data_norm
        dres = float(np.linalg.norm(res.rd)) / q_norm
        measure = max(pres / settings.tol, dres / settings.tol,
                      gap / max(1.0, abs(pcost)) / settings.gap_tol)                  # <= 1: optimal
        if best is None or measure < best[0]:
            best = (measure, x, Z, gap, pres, dres)
        if measure <= 1.0:
            status = 'optimal'
            break
        try:
            sc = _Scaling(S, Z)
            kkt = _Kkt(lambda: _normal_matrix(P, lmi, sc.Winv, lin.diag(z / s)), E, threads)
        except np.linalg.LinAlgError as exc:
            status = f'numerical_error: {exc}'
            break
        d, a = _Step(lmi, lin, sc, kkt, res, pt).mehrotra(gap / degree, degree, eye)
        if a < _MIN_STEP:
            status = f'numerical_error: step {a:.2g}'
            break
        pt = pt.moved(d, a)
    x, Z = pt.x, pt.Z
    if status != 'optimal' and best is not None and best[0] <= _ACCEPT:
        status = 'optimal_inaccurate'      # round-off ended the iterations just short of tol
    if status != 'optimal' and best is not None:
        _, x, Z, gap, pres, dres = best
    return IpmResult(x=x, status=status, iterations=it, gap=float(gap), primal_residual=float(pres),
                     dual_residual=float(dres), Z=Z)


def _factor_threads(nv):
    """Context that runs the Cholesky of K on two BLAS threads when K is large and two cores are free.

    The trainer pins BLAS to one thread (its small kernels run faster so). Inside this loop two
    threads for everything would slow each iteration (the batched 3x3 algebra and the solves lose
    more than the factorisation gains), so only the factorisation, the one large dense kernel, gets
    the second thread.
    """
    cores = len(os.sched_getaffinity(0)) if hasattr(os, 'sched_getaffinity') else (os.cpu_count() or 1)
    if nv < _THREADED_FACTOR or cores < 2:
        return nullcontext
    controller = ThreadpoolController()
    return lambda: controller.limit(limits=2, user_api='blas')


@dataclass(frozen=True)
class _LmiDirection:
    """The LMI blocks' part of a Newton direction.

    Step lengths and the corrector are computed in the scaled space (r^-1 dS r^-H, r^H dZ r);
    the unscaled dZ, needed only for the step taken, is formed on demand.

    Attributes
    ----------
    dS : (nb, n, n) ndarray. Direction of S.
    dS_s, dZ_s : (nb, n, n) ndarray. dS and dZ scaled.
    dZ_from : callable. Returns the unscaled dZ (:attr:`dZ`).
    """

    dS: np.ndarray
    dS_s: np.ndarray
    dZ_s: np.ndarray
    dZ_from: object

    @property
    def dZ(self):
        return self.dZ_from()


@dataclass(frozen=True)
class _Direction:
    """A Newton direction.

    Attributes
    ----------
    dx, dnu : (nv,), (ne,) ndarray. Directions of x and of the equality multipliers.
    lmi : _LmiDirection. Directions of S and Z.
    ds, dz : (nl,) ndarray. Directions of the bound slacks and their multipliers.
    """

    dx: np.ndarray
    dnu: np.ndarray
    lmi: _LmiDirection
    ds: np.ndarray
    dz: np.ndarray


class _Step:
    """Newton directions of one iteration (one factorisation, two right-hand sides).

    Parameters
    ----------
    lmi : the LMI operator. lin : _Linear, the simple bounds.
    sc : _Scaling of the iterate's S, Z. kkt : _Kkt, the factored normal equations.
    res : _Residuals at the iterate. pt : _Iterate.
    """

    def __init__(self, lmi, lin, sc, kkt, res, pt):
        self.lmi, self.lin, self.sc, self.kkt = lmi, lin, sc, kkt
        self.res, self.pt = res, pt

    def newton(self, rcM, rcM_scaled, rcl):
        """Direction for complementarity right-hand sides dS + W dZ W = rcM, ds + (s/z) dz = rcl.

        The other rows are eliminated: dS = A dx + rpM, dZ = W^-1 (rcM - dS) W^-1 (likewise for
        the bounds), leaving the normal equations in dx. Scaled, r^H dZ r = r^-1 (rcM - dS) r^-H,
        so with ``rcM_scaled`` = r^-1 rcM r^-H (the callers know it in closed form) the scaled dZ
        costs no product.
        """
        lmi, lin, sc, res = self.lmi, self.lin, self.sc, self.res
        Wi = sc.Winv
        zs = self.pt.z / self.pt.s
        tM = Wi @ (rcM - res.rpM) @ Wi
        tl = zs * (rcl - res.rpl)
        dx, dnu = self.kkt.solve(-res.rd + lmi.adjoint(tM) + lin.adjoint(tl), -res.re)
        Adx, Gdx = lmi.apply(dx), lin.apply(dx)
        dS = Adx + res.rpM
        dS_s = sc.scale_s(dS)
        blocks = _LmiDirection(dS=dS, dS_s=dS_s, dZ_s=rcM_scaled - dS_s, dZ_from=lambda: tM - Wi @ Adx @ Wi)
        return _Direction(dx=dx, dnu=dnu, lmi=blocks, ds=Gdx + res.rpl, dz=tl - zs * Gdx)

    def to_boundary(self, d):
        """Largest step keeping S, Z, s, z in their cones."""
        sc = self.sc
        return min(sc.max_step(d.lmi.dS_s), sc.max_step(d.lmi.dZ_s), _lin_step(self.pt.s, d.ds),
                   _lin_step(self.pt.z, d.dz))

    def mehrotra(self, mu, degree, eye):
        """Predictor, centring sigma = (mu_aff / mu)^3, and the combined step with the corrector."""
        s, z, lam = self.pt.s, self.pt.z, self.sc.lam
        # Predictor: rcM = -S, which is -diag(lam) scaled.
        aff = self.newton(-self.pt.S, -lam[:, :, None] * eye, -s)
        a = min(1.0, self.to_boundary(aff))
        # <S, Z> is invariant under the scaling, where S = Z = diag(lam).
        Sa, Za = a * aff.lmi.dS_s, a * aff.lmi.dZ_s
        Sa[:, np.arange(len(eye)), np.arange(len(eye))] += lam
        Za[:, np.arange(len(eye)), np.arange(len(eye))] += lam
        mu_aff = (_inner(Sa, Za) + float((s + a * aff.ds) @ (z + a * aff.dz))) / degree
        sigma = min(1.0, max(0.0, mu_aff / mu)) ** 3
        d = self._corrected(aff, sigma * mu, eye)
        return d, min(1.0, _STEP_FRACTION * self.to_boundary(d))

    def _corrected(self, pred, target, eye):
        """Direction with centring target sigma mu and the second-order term of ``pred``.

        In the scaled space S and Z are both diag(lam); the Jordan product lam o X = R is solved
        entry-wise, X_ij = 2 R_ij / (lam_i + lam_j), and rcM = r X r^H is X scaled.
        """
        sc, s, z = self.sc, self.pt.s, self.pt.z
        lam = sc.lam
        R = target * eye - _herm(pred.lmi.dS_s @ pred.lmi.dZ_s)      # (dS dZ + dZ dS) / 2, both Hermitian
        n = len(eye)
        R[:, np.arange(n), np.arange(n)] -= lam ** 2
        X = 2.0 * R / (lam[:, :, None] + lam[:, None, :])
        return self.newton(_herm(sc.r @ X @ _ct(sc.r)), X, (target - s * z - pred.ds * pred.dz) / z)


def _initial_point(problem, lin, mu0, x0):
    """Centred start (an :class:`_Iterate`): x = x0 or the cost's minimiser on E x = 0;
    S = A(x) - C and s alike, each block raised into its cone (:func:`_shifted`; the infeasible
    method removes the shift); Z = mu0 S^-1."""
    E, lmi = problem.E, problem.lmi
    if x0 is None:
        x, nu = _Kkt(problem.P.copy, E).solve(-problem.q, np.zeros(len(E)))
    else:
        x, nu = np.array(x0, float), np.zeros(len(E))
    S = _herm(lmi.apply(x) - lmi.C)
    s = lin.apply(x) - lin.h
    S, s = _shifted(S, s, np.eye(lmi.size))
    return _Iterate(x=x, nu=nu, S=S, Z=mu0 * _herm(np.linalg.inv(S)), s=s, z=mu0 / s)


def _shifted(S, s, eye):
    """S, s with every block's smallest eigenvalue (and every slack) raised to at least the mean
    |eigenvalue| of S, block by block.

    Blocks far inside their cone keep S = A(x) - C, so the start's residual sits only where x
    violates an LMI; one shift of all blocks by the deepest violation would instead move every
    block off A(x) - C. The mean |eigenvalue| puts the raised blocks on the scale of the others.
    """
    w = np.linalg.eigvalsh(S)
    floor = float(np.mean(np.abs(w))) or 1.0
    S = S + np.maximum(0.0, floor - w[:, 0])[:, None, None] * eye
    return S, np.maximum(s, floor)
