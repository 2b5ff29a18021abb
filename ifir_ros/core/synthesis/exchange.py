"""The exchange (cutting-plane) method for Theorem 1's sampled constraints.

Each round solves the QP with the rows found so far, then adds the violated ones (:class:`_Cuts`):
box bounds, Gamma >= 0, Theorem 1's samples F(q pi / M) >= eps I and cuts at the dips of
lambda_min F between the samples; once nothing is violated the projected controller is certified,
and where the certificate fails, cuts go in at its failing angles with a raised margin
(:class:`_LoopState`). SISO rows are linear in x and exact; MIMO rows are eigenvector cuts
Re v^H F(theta) v >= level, tangent planes of the concave lambda_min, aimed a little deeper than
eps (``deep_cut``) so that they do not zig-zag.

Two engines solve the rounds: :class:`_PrimalEngine`, one full QP per round on any backend, and
:class:`_DualEngine` (the default), which factors blockdiag(R) once and lets DAQP solve the small
dual over the working set, dropping rows idle for ``prune_rounds`` solves. With ``method='auto'``
a MIMO problem whose working set grows large is handed to the interior-point rounds
(:func:`~.interior_point.solve_interior_point`), whose cost per iteration does not grow with the rows.
"""
import time
from dataclasses import replace

import numpy as np
import scipy.linalg as sla

from ifir_ros.core.passivity.hermitian import direct_hermitian, fir_hermitian, lam_min, local_minima
from ifir_ros.core.synthesis.interior_point import solve_interior_point
from ifir_ros.core.synthesis.qp import QP, solve_qp
from ifir_ros.core.synthesis.qp_layout import (VIOLATION_FRACTION, Layout, MethodEnd, certify_projected,
                                              cholesky_jittered, wrap_result)
from ifir_ros.core.passivity.spectral import coefficient_scale, find_dips, search_intervals

__all__ = ['solve_exchange']

_MARGIN_GROWTH = 2.0           # local eps multiplier after a failed certificate
_SAMPLE_DEPTH = 0.05           # sampled-row cuts go deep_cut * this beyond eps
_SWITCH_FRACTION = 0.125       # 'auto': exchange -> interior point once rows > this x variables
_SWITCH_ROWS = 200             # ... and more than this many rows (problems the exchange method
                               # certifies in a few rounds hold far fewer)
_GAMMA_TOL = 1e-7              # relative: Gamma eigenvalues above -this x max|eig| count as >= 0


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
        tol_f = self.options.eps * VIOLATION_FRACTION + 1e-12 * coefficient_scale(H)
        # Theorem 1's own sampled rows are met to solver accuracy, the cuts between them to a
        # fraction of eps (the certificate needs F >= 0 there, not F >= eps).
        tol_q = max(1e-9, 1e-6 * self.options.eps) + 1e-12 * coefficient_scale(H)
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
        # and project_feasible projects such a tiny negative eigenvalue away at no visible cost.
        neg = np.flatnonzero(w < -_GAMMA_TOL * max(1.0, float(np.max(np.abs(w)))))
        return np.array([lay.gamma_cut(V[:, i]) for i in neg]).reshape(-1, lay.nv), np.zeros(len(neg))

    def _samples(self, H, tol_f):
        M, eps = self.options.grid_M, self.options.eps
        thq, Fq = fir_hermitian(H, M)
        lam = lam_min(Fq)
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
        self.L = cholesky_jittered(R)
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
        scale = coefficient_scale(H)
        self.margin = max(_MARGIN_GROWTH * self.margin, self.eps + 2.0 * abs(cert.bound), 1e-9 * scale)
        if self.margin > 1e-2 * scale:
            return self._stall(f'certificate bound {cert.bound:.3g}; margin {self.margin:.3g} needed '
                               f'is too large')
        lam = lam_min(direct_hermitian(H, failing, derivative=False))
        pick = failing[np.argsort(lam, kind='stable')[:max_cuts]]
        return cuts.at_angles(H, pick, self.margin)

    def _stall(self, reason):
        self.stalled = True
        self.status = f'not_certified: {reason}'
        return np.zeros((0, 0)), np.zeros(0)


def solve_exchange(gram, R, options):
    """Theorem 1's QP by the exchange method (``options.method`` 'dual', 'primal' or 'auto').

    Parameters
    ----------
    gram : gram.Gram. R : (p, p) ndarray, the Gram matrix with the ridge term added.
    options : SynthesisOptions.

    Returns
    -------
    SynthesisResult
    """
    method = 'dual' if options.method == 'auto' else options.method
    lay = Layout(gram, options)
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
            Hf, cert, failing = certify_projected(lay, x, options, timings)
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
            res = solve_interior_point(gram, R, lay, options)
            for k in timings:
                timings[k] += res.timings[k]
            if res.status == 'certified':
                return replace(res, rounds=rounds + res.rounds, timings=timings,
                               solver=f'auto: {options.solver}/dual, then {res.solver}')
    else:
        state.status = f'not_certified: no certificate after {options.max_rounds} rounds'
    end = MethodEnd(x, cert, state.status, rounds, engine.n_constraints, f'{options.solver}/{method}')
    return wrap_result(gram, lay, options, end, timings)
