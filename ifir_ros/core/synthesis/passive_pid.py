"""Passive VRFT PID: the same data and reference model as the iFIR, fitted in the PID class.

u(t) ~ Kp e(t) + Ki ts s(t) + Kd x(t), with s(t) = sum of e from the segment start and x the
(possibly filtered) derivative of docs/interfaces.md's PID, started like a reset controller at each
segment start (first difference 0). SISO passive: Kp, Ki, Kd >= 0. MIMO passive: Kp, Ki, Kd
symmetric PSD (each term is then passive). ``passive=False``: plain least squares.
"""
import math
import time
from dataclasses import dataclass

import numpy as np
from scipy import signal, sparse
from scipy.optimize import lsq_linear

from ifir_ros.core.errors import InputError, SynthesisError
from ifir_ros.core.vrft.gram import segment_starts

__all__ = ['PIDResult', 'synthesize_pid', 'pid_regressors']


@dataclass(frozen=True)
class PIDResult:
    """Fitted PID gains.

    Attributes
    ----------
    kp, ki, kd : (nc, nc) ndarray
        Gains (ki in 1/s units of the integral ts * sum e, kd in s).
    cost : float
        Mean squared fit error (1/n) sum_t |u(t) - C(e)(t)|^2 over the used rows.
    seconds : float
        Wall-clock time of the fit [s].
    cond : float
        Condition number of the regressor Gram (3nc x 3nc).
    """

    kp: np.ndarray
    ki: np.ndarray
    kd: np.ndarray
    cost: float
    seconds: float
    cond: float


def pid_regressors(e, ts, segments=None, valid=None, derivative_filter_tau=0.0):
    """Rows psi(t) = [e(t), ts s(t), x(t)] (n, 3nc) and their time indices.

    A row counts when e(t) and e(t-1) (t past the segment start) are valid. The regressor is
    exact for a PID reset at the segment start, as ``pid.pid_filter``.
    """
    e = np.asarray(e, dtype=float)
    e = e[:, None] if e.ndim == 1 else e
    tau = float(derivative_filter_tau)
    if not (math.isfinite(tau) and tau >= 0):
        raise InputError('derivative_filter_tau',
                         f'must be finite and >= 0, got {derivative_filter_tau!r}')
    n_samples = e.shape[0]
    valid = np.ones(n_samples, bool) if valid is None else np.asarray(valid, bool)
    if valid.shape != (n_samples,):
        raise InputError('valid', f'expected shape ({n_samples},), got {valid.shape}')
    starts = segment_starts(segments, n_samples)
    rows, times = [], []
    for s0, s1 in zip(starts, list(starts[1:]) + [n_samples]):
        seg = e[s0:s1]
        if len(seg) == 0:
            continue
        diff = np.diff(seg, axis=0, prepend=seg[:1])
        x = signal.lfilter([1.0 / (tau + ts)], [1.0, -tau / (tau + ts)], diff, axis=0)
        ok = valid[s0:s1].copy()
        ok[1:] &= valid[s0:s1 - 1]
        rows.append(np.hstack([seg, ts * np.cumsum(seg, axis=0), x])[ok])
        times.append(np.flatnonzero(ok) + s0)
    return np.vstack(rows), np.concatenate(times)


def synthesize_pid(u, e, ts, segments=None, valid=None, derivative_filter_tau=0.0, passive=True):
    """Least-squares PID on VRFT data, passive by construction when ``passive``.

    Parameters
    ----------
    u : (N,) or (N, nc) array_like
        Plant input [Nm or N].
    e : (N,) or (N, nc) array_like
        Virtual error (same prefilter as u, if any).
    ts : float
        Controller period [s].
    segments : (S,) int array_like, optional
    valid : (N,) bool array_like, optional
    derivative_filter_tau : float
        tau_f [s] of the filtered derivative (0: raw difference).
    passive : bool
        SISO: gains >= 0; MIMO: symmetric PSD gain matrices. False: unconstrained.

    Returns
    -------
    PIDResult

    Raises
    ------
    InputError
        Shapes, ts or tau invalid, or no usable rows.
    SynthesisError
        The MIMO cone program did not solve.
    """
    t_start = time.perf_counter()
    u = np.asarray(u, dtype=float)
    u = u[:, None] if u.ndim == 1 else u
    e2 = np.asarray(e, dtype=float)
    e2 = e2[:, None] if e2.ndim == 1 else e2
    if u.shape != e2.shape or u.ndim != 2:
        raise InputError('u', f'shape {u.shape} does not match e {e2.shape}')
    if not (math.isfinite(ts) and ts > 0):
        raise InputError('ts', f'must be finite and > 0, got {ts!r}')
    nc = u.shape[1]
    psi, t = pid_regressors(e2, ts, segments, valid, derivative_filter_tau)
    if len(t) == 0:
        raise InputError('valid', 'no usable samples for the PID fit')
    G = psi.T @ psi
    B = u[t].T @ psi                                     # (nc, 3nc): row i is sum psi u_i
    if not passive:
        theta = np.linalg.lstsq(G, B.T, rcond=None)[0].T
    elif nc == 1:
        theta = _nonnegative_ls(G, B[0])[None, :]
    else:
        theta = _psd_ls(G, B, nc)
    # from the residual, not the normal equations: no cancellation when the fit is near exact
    cost = np.sum((u[t] - psi @ theta.T) ** 2) / len(t)
    kp, ki, kd = (theta[:, g * nc:(g + 1) * nc].copy() for g in range(3))
    if passive and nc > 1:
        kp, ki, kd = (_psd_floor(k) for k in (kp, ki, kd))
    w = np.linalg.eigvalsh(G)
    cond = float(w[-1] / w[0]) if w[0] > 0 else float('inf')
    return PIDResult(kp=kp, ki=ki, kd=kd, cost=float(cost),
                     seconds=time.perf_counter() - t_start, cond=cond)


def _nonnegative_ls(G, b):
    """argmin theta'G theta - 2 b'theta, theta >= 0: BVLS on a square root of the scaled Gram."""
    scale = np.sqrt(np.maximum(np.diag(G), np.finfo(float).tiny))   # positive: keeps the bounds
    Gs = G / np.outer(scale, scale)
    w, v = np.linalg.eigh(Gs)
    keep = w > 1e-14 * w[-1]
    A = np.sqrt(w[keep])[:, None] * v[:, keep].T          # A'A = Gs on its range
    c = (v[:, keep].T @ (b / scale)) / np.sqrt(w[keep])
    res = lsq_linear(A, c, bounds=(0.0, np.inf), method='bvls', tol=1e-14)
    return res.x / scale


def _psd_floor(K, rel=1e-9):
    """K with its eigenvalues raised to at least rel * max|eig|: exactly, not just to solver accuracy.

    An interior point returns PSD gains to ~1e-8, i.e. possibly -1e-8 eigenvalues, which the
    passivity certificate (rightly) refuses; the relative floor changes the fit by ~1e-9.
    """
    w, v = np.linalg.eigh(0.5 * (K + K.T))
    floor = rel * max(np.max(np.abs(w)), np.finfo(float).tiny)
    K = (v * np.maximum(w, floor)) @ v.T
    return 0.5 * (K + K.T)


def _psd_ls(G, B, nc):
    """Symmetric PSD Kp, Ki, Kd minimising sum_i theta_i'G theta_i - 2 b_i'theta_i.

    A tiny convex problem (3 cones of nc x nc) solved by Clarabel's PSD cones: an interior point
    reaches 1e-9 accuracy in ~20 iterations whatever the Gram's conditioning (the integral column
    ts*s and the derivative column are orders of magnitude apart), where projected gradient would
    need thousands of eigen-projections.
    """
    import clarabel                                        # only the MIMO path needs it
    n_tri = nc * (nc + 1) // 2
    n_full = 3 * nc
    # One scale per gain type keeps each block PSD-equivalent and equalises the columns.
    scale = np.array([np.sqrt(np.mean(np.diag(G)[g * nc:(g + 1) * nc])) for g in range(3)])
    scale = np.where(scale > 0, scale, 1.0)
    T = np.zeros((nc * n_full, 3 * n_tri))               # x = vec_i(theta_i) = T z
    for g in range(3):
        idx = 0
        for col in range(nc):                            # clarabel svec: upper triangle by columns,
            for row in range(col + 1):                   # off-diagonals scaled by sqrt(2)
                f = (1.0 if row == col else 1.0 / math.sqrt(2.0)) / scale[g]
                T[row * n_full + g * nc + col, g * n_tri + idx] = f
                T[col * n_full + g * nc + row, g * n_tri + idx] = f
                idx += 1
    H = np.kron(np.eye(nc), G)
    norm = max(np.max(np.abs(T.T @ H @ T)), np.finfo(float).tiny)
    P = 2.0 * (T.T @ H @ T) / norm
    q = -2.0 * (T.T @ B.reshape(-1)) / norm
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = 1e-10
    solver = clarabel.DefaultSolver(sparse.triu(sparse.csc_matrix(P), format='csc'), q,
                                    -sparse.identity(3 * n_tri, format='csc'), np.zeros(3 * n_tri),
                                    [clarabel.PSDTriangleConeT(nc)] * 3, settings)
    sol = solver.solve()
    if str(sol.status) not in ('Solved', 'AlmostSolved'):
        raise SynthesisError(f'PID PSD fit: clarabel status {sol.status}')
    x = T @ np.asarray(sol.x)
    return x.reshape(nc, n_full)
