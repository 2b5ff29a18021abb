"""The correlation Gram equals the dense-regressor Gram, with segments and masks."""

import numpy as np
import pytest

from ifir_ros.core.errors import InputError
from ifir_ros.core.vrft.gram import cross_gram_matrix, dense_gram, ifir_gram, regressor_rows


def _data(n, nc, seed):
    rng = np.random.default_rng(seed)
    e = np.cumsum(rng.standard_normal((n, nc)), axis=0) * 0.1 + rng.standard_normal((n, nc))
    u = rng.standard_normal((n, nc))
    return e, u


def _assert_same(fast, dense):
    scale = np.max(np.abs(dense.R))
    np.testing.assert_allclose(fast.R, dense.R, rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(fast.b, dense.b, rtol=0, atol=1e-9 * np.max(np.abs(dense.b)))
    np.testing.assert_allclose(fast.uu, dense.uu, rtol=1e-12)
    assert fast.n == dense.n and fast.m == dense.m and fast.nc == dense.nc


CASES = [
    # nc, m, N, segments, invalid samples
    (1, 1, 200, None, []),
    (1, 12, 900, None, []),
    (1, 12, 900, [0, 300, 310, 620], [40, 41, 500, 899]),
    (3, 7, 700, [250, 480], [10, 300, 301, 302, 699]),
    (3, 1, 300, [100], [5]),
    (2, 20, 400, [0, 15, 200], list(range(60, 75))),
]


@pytest.mark.parametrize('nc, m, n, segments, bad', CASES,
                         ids=['siso_m1', 'siso', 'siso_seg_mask', 'mimo_seg_mask', 'mimo_m1',
                              'short_segment'])
def test_fast_gram_equals_dense(nc, m, n, segments, bad):
    e, u = _data(n, nc, seed=m + n)
    valid = np.ones(n, bool)
    valid[bad] = False
    ts = 0.005
    fast = ifir_gram(e, u, m, ts, segments, valid)
    dense = dense_gram(e, u, m, ts, segments, valid)
    assert dense.n > 0
    _assert_same(fast, dense)


def test_cross_gram_equals_dense_product():
    e1, _ = _data(600, 3, seed=1)
    e2, _ = _data(600, 3, seed=2)
    valid = np.ones(600, bool)
    valid[[100, 101, 450]] = False
    phi1, t1 = regressor_rows(e1, 6, 0.01, [0, 200], valid)
    phi2, t2 = regressor_rows(e2, 6, 0.01, [0, 200], valid)
    assert np.array_equal(t1, t2)
    r12 = cross_gram_matrix(e1, e2, 6, 0.01, [0, 200], valid)
    np.testing.assert_allclose(r12, phi1.T @ phi2, atol=1e-9 * np.max(np.abs(phi1.T @ phi2)))
    assert np.max(np.abs(r12 - r12.T)) > 1e-3          # genuinely not symmetric


def test_fast_gram_cost_and_condition():
    e, u = _data(2000, 1, seed=5)
    g = ifir_gram(e, u, 10, 0.005)
    phi, t = regressor_rows(e, 10, 0.005)
    theta = np.linalg.solve(g.R, g.b[0])
    # cost of the least-squares solution equals the residual of the dense fit
    resid = u[t, 0] - phi @ theta
    assert g.cost(theta[None]) == pytest.approx(np.mean(resid ** 2), rel=1e-9)
    assert g.condition_number() == pytest.approx(np.linalg.cond(phi) ** 2, rel=1e-6)


def test_bad_inputs():
    e, u = _data(50, 2, seed=0)
    with pytest.raises(InputError, match='order'):
        ifir_gram(e, u, 0, 0.01)
    with pytest.raises(InputError, match='u'):
        ifir_gram(e, u[:, :1], 3, 0.01)
    with pytest.raises(InputError, match='valid'):
        ifir_gram(e, u, 3, 0.01, valid=np.ones(10, bool))
