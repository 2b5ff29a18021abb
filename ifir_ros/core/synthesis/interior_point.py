"""Interior-point rounds: Theorem 1's sampled LMIs solved exactly, then certified, lifted or repaired.

Each round solves the QP with F(theta_b) >= level_b I as exact Hermitian cones (:mod:`.lmi_solver`
with the structured operator of :mod:`.lmi_map`), starting from the angles of :func:`lmi_angles`.
Between its LMIs the optimum can dip below eps (it pins F at the LMIs, and F falls between them by
up to L2 h^2 / 8). The round's solution is then, in this order (:func:`assess`):

* taken, when the certificate passes and Theorem 1's samples hold;
* lifted, when nonnegative Fejer bumps c_k I on the diagonal of H_k (:mod:`.lift`, one small QP)
  make it pass at a cost within ``lift_gap`` of the first round's lower bound;
* repaired: LMIs join at the dips, failing angles and violated samples (:func:`_repair_lmis`)
  and the next round solves again.
"""
import enum
import time
from dataclasses import dataclass, replace

import numpy as np
import scipy.linalg as sla

from ifir_ros.core.passivity.hermitian import direct_hermitian, lam_min, local_minima, min_eig_grid
from ifir_ros.core.synthesis.lift import LiftRows, fejer_bumps, lift_weights
from ifir_ros.core.synthesis.lmi_solver import IpmSettings, LmiProblem, solve_lmi_qp
from ifir_ros.core.synthesis.lmi_map import Theorem1Map
from ifir_ros.core.synthesis.qp_layout import (VIOLATION_FRACTION, MethodEnd, certify_projected, cholesky_jittered,
                                              project_feasible, wrap_result)
from ifir_ros.core.passivity.spectral import coefficient_scale, find_dips, inter_grid_fall, power_of_two_at_least, sample_violations, search_intervals
from ifir_ros.core.synthesis.types import pack_theta

__all__ = ['solve_interior_point', 'lmi_angles', 'Outcome', 'assess']

_IPM_ROUNDS = 6                # interior-point solves at most
_DIP_LIFT = 2.0                # level of a dip's new LMI: eps + this x the dip's depth below eps
_IPM_FEAS_TOL = 1e-8           # relative residuals (F >= eps I holds to this x ||levels||)
_IPM_GAP_TOL = 1e-4            # relative duality gap: every iterate is strictly inside the LMIs, so
                               # stopping at a looser gap costs a little fit, never passivity
_LIFT_ROWS = 8192             # lift QP rows at most (angles below eps on the certificate grid)


def solve_interior_point(gram, R, lay, options):
    """Theorem 1's sampled LMIs solved as exact 3x3 cones by the interior-point method (:mod:`.lmi_solver`).

    The LMIs start at :func:`lmi_angles`. An exchange method that hands over passes neither its
    cut angles (extra blocks cost every iteration and the IPM's own grid already covers them) nor
    its iterate (no better a start than the unconstrained fit). Each round's solution goes through
    :func:`assess`: taken, lifted, or repaired by :func:`_repair_lmis` (LMIs at the dips, failing
    angles and violated samples) and solved again.

    Parameters
    ----------
    gram : gram.Gram. R : (p, p) ndarray, the Gram matrix with the ridge term added.
    lay : qp_layout.Layout. options : SynthesisOptions.

    Returns
    -------
    SynthesisResult
    """
    timings = {'solve': 0.0, 'cuts': 0.0, 'certificate': 0.0}
    t0 = time.perf_counter()
    n_search = search_intervals(lay.m, options)
    tol_f = options.eps * VIOLATION_FRACTION
    angles, grids = lmi_angles(lay.m, options)
    op = Theorem1Map(lay.m, lay.nc, angles, np.full(len(angles), options.eps), grids)
    perm = op.perm                                                   # x_layout[perm] = x_op
    problem, scale, x_free = _operator_order_problem(gram, R, lay, op)
    settings = IpmSettings(tol=max(options.tol, _IPM_FEAS_TOL), gap_tol=_IPM_GAP_TOL)
    timings['solve'] += time.perf_counter() - t0
    status = 'not_certified'
    x, cert, rounds, lower, lifted = None, None, 0, np.nan, False
    for rounds in range(1, min(options.max_rounds, _IPM_ROUNDS) + 1):
        t0 = time.perf_counter()
        res = solve_lmi_qp(problem, settings, x0=x_free)
        timings['solve'] += time.perf_counter() - t0
        if not res.ok:
            status = f'solver_failed: {res.status}'
            x = None
            break
        x = np.empty(lay.nv)
        x[perm] = res.x
        if rounds == 1:
            # Every LMI of the first solve is at eps, so it relaxes F >= eps I on all of [0, pi]:
            # its cost less the duality gap (in cost units) bounds that problem's optimum below.
            lower = gram.cost(x.reshape(lay.nc, lay.p)) - 2.0 * scale * res.gap / gram.n
        outcome, x, verdict = assess(gram, lay, x, options, timings, (1.0 + options.lift_gap) * lower)
        cert = verdict.cert
        if outcome is not Outcome.REPAIR:
            status, lifted = 'certified', outcome is Outcome.LIFTED
            break
        t1 = time.perf_counter()
        angles, levels = _repair_lmis(verdict.H, verdict.failing, op.angles, options, n_search, tol_f)
        samples = verdict.samples
        fresh = _new_angles(np.concatenate([op.angles, angles]), samples, np.pi / n_search)
        angles = np.concatenate([angles, samples[fresh]])
        levels = np.concatenate([levels, np.full(len(fresh), options.eps)])
        timings['cuts'] += time.perf_counter() - t1
        if not len(angles):
            status = (f'not_certified: certificate bound {cert.bound:.3g} and no dip or failing '
                            f'angle left to add')
            break
        op = op.extended(angles, levels)
        problem = replace(problem, lmi=op)
    else:
        status = f'not_certified: no certificate after {rounds} interior-point solves'
    n_rows = (op.n_blocks - 1) * lay.nc + int(np.sum(np.isfinite(lay.lb)) + np.sum(np.isfinite(lay.ub)))
    out = wrap_result(gram, lay, options, MethodEnd(x, cert, status, rounds, n_rows, 'ipm'), timings)
    return replace(out, lower_bound=float(lower), solver='ipm + lift' if lifted else out.solver)


def _operator_order_problem(gram, R, lay, op):
    """The QP with the LMIs of ``op``, in the operator's variable order, the cost scaled to unit
    mean curvature.

    The scaling puts the IPM's starting point and tolerances on the scale of F (the solution does
    not change). Returns the LmiProblem, the scale, and the unconstrained fit (the IPM's start).
    """
    perm = op.perm
    scale = max(float(np.trace(R)) / len(R), 1e-300)
    # blockdiag(R, ..., R) in the operator's order (k, i, j), Gamma as k = m: delta_ia R[(k, j), (l, b)]
    R4 = (R / scale).reshape(lay.m + 1, lay.nc, lay.m + 1, lay.nc)
    P6 = np.zeros((lay.m + 1, lay.nc, lay.nc, lay.m + 1, lay.nc, lay.nc))
    for i in range(lay.nc):
        P6[:, i, :, :, i, :] = R4
    P = P6.reshape(lay.nv, lay.nv)
    q = -gram.b.ravel()[perm] / scale
    L = cholesky_jittered(R)                        # the unconstrained fit, block by block
    x_free = sla.cho_solve((L, True), gram.b.T, check_finite=False).T.ravel()[perm]
    return LmiProblem(P, q, lay.E[:, perm], op, lay.lb[perm], lay.ub[perm]), scale, x_free


def lmi_angles(m, options):
    """Angles where the interior-point method imposes F >= eps I from the start, and their grids.

    A uniform grid of the power of two >= ipm_grid_factor * m intervals, and Theorem 1's q pi / M
    unless that grid is already at least as fine (then the samples are kept by the lift or by
    repair LMIs, see :func:`solve_interior_point`; their extra blocks would cost per iteration and stop
    nothing the finer grid does not). ipm_grid_factor = 0: Theorem 1's samples alone.

    Returns
    -------
    angles : (na,) ndarray [rad]. grids : tuple of int (the L of the grids pi q / L).
    """
    grid = np.linspace(0.0, np.pi, options.grid_M + 1)
    if not options.ipm_grid_factor:
        return grid, (options.grid_M,)
    n = power_of_two_at_least(options.ipm_grid_factor * m)
    uniform = np.linspace(0.0, np.pi, n + 1)
    if n >= options.grid_M:
        return uniform, (n,)
    far = np.min(np.abs(uniform[:, None] - grid[None, :]), axis=1) > 1e-9 * np.pi / n
    return np.concatenate([grid, uniform[far]]), (options.grid_M, n)


class Outcome(enum.Enum):
    """What :func:`assess` makes of an interior-point solution."""

    CERTIFIED = 'certified'     # passes as it is
    LIFTED = 'lifted'           # passes once its dips are lifted by Fejer bumps
    REPAIR = 'repair'           # needs LMIs at its dips and another solve


@dataclass(frozen=True)
class _Projected:
    """An interior-point solution projected onto the box and Gamma >= 0 (:func:`project_feasible`),
    with lambda_min F of its FIR part on the certificate's grid.

    Attributes
    ----------
    H : (m, nc, nc) ndarray. Gamma : (nc, nc) ndarray.
    theta : (n + 1,) ndarray [rad]. The certificate's grid on [0, pi].
    lam : (n + 1,) ndarray. lambda_min F(theta).
    """

    H: np.ndarray
    Gamma: np.ndarray
    theta: np.ndarray
    lam: np.ndarray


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
    H, cert, failing = certify_projected(lay, x, options, timings)
    return _Verdict(H, cert, failing, sample_violations(H, options)[0])


def assess(gram, lay, x, options, timings, max_cost):
    """What becomes of an interior-point solution: (Outcome, x to keep, its _Verdict).

    CERTIFIED (x as it is) when certified and meeting Theorem 1's samples; else LIFTED (the
    lifted x, :func:`_lifted`) when the lifted controller passes at a cost <= max_cost; else
    REPAIR with x's own verdict.
    """
    t0 = time.perf_counter()
    H, G = project_feasible(lay, x)
    projected = _Projected(H, G, *min_eig_grid(H, options.certificate_grid))
    timings['cuts'] += time.perf_counter() - t0
    verdict = None
    if projected.lam.min() >= 0.0:           # below 0 on the grid the certificate fails for sure
        verdict = _verdict(lay, x, options, timings)
        if verdict.ok:
            return Outcome.CERTIFIED, x, verdict
    if options.lift_gap > 0:
        x_lift = _lifted(gram, lay, projected, options, timings, max_cost)
        if x_lift is not None:
            lifted = _verdict(lay, x_lift, options, timings)
            if lifted.ok:
                return Outcome.LIFTED, x_lift, lifted
    return Outcome.REPAIR, x, verdict or _verdict(lay, x, options, timings)


def _lifted(gram, lay, projected, options, timings, max_cost):
    """The :class:`_Projected` controller with its dips lifted by Fejer bumps (:mod:`.lift`), as a
    layout x, if that costs at most max_cost; else None (also when nothing needs lifting).

    The bumps sit at the rows' local minima and the violated samples (:func:`_lift_rows`), with
    widths m, m/2, m/4, m/8, and a uniform lift; they go on the diagonal of H_k within its box
    bounds.
    """
    t0 = time.perf_counter()
    rows, centres = _lift_rows(projected, options)
    out = None
    if len(rows.thetas):
        widths = sorted({n for n in (lay.m, lay.m // 2, lay.m // 4, lay.m // 8) if n >= 2})
        C = fejer_bumps(lay.m, centres, widths)
        theta = pack_theta(projected.H, projected.Gamma)
        # Delta theta_i = C' alpha at the diagonal entries H_k[i, i]: positions k nc + i of theta_i.
        idx = [np.arange(lay.m) * lay.nc + i for i in range(lay.nc)]
        Q = sum(C @ gram.R[np.ix_(j, j)] @ C.T for j in idx) * (2.0 / gram.n)
        f = sum(C @ (gram.R @ theta[i] - gram.b[i])[j] for i, j in enumerate(idx)) * (2.0 / gram.n)
        # Room for the added coefficients within the box (a clipped lift would not lift).
        diag = np.array([theta[i, j] for i, j in enumerate(idx)])
        lb = np.array([lay.lb[i * lay.p + j] for i, j in enumerate(idx)])
        ub = np.array([lay.ub[i * lay.p + j] for i, j in enumerate(idx)])
        alpha = lift_weights(rows, C, Q, f, tol=options.tol,
                             coef_bounds=(np.max(lb - diag, axis=0), np.min(ub - diag, axis=0)))
        if alpha is not None:
            lifted = theta.copy()
            for i, j in enumerate(idx):
                lifted[i, j] += C.T @ alpha
            if gram.cost(lifted) <= max_cost:
                out = lifted.ravel()
    timings['cuts'] += time.perf_counter() - t0
    return out


def _lift_rows(projected, options):
    """Rows of the lift QP (:class:`~.lift.LiftRows`) and the bump centres, for a :class:`_Projected`.

    The certificate-grid angles below eps (1 - VIOLATION_FRACTION), to reach eps plus the most
    F can fall between two grid angles (so that the certificate, which bounds F between them,
    can pass), every few of them where there are very many; and Theorem 1's samples below eps,
    to reach eps. F pinned at about eps over a band (second-order M_r) is left as it is: the
    certificate decides there, and lifting it would cost without need. Bumps are centred at
    the local minima below that threshold, the deepest first, then at the samples.
    """
    H, th, lam = projected.H, projected.theta, projected.lam
    low = options.eps * (1.0 - VIOLATION_FRACTION)
    below = np.flatnonzero(lam < low)
    minima = local_minima(th, lam)
    minima = minima[lam[minima] < low]
    if len(below) > _LIFT_ROWS:
        below = np.union1d(below[::-(-len(below) // _LIFT_ROWS)], minima)
    samples, lam_samples = sample_violations(H, options)
    level = options.eps + inter_grid_fall(H, th[1] - th[0])
    cap = options.max_cuts_per_round
    centres = th[minima[np.argsort(lam[minima], kind='stable')][:cap]]
    centres = np.concatenate([centres, samples[:max(0, cap - len(centres))]])
    rows = LiftRows(thetas=np.concatenate([th[below], samples]), lam=np.concatenate([lam[below], lam_samples]),
                    level=np.concatenate([np.full(len(below), level), np.full(len(samples), options.eps)]))
    return rows, centres


def _repair_lmis(H, failing, have, options, n_search, tol_f):
    """New LMI angles and levels after a failed certificate.

    Every dip of lambda_min F below eps on the search grid (refined) and the certificate's worst
    failing angles join. A dip of depth d = eps - lambda there shows how far F falls next to the
    LMIs, so its new LMI asks for eps + _DIP_LIFT d, leaving that room (an LMI at eps alone lets
    the next solution dip again right beside it).
    """
    cap = options.max_cuts_per_round
    dips, Fd = find_dips(H, options.eps, n_search, tol_f + 1e-12 * coefficient_scale(H), 4 * cap)
    fail = np.asarray(failing, float)
    Ff = direct_hermitian(H, fail, derivative=False)
    fail_lam = lam_min(Ff)
    fail, fail_lam = fail[np.argsort(fail_lam, kind='stable')[:cap]], np.sort(fail_lam)[:cap]
    angles = np.concatenate([dips, fail])
    lam = np.concatenate([lam_min(Fd), fail_lam]) if len(dips) else fail_lam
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
