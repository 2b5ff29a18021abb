"""Theorem 1's LMIs as a linear operator on the synthesis variables, with a structured Schur complement.

For an angle set theta_q and the synthesis layout x = [theta_0; ...; theta_{nc-1}],
theta_i = [H_0[i, :], ..., H_{m-1}[i, :], Gamma[i, :]] (DESIGN.md), the operator maps

    x -> ( sym(Gamma) ;  F(theta_q) = sum_k H_k e^{-jk theta_q} + H_k' e^{jk theta_q} ,  q = 0..na-1 )

into 1 + na Hermitian nc x nc blocks (Gamma first, so that angles added later append blocks).
The interior-point method (:mod:`.lmi_solver`) needs the matrix of x -> A*(T A(x) T) every
iteration. Entry ((k, i, j), (l, a, b)) of its F part is

    2 Re sum_q [ e^{-j(k+l) theta_q} T_bi T_ja  +  e^{-j(k-l) theta_q} T_ai T_jb ]   (T = T_q),

a Hankel plus a Toeplitz matrix in (k, l). The sums over q are FFTs for the angles on a uniform
grid pi q / L (``grids``) and direct sums for the others, and K's lower triangle is written from
strided views of the two lag tables: O(nc^4 (L log L + m^2)) instead of na rank-nc^2 updates of an
(m nc^2)-square matrix. F(theta_q) and the adjoint are FFTs on the grids in the same way.
"""
import numpy as np
import scipy.fft

__all__ = ['Theorem1Map']


class Theorem1Map:
    """The operator of the module docstring (protocol of :func:`.lmi_solver.solve_lmi_qp`).

    It works in its own variable order, x_op = [vec H_0, ..., vec H_{m-1}, vec Gamma] (each
    nc x nc block row-major), in which the Hankel and Toeplitz parts are strided views of two
    small tables; ``perm`` maps it to the synthesis layout (x_layout[perm] = x_op).

    Parameters
    ----------
    m, nc : int. FIR order and channels.
    angles : (na,) array_like [rad]. Where F(theta) >= level is imposed.
    levels : (na,) array_like. Right-hand side levels (F(theta_q) >= levels[q] I).
    grids : tuple of int, optional. L of uniform grids pi q / L (q = 0..L) that angles lie on;
        the sums over those angles are FFTs (the others are direct).
    """

    def __init__(self, m, nc, angles, levels, grids=()):
        self.m, self.nc = int(m), int(nc)
        self.nh = self.m * self.nc * self.nc
        self.nv = self.nh + self.nc * self.nc
        self.angles = np.asarray(angles, float)
        self.n_blocks = len(self.angles) + 1
        self.size = self.nc
        eye = np.eye(self.nc)
        self.levels = np.asarray(levels, float)
        C = np.concatenate([np.zeros((1, nc, nc)), self.levels[:, None, None] * eye])
        self.C = C.astype(complex)
        self.grids = tuple(int(L) for L in grids)
        self._d = np.arange(-(self.m - 1), 2 * self.m - 1)                       # lags of the sums
        self._groups, rest = [], np.ones(len(self.angles), bool)
        for L in self.grids:
            qf = self.angles * L / np.pi
            q = np.rint(qf)
            on = rest & (np.abs(qf - q) < 1e-9 * max(L, 1))
            if on.any():
                self._groups.append((L, np.flatnonzero(on), q[on].astype(int)))
                rest &= ~on
        self._direct = np.flatnonzero(rest)
        self._D = np.exp(-1j * np.outer(self._d, self.angles[self._direct]))   # (3m - 2, n_direct)
        self._K = None
        self._buffers = {}
        self._pairs = _SchurPairs(self.nc)

    def extended(self, angles, levels):
        """The same map with more angles; its first n_blocks blocks are this map's."""
        return Theorem1Map(self.m, self.nc, np.concatenate([self.angles, angles]),
                           np.concatenate([self.levels, levels]), self.grids)

    def _phase_sums(self, X):
        """(3m - 2, c): sum_q e^{-jd theta_q} X_q for d = -(m-1)..2m-2, X (na, c) complex.

        On a grid theta_q = pi q / L the sum is bin d mod 2L of the length-2L DFT of X placed at q.
        """
        out = self._D @ X[self._direct]
        for g, (L, rows, q) in enumerate(self._groups):
            # Columns off the grid's angles stay zero: only columns q are ever written.
            key = (g, X.shape[1])
            if key not in self._buffers:
                self._buffers[key] = np.zeros((X.shape[1], 2 * L), complex)
            Y = self._buffers[key]
            Y[:, q] = X[rows].T
            out += scipy.fft.fft(Y, axis=1)[:, self._d % (2 * L)].T
        return out

    @property
    def perm(self):
        """Synthesis-layout index of each operator variable (x_layout[perm] = x_op)."""
        m, nc = self.m, self.nc
        p = m * nc + nc
        i, j = np.divmod(np.arange(nc * nc), nc)
        h = (i[None, :] * p + np.arange(m)[:, None] * nc + j[None, :]).ravel()
        return np.concatenate([h, i * p + m * nc + j])

    def _transform(self, Hk):
        """(na, c): sum_k Hk[k] e^{-jk theta_q} for each angle, Hk (m, c): FFTs on the grids."""
        out = np.empty((len(self.angles), Hk.shape[1]), complex)
        out[self._direct] = self._D[self.m - 1:2 * self.m - 1].T @ Hk        # lags d = k = 0..m-1
        for L, rows, q in self._groups:
            out[rows] = np.fft.fft(_folded(Hk, 2 * L), axis=0)[q]
        return out

    def _transform_adjoint(self, X):
        """(m, c): sum_q e^{-jk theta_q} X_q for k < m, X (na, c) complex: the phase sums' lags 0..m-1."""
        return self._phase_sums(X)[self.m - 1:2 * self.m - 1]

    def apply(self, x):
        """(1 + na, nc, nc) complex: sym(Gamma), then F(theta_q) for each angle."""
        nc = self.nc
        Hq = self._transform(x[:self.nh].reshape(self.m, nc * nc)).reshape(-1, nc, nc)
        G = x[self.nh:].reshape(nc, nc)
        out = np.empty((self.n_blocks, nc, nc), complex)
        out[0] = 0.5 * (G + G.T)
        out[1:] = Hq + np.conj(np.swapaxes(Hq, 1, 2))
        return out

    def adjoint(self, Z):
        """(nv,) with <Z, A(x)> = x' adjoint(Z) for Hermitian blocks Z."""
        nc = self.nc
        Zt = np.swapaxes(Z[1:], 1, 2).reshape(-1, nc * nc)
        out = np.empty(self.nv)
        out[:self.nh] = 2.0 * np.real(self._transform_adjoint(Zt)).ravel()
        out[self.nh:] = 0.5 * np.real(Z[0] + Z[0].T).ravel()
        return out

    def schur(self, T, base=None):
        """(nv, nv) matrix of x -> adjoint(T A(x) T) + base, blocks T Hermitian: its LOWER TRIANGLE.

        The matrix is symmetric and the interior-point method's Cholesky reads the lower triangle
        only, so the upper one is not written; the storage is reused from call to call (a fresh
        26 MB array per iteration cost its page faults). ``base`` (nv, nv), optional, is added
        block row by block row while that row is in cache (the cost's Hessian: one pass less).
        """
        m, nc = self.m, self.nc
        n2 = nc * nc
        pr = self._pairs
        T9 = T[1:].reshape(-1, n2)
        # The Hankel products T_bi T_ja are symmetric under (ij) <-> (ab) and the Toeplitz ones
        # T_ai T_jb conjugate: the sums of the n2 (n2 + 1) / 2 pairs with (ij) <= (ab) give all.
        prods = np.concatenate([T9[:, pr.h1] * T9[:, pr.h2], T9[:, pr.t1] * T9[:, pr.t2]], axis=1)
        sums = self._phase_sums(prods)
        nu = len(pr.h1)
        U = 2.0 * sums[m - 1:, :nu].real[:, pr.full]                # lags k + l = 0..2m-2
        Vu = 2.0 * sums[:2 * m - 1, nu:].real                      # lags k - l = -(m-1)..m-1
        # Swapped pairs: Re sum e^{-jd theta} conj(p) at lag d is the pair's own sum at lag -d.
        V = np.where(pr.swapped[None, :], Vu[::-1][:, pr.full], Vu[:, pr.full])
        if self._K is None:
            self._K = np.zeros((self.nv, self.nv))
        K = self._K
        block = K[:self.nh, :self.nh].reshape(m, n2, m, n2)
        hank, toep = _hankel_view(U, m, n2), _toeplitz_view(V, m, n2)
        for k in range(m):                   # block rows k, columns l <= k: the lower triangle
            np.add(hank[k, :, :k + 1], toep[k, :, :k + 1], out=block[k, :, :k + 1])
            if base is not None:
                r0, r1 = k * n2, (k + 1) * n2
                K[r0:r1, :r1] += base[r0:r1, :r1]
        K[self.nh:, :self.nh] = 0.0 if base is None else base[self.nh:, :self.nh]
        K[self.nh:, self.nh:] = _gamma_schur(T[0]) + (0.0 if base is None else base[self.nh:, self.nh:])
        return K


class _SchurPairs:
    """Index maps of the products behind the Schur matrix, over pairs (u, v) = ((i, j), (a, b)).

    h1, h2 (Hankel T_bi T_ja) and t1, t2 (Toeplitz T_ai T_jb) index the row-major T for the
    pairs with u <= v; ``full`` maps each of the n2^2 pairs u * n2 + v to its u <= v column and
    ``swapped`` marks u > v.
    """

    def __init__(self, nc):
        n2 = nc * nc
        u, v = np.triu_indices(n2)
        i, j = np.divmod(u, nc)
        a, b = np.divmod(v, nc)
        self.h1, self.h2 = b * nc + i, j * nc + a
        self.t1, self.t2 = a * nc + i, j * nc + b
        col = np.zeros((n2, n2), int)
        col[u, v] = col[v, u] = np.arange(len(u))
        self.full = col.ravel()
        self.swapped = np.greater.outer(np.arange(n2), np.arange(n2)).ravel()


def _folded(X, n):
    """X (m, c) summed over rows congruent mod n: (n, c). e^{-jk pi q / L} has period 2L in k."""
    m = len(X)
    if m <= n:
        return np.concatenate([X, np.zeros((n - m, X.shape[1]), X.dtype)])
    pad = np.concatenate([X, np.zeros((-m % n, X.shape[1]), X.dtype)])
    return pad.reshape(-1, n, X.shape[1]).sum(axis=0)


def _hankel_view(U, m, n2):
    """(m, n2, m, n2) view with [k, ij, l, ab] = U[k + l, ij * n2 + ab]."""
    s0, s1 = U.strides
    return np.lib.stride_tricks.as_strided(U, shape=(m, n2, m, n2), strides=(s0, n2 * s1, s0, s1),
                                           writeable=False)


def _toeplitz_view(V, m, n2):
    """(m, n2, m, n2) view with [k, ij, l, ab] = V[k - l + m - 1, ij * n2 + ab]."""
    s0, s1 = V.strides
    base = V[m - 1:]
    return np.lib.stride_tricks.as_strided(base, shape=(m, n2, m, n2), strides=(s0, n2 * s1, -s0, s1),
                                           writeable=False)


def _gamma_schur(T):
    """(nc^2, nc^2): entry ((i, j), (a, b)) = Re tr(T A_ij T A_ab), A_ij = (E_ij + E_ji) / 2."""
    nc = len(T)
    t1 = np.einsum('bi,ja->ijab', T, T)
    t2 = np.einsum('ai,jb->ijab', T, T)
    t3 = np.einsum('bj,ia->ijab', T, T)
    t4 = np.einsum('aj,ib->ijab', T, T)
    return 0.25 * np.real(t1 + t2 + t3 + t4).reshape(nc * nc, nc * nc)
