"""The interior-point method for Theorem 1's LMIs (core.lmi_ipm, core.lmi_map) against independent computations."""
import numpy as np
import pytest
import scipy.sparse as sp

from ifir_ros.core.synthesis.lmi_solver import IpmSettings, LmiProblem, solve_lmi_qp
from ifir_ros.core.synthesis.lmi_map import Theorem1Map
from ifir_ros.core.passivity.hermitian import direct_hermitian
from ifir_ros.core.synthesis.passive_ifir import unpack_theta


def _random_hermitian_pd(rng, nb, nc):
    T = rng.standard_normal((nb, nc, nc)) + 1j * rng.standard_normal((nb, nc, nc))
    return T @ np.conj(np.swapaxes(T, 1, 2)) + np.eye(nc)


@pytest.mark.parametrize('grids', [(), (8, 5), (2,)])
def test_map_applies_theorem1_F_and_gamma(grids):
    """apply() equals F(theta) by direct sums (hermitian.direct_hermitian) and sym(Gamma), in the
    synthesis layout through ``perm``, with its sums direct or by FFT on the angles' grids."""
    rng = np.random.default_rng(0)
    angles = np.concatenate([np.pi * np.arange(9) / 8, np.pi * np.array([1, 2, 4]) / 5, [0.3, 2.9]])
    op = Theorem1Map(5, 3, angles, np.ones(len(angles)), grids)
    x = rng.standard_normal(op.nv)
    layout = np.empty(op.nv)
    layout[op.perm] = x
    H, G = unpack_theta(layout.reshape(op.nc, -1), op.nc, op.m)
    A = op.apply(x)
    np.testing.assert_allclose(A[1:], direct_hermitian(H, op.angles, derivative=False), atol=1e-13)
    np.testing.assert_allclose(A[0], 0.5 * (G + G.T), atol=1e-15)


@pytest.mark.parametrize('grids', [(), (8, 5), (2,)])
def test_map_adjoint_and_schur_match_dense_operator(grids):
    """<Z, A(x)> = x' A*(Z), and schur(T) equals the matrix built column by column from
    A*(T A(e_j) T): the Hankel/Toeplitz strided assembly is exact, with the sums over angles
    direct or (angles on grids pi q / 8 and pi q / 5, plus two others) by FFT, also a grid whose
    DFT length 2L = 4 is shorter than the FIR (m = 5: lags fold)."""
    rng = np.random.default_rng(1)
    angles = np.concatenate([np.pi * np.arange(9) / 8, np.pi * np.array([1, 2, 4]) / 5, [0.3, 2.9]])
    op = Theorem1Map(5, 3, angles, np.ones(len(angles)), grids)
    assert len(op._direct) == {(): len(angles), (8, 5): 2, (2,): len(angles) - 3}[grids]
    x = rng.standard_normal(op.nv)
    Z = _random_hermitian_pd(rng, op.n_blocks, op.nc)
    Z[0] = Z[0].real
    lhs = float(np.sum(np.real(Z * np.swapaxes(op.apply(x), 1, 2))))
    assert lhs == pytest.approx(x @ op.adjoint(Z), rel=1e-12)
    T = _random_hermitian_pd(rng, op.n_blocks, op.nc)
    T[0] = T[0].real
    dense = np.array([op.adjoint(T @ op.apply(e) @ T) for e in np.eye(op.nv)]).T
    K = op.schur(T).copy()
    np.testing.assert_allclose(np.tril(K), np.tril(dense), atol=1e-11 * np.abs(dense).max())
    base = rng.standard_normal((op.nv, op.nv))
    np.testing.assert_allclose(np.tril(op.schur(T, base=base)), np.tril(K + base), atol=1e-11 * np.abs(dense).max())
    np.testing.assert_allclose(dense, dense.T, atol=1e-11 * np.abs(dense).max())   # symmetric


def _svec_hermitian_rows(op, C):
    """Clarabel rows: s = svec(Phi(A(x) - C)) with Phi the real 2n x 2n embedding of a Hermitian
    n x n matrix (PSD iff the Hermitian matrix is), svec upper triangle by columns, sqrt(2) off-diagonal."""
    def svec_blocks(M):
        out = []
        for b in range(len(M)):
            X = M[b]
            R = np.block([[X.real, -X.imag], [X.imag, X.real]]) if b > 0 else X.real
            n = len(R)
            out.append([R[r, c] * (1.0 if r == c else np.sqrt(2.0)) for c in range(n) for r in range(c + 1)])
        return np.concatenate(out)
    cols = np.array([svec_blocks(op.apply(e)) for e in np.eye(op.nv)]).T
    return cols, svec_blocks(C)


def test_ipm_reaches_clarabel_optimum_on_small_mimo_problem():
    """A random strongly non-passive 3x3 least-squares fit under Theorem 1's LMIs at 12 angles,
    Gamma symmetric PSD and element bounds: the interior point method and Clarabel's PSD cones
    (a different algorithm and code) reach the same x and cost."""
    import clarabel
    rng = np.random.default_rng(3)
    m, nc, na = 6, 3, 12
    op = Theorem1Map(m, nc, np.linspace(0, np.pi, na), np.full(na, 0.5))
    nv = op.nv
    Phi = rng.standard_normal((3 * nv, nv))
    P = Phi.T @ Phi / nv
    q = -P @ (3.0 * rng.standard_normal(nv))               # unconstrained optimum far outside
    gpos = np.arange(op.nh, nv).reshape(nc, nc)
    E = np.zeros((3, nv))
    for r, (i, j) in enumerate([(0, 1), (0, 2), (1, 2)]):
        E[r, gpos[i, j]], E[r, gpos[j, i]] = 1.0, -1.0
    lb = np.full(nv, -np.inf)
    ub = np.full(nv, np.inf)
    lb[:op.nh], ub[:op.nh] = -2.0, 2.0
    res = solve_lmi_qp(LmiProblem(P, q, E, op, lb, ub), IpmSettings(tol=1e-8))
    assert res.status == 'optimal', res.status
    A_psd, b_psd = _svec_hermitian_rows(op, op.C)
    box = np.eye(nv)[:op.nh]
    A = sp.csc_matrix(np.vstack([E, box, -box, -A_psd]))
    b = np.concatenate([np.zeros(3), ub[:op.nh], -lb[:op.nh], -b_psd])
    cones = [clarabel.ZeroConeT(3), clarabel.NonnegativeConeT(2 * op.nh)]
    cones += [clarabel.PSDTriangleConeT(nc)] + [clarabel.PSDTriangleConeT(2 * nc)] * na
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = 1e-9
    sol = clarabel.DefaultSolver(sp.triu(sp.csc_matrix(P), format='csc'), q, A, b, cones, settings).solve()
    assert str(sol.status) in ('Solved', 'AlmostSolved')        # Clarabel stops at ~1e-9 here
    xc = np.asarray(sol.x)
    cost = lambda x: 0.5 * x @ P @ x + q @ x
    assert cost(res.x) == pytest.approx(cost(xc), rel=1e-7)
    np.testing.assert_allclose(res.x, xc, atol=1e-4 * np.abs(xc).max())
    lam = np.linalg.eigvalsh(op.apply(res.x)[1:])[:, 0]
    assert lam.min() >= 0.5 - 1e-7 and np.isclose(lam.min(), 0.5, atol=1e-6)   # the LMIs bind


def test_normal_equations_retry_on_a_rebuilt_matrix():
    """A failed Cholesky overwrites part of K; the jittered retry must factor the original K.
    K = [[4, 2], [2, 1 - 1e-9]] has a pivot below 0 after the first jitter: the solve returned
    must be that of K + jitter I, with the original entries."""
    from ifir_ros.core.synthesis.lmi_solver import _Kkt
    K0 = np.array([[4.0, 2.0], [2.0, 1.0 - 1e-9]])
    kkt = _Kkt(K0.copy, np.zeros((0, 2)))
    assert kkt.jitter > 1e-13 * np.trace(K0) / 2           # the first attempt did fail
    r = np.array([1.0, -1.0])
    x, _ = kkt.solve(r, np.zeros(0))
    np.testing.assert_allclose((K0 + kkt.jitter * np.eye(2)) @ x, r, rtol=1e-6)
