"""Passive VRFT PID: recovery of a known PID, sign and PSD constraints, optimality."""
import numpy as np
import pytest

from ifir_ros.core.errors import InputError
from ifir_ros.core.controllers.pid import pid_filter
from ifir_ros.core.synthesis.passive_pid import pid_regressors, synthesize_pid

TS = 0.005


def _segmented_pid_data(kp, ki, kd, tau, nc, seed, seg=(0, 700)):
    """u from the project's PID (reset at every segment start) driven by a random error."""
    rng = np.random.default_rng(seed)
    e = rng.standard_normal((1500, nc))
    ends = list(seg[1:]) + [len(e)]
    u = np.vstack([pid_filter(kp, ki, kd, TS, e[a:b], tau) for a, b in zip(seg, ends)])
    return e, u


@pytest.mark.parametrize('tau', [0.0, 0.02], ids=['raw_derivative', 'filtered_derivative'])
@pytest.mark.parametrize('passive', [True, False], ids=['passive', 'free'])
def test_recovers_siso_pid(tau, passive):
    kp, ki, kd = 3.0, 12.0, 0.04
    e, u = _segmented_pid_data(kp, ki, kd, tau, 1, seed=1)
    res = synthesize_pid(u, e, TS, segments=[0, 700], derivative_filter_tau=tau, passive=passive)
    np.testing.assert_allclose([res.kp[0, 0], res.ki[0, 0], res.kd[0, 0]], [kp, ki, kd], rtol=1e-7)
    assert res.cost < 1e-20 and res.cond > 1 and res.kp.shape == (1, 1)


def _gains(res):
    return np.array([res.kp[0, 0], res.ki[0, 0], res.kd[0, 0]])


def test_segments_matter():
    """The fit with segments equals least squares on each segment's own regressors stacked (no
    integrator or difference reaches across the boundary), recovers the PID that made the data,
    and differs measurably from a fit that treats the record as one."""
    kp, ki, kd = 3.0, 12.0, 0.04
    e, u = _segmented_pid_data(kp, ki, kd, 0.0, 1, seed=2)
    seg = synthesize_pid(u, e, TS, segments=[0, 700], passive=False)
    parts = [pid_regressors(e[a:b], TS) for a, b in ((0, 700), (700, len(e)))]
    psi = np.vstack([p[0] for p in parts])
    t = np.concatenate([parts[0][1], parts[1][1] + 700])
    per_segment = np.linalg.lstsq(psi, u[t, 0], rcond=None)[0]
    np.testing.assert_allclose(_gains(seg), per_segment, rtol=1e-10)
    np.testing.assert_allclose(per_segment, [kp, ki, kd], rtol=1e-9)
    joined = synthesize_pid(u, e, TS, passive=False)   # ignores the reset at sample 700
    assert abs(joined.ki[0, 0] - ki) > 0.1 * ki and abs(joined.kp[0, 0] - kp) > 1e-3 * kp
    assert joined.cost > 1e-3 and seg.cost < 1e-20


def test_siso_passive_clips_negative_gain_optimally():
    # data from a PID with kd < 0: the passive fit keeps kd = 0 and is the best such fit
    e, u = _segmented_pid_data(10.0, 5.0, -0.03, 0.0, 1, seed=3)
    free = synthesize_pid(u, e, TS, segments=[0, 700], passive=False)
    res = synthesize_pid(u, e, TS, segments=[0, 700], passive=True)
    gains = np.array([res.kp[0, 0], res.ki[0, 0], res.kd[0, 0]])
    assert np.all(gains >= 0) and gains[2] == pytest.approx(0.0, abs=1e-12) and gains[0] > 1.0
    assert res.cost > free.cost
    # KKT of the bound-constrained least squares: zero gradient on the positive gains,
    # nonnegative gradient on the gains at their bound 0
    psi, t = pid_regressors(e, TS, [0, 700])
    grad = 2 * psi.T @ (psi @ gains - u[t, 0])
    scale = np.abs(psi).T @ np.abs(u[t, 0])
    free_coord = gains > 0
    assert np.all(np.abs(grad[free_coord]) < 1e-8 * scale[free_coord])
    assert np.all(grad[~free_coord] > 0)


def _psd(rng, nc, lo):
    q, _ = np.linalg.qr(rng.standard_normal((nc, nc)))
    return q @ np.diag(rng.uniform(lo, 2.0, nc)) @ q.T


def test_recovers_mimo_psd_pid():
    rng = np.random.default_rng(4)
    kp, ki, kd = 5 * _psd(rng, 3, 0.5), 20 * _psd(rng, 3, 0.5), 0.05 * _psd(rng, 3, 0.5)
    e, u = _segmented_pid_data(kp, ki, kd, 0.01, 3, seed=5)
    res = synthesize_pid(u, e, TS, segments=[0, 700], derivative_filter_tau=0.01)
    for got, want in ((res.kp, kp), (res.ki, ki), (res.kd, kd)):
        np.testing.assert_allclose(got, want, atol=1e-6 * np.max(np.abs(want)))


def test_mimo_passive_gains_symmetric_psd_and_optimal():
    rng = np.random.default_rng(6)
    # neither symmetric nor PSD
    kp = np.array([[2.0, 1.5, 0.0], [-0.5, 1.0, 0.0], [0.0, 0.0, -1.0]])
    ki = np.diag([10.0, -4.0, 6.0])
    kd = 0.02 * np.eye(3)
    e, u = _segmented_pid_data(kp, ki, kd, 0.0, 3, seed=7)
    res = synthesize_pid(u, e, TS, segments=[0, 700])
    free = synthesize_pid(u, e, TS, segments=[0, 700], passive=False)
    for k in (res.kp, res.ki, res.kd):
        np.testing.assert_allclose(k, k.T, atol=1e-12)
        assert np.min(np.linalg.eigvalsh(k)) > -1e-7 * np.max(np.abs(k))
    assert res.cost > free.cost
    # no feasible (symmetric PSD) perturbation improves the cost
    psi, t = pid_regressors(e, TS, [0, 700])

    def cost(gains):
        theta = np.hstack(gains)
        return np.mean(np.sum((u[t] - psi @ theta.T) ** 2, axis=1))

    base = cost((res.kp, res.ki, res.kd))
    assert base == pytest.approx(res.cost, rel=1e-8)
    for _ in range(30):
        trial = []
        for k in (res.kp, res.ki, res.kd):
            step = rng.standard_normal((3, 3)) * 1e-3 * np.max(np.abs(k))
            w, v = np.linalg.eigh(k + 0.5 * (step + step.T))
            trial.append((v * np.maximum(w, 0)) @ v.T)
        assert cost(trial) >= base * (1 - 1e-9)


def test_bad_inputs():
    with pytest.raises(InputError, match='u'):
        synthesize_pid(np.zeros((10, 2)), np.zeros((10, 1)), TS)
    with pytest.raises(InputError, match='derivative_filter_tau'):
        synthesize_pid(np.zeros(10), np.ones(10), TS, derivative_filter_tau=-1.0)
    with pytest.raises(InputError, match='valid'):
        synthesize_pid(np.zeros(10), np.ones(10), TS, valid=np.zeros(10, bool))


def test_mimo_passive_gains_pass_the_certificate_exactly():
    """Gains that want to be singular come out PSD with a tiny positive floor, so the PID file
    passes certify_controller (an interior point alone leaves ~-1e-8 eigenvalues)."""
    import numpy as np
    from ifir_ros.core.controllers.spec import ControllerSpec
    from ifir_ros.core.synthesis.passive_pid import synthesize_pid
    from ifir_ros.core.passivity.controller_certificate import certify_controller
    rng = np.random.default_rng(11)
    e = rng.normal(size=(4000, 3))
    kp_true = np.array([[2.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, -1.0]])   # indefinite: binds
    u = e @ kp_true.T + 0.01 * rng.normal(size=(4000, 3))
    fit = synthesize_pid(u, e, 0.005)
    for k in (fit.kp, fit.ki, fit.kd):
        assert np.allclose(k, k.T) and np.linalg.eigvalsh(k)[0] > 0
    spec = ControllerSpec(kind='pid', ts=0.005, nc=3, kp=fit.kp, ki=fit.ki, kd=fit.kd)
    assert certify_controller(spec).certified
    assert abs(fit.kp[0, 0] - 2.0) < 0.05
