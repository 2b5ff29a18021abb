"""Every QP backend reaches the same optimum and satisfies the common dual convention."""
import numpy as np
import pytest

from ifir_ros.core.errors import InputError
from ifir_ros.core.synthesis.qp import QP, QPStatus, SOLVERS, solve_qp


def small_qp(seed=0):
    rng = np.random.default_rng(seed)
    n = 8
    M = rng.normal(size=(n, n))
    P = M @ M.T + 0.1 * np.eye(n)
    q = 5 * rng.normal(size=n)
    A = rng.normal(size=(5, n))
    l = np.array([-1.0, -np.inf, 0.5, -0.2, -3.0])
    u = np.array([1.0, 0.3, 0.5, np.inf, 3.0])              # row 2 is an equality
    return QP(P, q, A, l, u, lb=np.full(n, -0.4), ub=np.full(n, 0.6))


@pytest.mark.parametrize('solver', SOLVERS)
def test_backends_agree_and_satisfy_kkt(solver):
    qp = small_qp()
    ref = solve_qp(qp, 'daqp', tol=1e-10)
    res = solve_qp(qp, solver, tol=1e-9)
    assert res.status is QPStatus.SOLVED and res.solver == solver
    assert res.obj == pytest.approx(ref.obj, rel=1e-5)
    np.testing.assert_allclose(res.x, ref.x, atol=1e-5)
    assert qp.violation(res.x) < 1e-6
    # Stationarity with the documented sign convention.
    grad = qp.P @ res.x + qp.q + qp.A.T @ res.y + res.y_bounds
    assert np.max(np.abs(grad)) < 1e-5


def test_unconstrained_optimum_closed_form():
    qp = small_qp()
    free = QP(qp.P, qp.q)
    for solver in SOLVERS:
        res = solve_qp(free, solver)
        np.testing.assert_allclose(res.x, np.linalg.solve(qp.P, -qp.q), rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize('solver', SOLVERS)
def test_infeasible_is_a_status_not_an_exception(solver):
    A = np.array([[1.0, 0.0], [1.0, 0.0]])
    qp = QP(np.eye(2), np.zeros(2), A, np.array([1.0, -np.inf]), np.array([np.inf, -1.0]))
    res = solve_qp(qp, solver)
    # x_0 >= 1 and x_0 <= -1: every backend must say primal infeasible (not a failure or a limit)
    assert res.status is QPStatus.PRIMAL_INFEASIBLE and not res.ok


def test_warm_start_from_optimum_is_accepted_and_same_answer():
    qp = small_qp(1)
    cold = solve_qp(qp, 'daqp')
    for solver in ('daqp', 'osqp'):
        warm = solve_qp(qp, solver, warm_start=cold)
        assert warm.obj == pytest.approx(cold.obj, rel=1e-6)


def test_misuse_raises_input_error():
    qp = small_qp()
    with pytest.raises(InputError, match='solver'):
        solve_qp(qp, 'gurobi')
    with pytest.raises(InputError, match='A'):
        QP(np.eye(2), np.zeros(2), np.ones((1, 3)), np.zeros(1), np.ones(1))
    with pytest.raises(InputError, match='l'):
        QP(np.eye(2), np.zeros(2), np.ones((1, 2)), np.ones(1), np.zeros(1))
    with pytest.raises(InputError, match='warm_start'):
        solve_qp(qp, 'daqp', warm_start=np.zeros(3))


def test_time_limit_is_validated_and_accepted():
    qp = small_qp()
    with pytest.raises(InputError, match='time_limit'):
        solve_qp(qp, 'daqp', time_limit=-1.0)
    ref = solve_qp(qp, 'daqp')
    for solver in ('daqp', 'osqp'):
        res = solve_qp(qp, solver, time_limit=10.0)          # generous: must not change the answer
        assert res.ok and res.obj == pytest.approx(ref.obj, rel=1e-5)
