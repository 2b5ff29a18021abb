"""Passive iFIR synthesis: optimality, constraints, certificate, closed-loop stability."""
import numpy as np
import pytest
import scipy.signal as sig

from ifir_ros.core.errors import InputError
from ifir_ros.core.vrft.gram import dense_gram, regressor_rows
from ifir_ros.core.passivity.hermitian import min_eig_grid
from ifir_ros.core.passivity.certificate import certify
from ifir_ros.core.synthesis.qp import QP, solve_qp
from ifir_ros.core.synthesis.passive_ifir import SynthesisOptions, synthesize_ifir

TS = 0.005


def plant_tf():
    """Velocity plant 1/(J s + c) + r s / (s^2 + 2 z w s + w^2): rigid inertia + a 4 Hz mode."""
    J, c, w, z, r = 0.08, 0.05, 2 * np.pi * 4.0, 0.02, 4.0
    d2 = [1.0, 2 * z * w, w * w]
    num = np.polyadd(d2, np.polymul([r, 0.0], [J, c]))
    return num, np.polymul([J, c], d2)


def vrft_data(n=3000, m=30, noise=2e-3, seed=0):
    rng = np.random.default_rng(seed)
    num, den = plant_tf()
    numd, dend, _ = sig.cont2discrete((num, den), TS, method='zoh')
    t = np.arange(n) * TS
    u = sum(np.cos(2 * np.pi * f * t + rng.uniform(0, 6.3)) for f in np.geomspace(0.2, 40, 25)) / 5
    y = sig.lfilter(np.ravel(numd), dend, u) + noise * rng.standard_normal(n)
    a = np.exp(-TS / 0.05)
    e = (y[1:] - a * y[:-1]) / (1 - a) - y[:-1]            # exact inverse of the ZOH 1st-order M_r
    return dense_gram(e, u[:-1], m, TS), e, u[:-1], (np.ravel(numd), dend)


@pytest.fixture(scope='module')
def plant_data():
    return vrft_data()


@pytest.fixture(scope='module')
def siso():
    """Data fitted by a NON-passive iFIR (F(pi) < 0), so Theorem 1's constraints bind."""
    rng = np.random.default_rng(5)
    n, m = 3000, 30
    e = rng.standard_normal(n)
    h = np.zeros(m)
    h[:3] = [1.0, 1.2, 0.1]                                     # F(pi) = 2 (1 - 1.2 + 0.1) < 0
    u = np.convolve(e, h)[:n] + TS * 2.0 * np.cumsum(e) + 0.05 * rng.standard_normal(n)
    return dense_gram(e, u, m, TS), e, u, None


def test_unconstrained_equals_dense_lstsq(siso):
    g, e, u, _ = siso
    res = synthesize_ifir(g, SynthesisOptions(enforce_passivity=False))
    phi, rows = regressor_rows(e, g.m, TS)
    theta = np.linalg.lstsq(phi, u[rows], rcond=None)[0]
    np.testing.assert_allclose(res.H[:, 0, 0], theta[:-1], rtol=1e-6, atol=1e-8 * np.abs(theta).max())
    assert res.Gamma[0, 0] == pytest.approx(theta[-1], rel=1e-6)
    assert res.objective == pytest.approx(np.mean((u[rows] - phi @ theta) ** 2), rel=1e-9)


def test_unconstrained_non_passive_is_reported_uncertified(siso):
    g = siso[0]
    res = synthesize_ifir(g, SynthesisOptions(enforce_passivity=False))
    assert min_eig_grid(res.H, 2 ** 16)[1].min() < 0          # independent check: it is not passive
    assert res.status == 'unconstrained' and not res.certificate.certified


def test_passive_solution_meets_every_constraint(siso):
    g = siso[0]
    opts = SynthesisOptions(eps=1e-3, grid_M=200, rho0=5.0, rho=0.9)
    res = synthesize_ifir(g, opts)
    h = res.H[:, 0, 0]
    assert res.status == 'certified' and res.certificate.certified
    assert np.all(np.abs(h) <= 5.0 * 0.9 ** np.arange(g.m) + 1e-12)
    assert res.Gamma[0, 0] >= 0
    thq = np.linspace(0, np.pi, 201)
    F = 2 * np.cos(np.outer(thq, np.arange(g.m))) @ h
    assert F.min() >= 1e-3 - 1e-7                              # Theorem 1's sampled rows
    assert certify(res.H, res.Gamma).certified                  # independent re-check
    free = synthesize_ifir(g, SynthesisOptions(enforce_passivity=False))
    assert res.objective > free.objective                      # the constraints bind here


def test_solvers_and_methods_reach_the_same_optimum(siso):
    g = siso[0]
    base = dict(eps=1e-3, grid_M=100)
    ref = synthesize_ifir(g, SynthesisOptions(**base))
    for kw in (dict(solver='piqp'), dict(solver='clarabel'), dict(method='dual'),
               dict(solver='osqp', tol=1e-8)):
        res = synthesize_ifir(g, SynthesisOptions(**base, **kw))
        assert res.certificate.certified, kw
        assert res.objective == pytest.approx(ref.objective, rel=1e-5), kw


def closed_loop_poles(h, gamma, plant):
    """Poles of the loop u = C(r - y), C(z) = sum h_k z^-k + TS gamma / (1 - z^-1), y = P u."""
    bp, ap = plant                                              # P = bp(z^-1) / ap(z^-1)
    bc = np.convolve(h, [1.0, -1.0])
    bc[0] += TS * gamma
    ac = np.array([1.0, -1.0])
    a, b = np.convolve(ac, ap), np.convolve(bc, bp)             # coefficients of z^0, z^-1, ...
    char = np.zeros(max(len(a), len(b)))
    char[:len(a)] += a
    char[:len(b)] += b                                          # left-aligned: powers of z^-1
    return np.roots(char)


def test_passive_controller_stabilises_flexible_plant(plant_data):
    g, _, _, plant = plant_data
    res = synthesize_ifir(g, SynthesisOptions(eps=1e-3, grid_M=200))
    assert res.certificate.certified
    poles = closed_loop_poles(res.H[:, 0, 0], res.Gamma[0, 0], plant)
    assert np.max(np.abs(poles)) < 1.0


def test_mimo_passive_certified_symmetric_psd():
    rng = np.random.default_rng(3)
    nc, m, n = 2, 12, 2500
    e = rng.standard_normal((n, nc))
    Htrue = rng.normal(size=(m, nc, nc)) * 0.6 ** np.arange(m)[:, None, None]
    u = np.stack([sum(np.convolve(e[:, j], Htrue[:, i, j])[:n] for j in range(nc))
                  for i in range(nc)], axis=1) + 0.01 * rng.standard_normal((n, nc))
    g = dense_gram(e, u, m, TS)
    free = synthesize_ifir(g, SynthesisOptions(enforce_passivity=False))
    assert not free.certificate.certified
    for method in ('dual', 'primal'):
        res = synthesize_ifir(g, SynthesisOptions(eps=1e-3, grid_M=64, rho0=2.0, rho=0.9, method=method))
        assert res.certificate.certified, method
        np.testing.assert_array_equal(res.Gamma, res.Gamma.T)
        assert np.linalg.eigvalsh(res.Gamma)[0] >= 0
        assert np.all(np.abs(res.H) <= 2.0 * 0.9 ** np.arange(m)[:, None, None] / nc + 1e-12)
        th = np.linspace(0, np.pi, 65)
        ph = np.exp(-1j * np.outer(th, np.arange(m)))
        G = np.einsum('rk,kij->rij', ph, res.H)
        lam = np.linalg.eigvalsh(G + np.conj(np.swapaxes(G, 1, 2)))[:, 0]
        assert lam.min() >= 1e-3 - 1e-6
        assert res.objective >= free.objective
        if method == 'dual':
            ref = res.objective
        else:
            assert res.objective == pytest.approx(ref, rel=1e-5)


@pytest.mark.parametrize('field,value', [('rho', 1.0), ('rho', 0.0), ('rho0', 0.5), ('eps', -1.0),
                                         ('grid_M', 1), ('solver', 'cplex'), ('max_rounds', 0),
                                         ('method', 'x'), ('deep_cut', -0.1), ('deep_cut', 1.0),
                                         ('prune_rounds', -1), ('prune_rounds', 1.5)])
def test_options_validation_names_field(field, value):
    with pytest.raises(InputError, match=field):
        SynthesisOptions(**{field: value})


def mimo_gram(nc=2, m=12, n=2500, seed=3):
    rng = np.random.default_rng(seed)
    e = rng.standard_normal((n, nc))
    Htrue = rng.normal(size=(m, nc, nc)) * 0.6 ** np.arange(m)[:, None, None]
    u = np.stack([sum(np.convolve(e[:, j], Htrue[:, i, j])[:n] for j in range(nc))
                  for i in range(nc)], axis=1) + 0.01 * rng.standard_normal((n, nc))
    return dense_gram(e, u, m, TS)


@pytest.mark.parametrize('case', ['siso', 'mimo2', 'mimo3'])
def test_dual_equals_primal_optimum(siso, case):
    """The exchange method through its dual reaches the primal QP's optimum (same rows)."""
    if case == 'siso':
        g, opts = siso[0], dict(eps=1e-3, grid_M=100, rho0=5.0, rho=0.9)
    else:
        g = mimo_gram(nc=2) if case == 'mimo2' else mimo_gram(nc=3, m=10, seed=4)
        opts = dict(eps=1e-3, grid_M=48, rho0=2.0, rho=0.9)
    # prune_rounds=0 and deep_cut=0: both engines see the same rows each round (deep cuts make
    # the end point depend, within the cut depth, on the path the rounding errors take).
    dual = synthesize_ifir(g, SynthesisOptions(method='dual', prune_rounds=0, deep_cut=0.0, **opts))
    primal = synthesize_ifir(g, SynthesisOptions(method='primal', deep_cut=0.0, **opts))
    free = synthesize_ifir(g, SynthesisOptions(enforce_passivity=False))
    assert dual.status == primal.status == 'certified'
    assert dual.solver.endswith('/dual') and SynthesisOptions().method == 'auto'
    assert dual.objective == pytest.approx(primal.objective, rel=1e-6)
    assert dual.objective > free.objective * (1 + 1e-6)           # the constraints bind


def test_loop_certifies_a_dip_between_samples():
    """With only Theorem 1's sampled rows the optimum dips below 0 between samples;
    the exchange loop must find the dip and certify."""
    rng = np.random.default_rng(11)
    n, m, M = 4000, 60, 8
    e = rng.standard_normal(n)
    k = np.arange(m)
    h = 0.9 ** k * np.cos(1.3 * k) * 2.0                       # strongly resonant: F dips near 1.3 rad
    h[0] = 0.2
    u = np.convolve(e, h)[:n] + 0.01 * rng.standard_normal(n)
    g = dense_gram(e, u, m, TS)
    # Independent reference: the QP with only the M + 1 sampled rows (Theorem 1 alone).
    thq = np.linspace(0, np.pi, M + 1)
    A = np.zeros((M + 1, m + 1))
    A[:, :m] = 2 * np.cos(np.outer(thq, k))
    qp = QP(g.R, -g.b[0], A, np.full(M + 1, 1e-3), np.full(M + 1, np.inf),
            lb=np.r_[np.full(m, -1e3), 0.0], ub=np.r_[np.full(m, 1e3), np.inf])
    sampled = solve_qp(qp, 'daqp').x
    assert min_eig_grid(sampled[:m], 2 ** 16)[1].min() < -1e-2      # dips between the samples
    res = synthesize_ifir(g, SynthesisOptions(eps=1e-3, grid_M=M))
    assert res.status == 'certified' and res.rounds > 1
    assert min_eig_grid(res.H, 2 ** 20)[1].min() >= 0.0
    assert res.certificate.bound <= min_eig_grid(res.H, 2 ** 20)[1].min()


def test_zero_eps_terminates_with_certificate_or_reason(siso):
    """eps = 0 leaves no margin for the certificate: the loop raises the margin locally and
    ends within max_rounds (certified, or not_certified with a reason)."""
    res = synthesize_ifir(siso[0], SynthesisOptions(eps=0.0, grid_M=50, max_rounds=25))
    assert res.rounds <= 25
    assert res.status == 'certified' or res.status.startswith('not_certified: ')
    assert res.certificate.certified == (res.status == 'certified')
    if res.certificate.certified:
        assert min_eig_grid(res.H, 2 ** 18)[1].min() >= 0.0


def _closed_loop_step(controller, plant, n=400):
    """Step response of the discrete loop y = P(u), u = C(r - y); P strictly proper (ZOH model)."""
    b, a = plant
    b, a = np.asarray(b, float) / a[0], np.asarray(a, float) / a[0]
    nb = len(b)
    y = np.zeros(n)
    u = np.zeros(n)
    for t in range(n):
        # y(t) from past u and y only (b[0] == 0: strictly proper)
        y[t] = sum(b[k] * u[t - k] for k in range(1, nb) if t - k >= 0) - \
            sum(a[k] * y[t - k] for k in range(1, len(a)) if t - k >= 0)
        u[t] = float(np.ravel(controller.step(1.0 - y[t]))[0])
    return y


def test_passive_ifir_tracks_the_reference_better_than_the_vrft_pid():
    """On a flexible plant probed broadband, the extra freedom of the passive iFIR pays off.

    Measured: m = 120 gives NRMSE 0.033 against the VRFT PID's 0.044 (m = 30: 0.042, m = 10: 0.041).
    """
    from ifir_ros.core.controllers.ifir import IFIRController
    from ifir_ros.core.signals.metrics import nrmse
    from ifir_ros.core.controllers.pid import PIDController
    from ifir_ros.core.synthesis.passive_pid import synthesize_pid
    g, e, u, plant = vrft_data(m=120)
    ifir = synthesize_ifir(g, SynthesisOptions(eps=1e-3, grid_M=200))
    assert ifir.certificate.certified
    pid = synthesize_pid(u, e, TS)
    target = sig.lfilter([0.0, 1 - np.exp(-TS / 0.05)], [1.0, -np.exp(-TS / 0.05)], np.ones(400))
    y_ifir = _closed_loop_step(IFIRController(ifir.H, ifir.Gamma, TS), plant)
    y_pid = _closed_loop_step(PIDController(pid.kp, pid.ki, pid.kd, TS), plant)
    assert nrmse(y_ifir, target) < 0.85 * nrmse(y_pid, target)


MIMO3_OPTIONS = dict(eps=1e-3, rho0=2.0, rho=0.95, max_rounds=80)


@pytest.fixture(scope='module')
def mimo3_plain_exchange():
    """The 3x3 fit of the mimo3 tests and its plain exchange method's result (eigenvector cuts,
    deep_cut=0, every row kept): the reference two tests compare with, and the slowest solve of
    this file, so it is solved once."""
    g = mimo_gram(nc=3, m=40, n=4000, seed=4)
    return g, synthesize_ifir(g, SynthesisOptions(method='dual', deep_cut=0.0, prune_rounds=0,
                                                  **MIMO3_OPTIONS))


def test_mimo3_deep_cuts_and_pruning_match_the_plain_exchange_method(mimo3_plain_exchange):
    """3x3, m=40, strongly non-passive fit (min eig F about -6.9): the default loop (deep cuts,
    pruned rows) certifies in fewer rounds and reaches the plain exchange method's optimum
    (deep_cut=0, every row kept) to 1e-4 relative cost; both satisfy Theorem 1's sampled LMIs,
    checked here with LAPACK eigenvalues on the sample grid."""
    g, slow = mimo3_plain_exchange
    free = synthesize_ifir(g, SynthesisOptions(enforce_passivity=False))
    fast = synthesize_ifir(g, SynthesisOptions(method='dual', **MIMO3_OPTIONS))
    assert free.certificate.min_eig_F < -1.0
    assert slow.status == fast.status == 'certified'
    assert certify(fast.H, fast.Gamma).certified                      # independent re-check
    assert fast.rounds < slow.rounds
    assert fast.objective == pytest.approx(slow.objective, rel=1e-4)
    assert fast.objective >= slow.objective * (1 - 1e-6)              # deep cuts only add margin
    th = np.linspace(0, np.pi, SynthesisOptions().grid_M + 1)
    ph = np.exp(-1j * np.outer(th, np.arange(g.m)))
    G = np.einsum('rk,kij->rij', ph, fast.H)
    assert np.linalg.eigvalsh(G + np.conj(np.swapaxes(G, 1, 2)))[:, 0].min() >= 1e-3 * (1 - 1e-5)
    np.testing.assert_array_equal(fast.Gamma, fast.Gamma.T)


def test_mimo3_interior_point_reaches_the_exchange_optimum_and_theorem1(mimo3_plain_exchange):
    """The interior-point method on exact 3x3 cones and the plain exchange method (eigenvector
    cuts, every row kept) solve the same Theorem 1 problem by different algorithms: same cost to
    1e-4 relative; the IPM's controller meets the sampled LMIs (LAPACK eigenvalues) and the box
    bounds, Gamma is symmetric PSD, and an independent certify() passes."""
    g, cuts = mimo3_plain_exchange
    ipm = synthesize_ifir(g, SynthesisOptions(method='ipm', **MIMO3_OPTIONS))
    assert ipm.status == cuts.status == 'certified' and ipm.solver == 'ipm'
    assert ipm.objective == pytest.approx(cuts.objective, rel=1e-4)
    assert certify(ipm.H, ipm.Gamma).certified
    M = SynthesisOptions().grid_M
    th = np.linspace(0, np.pi, M + 1)
    ph = np.exp(-1j * np.outer(th, np.arange(g.m)))
    G = np.einsum('rk,kij->rij', ph, ipm.H)
    assert np.linalg.eigvalsh(G + np.conj(np.swapaxes(G, 1, 2)))[:, 0].min() >= 1e-3 * (1 - 1e-6)
    bound = 2.0 * 0.95 ** np.arange(g.m) / 3
    assert np.all(np.abs(ipm.H) <= bound[:, None, None] * (1 + 1e-12))
    np.testing.assert_array_equal(ipm.Gamma, ipm.Gamma.T)
    assert np.linalg.eigvalsh(ipm.Gamma)[0] >= 0.0


def test_auto_hands_a_large_working_set_to_the_interior_point_method(monkeypatch):
    """'auto' starts with the exchange method and, once its rows outgrow the switch threshold,
    continues with the interior-point method; the result is certified and equals the IPM's own
    optimum."""
    import ifir_ros.core.synthesis.exchange as exchange
    monkeypatch.setattr(exchange, '_SWITCH_ROWS', 20)
    g = mimo_gram(nc=3, m=40, n=4000, seed=4)
    opts = dict(eps=1e-3, rho0=2.0, rho=0.95)
    auto = synthesize_ifir(g, SynthesisOptions(**opts))
    ipm = synthesize_ifir(g, SynthesisOptions(method='ipm', **opts))
    assert auto.solver == 'auto: daqp/dual, then ipm' and auto.status == 'certified'
    assert auto.rounds >= 2
    assert auto.objective == pytest.approx(ipm.objective, rel=1e-5)


def test_siso_auto_stays_with_the_exchange_method(siso):
    """SISO rows are exact, so the exchange method is never handed over."""
    res = synthesize_ifir(siso[0], SynthesisOptions(eps=1e-3, grid_M=64))
    assert res.solver == 'daqp/dual'


def _dipping_siso_gram():
    """A SISO fit whose sampled-LMI optimum dips between sparse samples (m = 60)."""
    rng = np.random.default_rng(11)
    n, m = 4000, 60
    e = rng.standard_normal(n)
    k = np.arange(m)
    h = 0.9 ** k * np.cos(1.3 * k) * 2.0
    h[0] = 0.2
    return dense_gram(e, np.convolve(e, h)[:n] + 0.01 * rng.standard_normal(n), m, TS)


def test_interior_point_rounds_repair_dips_between_its_lmis():
    """With Theorem 1's 9 samples alone (ipm_grid_factor=0) the first interior-point optimum dips
    below 0 between them (as in the exchange method's case above); the dips join as lifted
    LMIs (no Fejer lift here: lift_gap = 0) and a later solve is certified, also on a 2^20 grid."""
    g = _dipping_siso_gram()
    res = synthesize_ifir(g, SynthesisOptions(eps=1e-3, grid_M=8, method='ipm', ipm_grid_factor=0, lift_gap=0.0))
    assert res.status == 'certified' and res.rounds > 1 and res.solver == 'ipm'
    assert min_eig_grid(res.H, 2 ** 20)[1].min() >= 0.0
    assert res.certificate.bound <= min_eig_grid(res.H, 2 ** 20)[1].min()


def test_interior_point_lifts_its_dips_instead_of_solving_again():
    """With Theorem 1's 65 samples alone the first interior-point optimum dips below eps between
    them. Lifted by nonnegative Fejer bumps (one small QP) it is certified after that one solve;
    without the lift (lift_gap = 0) repair LMIs take further solves. The first solve relaxes
    F >= eps I on [0, pi], so its lower bound is below both results (each is feasible for it);
    the lifted cost is within lift_gap of it, F >= eps holds at the samples and F >= 0 on 2^20
    angles."""
    g = _dipping_siso_gram()
    opts = dict(eps=1e-3, grid_M=64, method='ipm', ipm_grid_factor=0)
    lifted = synthesize_ifir(g, SynthesisOptions(**opts))
    repaired = synthesize_ifir(g, SynthesisOptions(lift_gap=0.0, **opts))
    assert lifted.status == repaired.status == 'certified'
    assert lifted.solver == 'ipm + lift' and lifted.rounds == 1
    assert repaired.solver == 'ipm' and repaired.rounds > 1
    assert lifted.lower_bound == pytest.approx(repaired.lower_bound, rel=1e-12)
    assert lifted.lower_bound <= min(lifted.objective, repaired.objective)
    assert lifted.objective <= (1 + SynthesisOptions().lift_gap) * lifted.lower_bound
    assert certify(lifted.H, lifted.Gamma).certified
    assert min_eig_grid(lifted.H, 2 ** 20)[1].min() >= 0.0
    th = np.linspace(0, np.pi, 65)
    F = 2.0 * np.cos(np.outer(th, np.arange(g.m))) @ lifted.H.reshape(g.m)
    assert F.min() >= 1e-3 * (1 - 1e-6)


def test_interior_point_keeps_theorem1_samples_off_its_own_grid():
    """M = 200 samples are not on the IPM's uniform grid of 512 intervals (which replaces them):
    the result still meets F(q pi / M) >= eps I (LAPACK eigenvalues), the box and Gamma's
    constraints, and costs what the repair path (samples added as LMIs) costs, to 1e-5."""
    g = mimo_gram(nc=3, m=40, n=4000, seed=4)
    opts = dict(eps=1e-3, rho0=2.0, rho=0.95, grid_M=200, method='ipm')
    res = synthesize_ifir(g, SynthesisOptions(**opts))
    repaired = synthesize_ifir(g, SynthesisOptions(lift_gap=0.0, **opts))
    assert res.status == repaired.status == 'certified'
    assert res.objective == pytest.approx(repaired.objective, rel=1e-5)
    th = np.linspace(0, np.pi, 201)
    G = np.einsum('rk,kij->rij', np.exp(-1j * np.outer(th, np.arange(g.m))), res.H)
    assert np.linalg.eigvalsh(G + np.conj(np.swapaxes(G, 1, 2)))[:, 0].min() >= 1e-3 * (1 - 1e-6)
    bound = 2.0 * 0.95 ** np.arange(g.m) / 3
    assert np.all(np.abs(res.H) <= bound[:, None, None] * (1 + 1e-12))
    np.testing.assert_array_equal(res.Gamma, res.Gamma.T)
    assert np.linalg.eigvalsh(res.Gamma)[0] >= 0.0 and certify(res.H, res.Gamma).certified


def test_auto_goes_on_with_the_exchange_method_when_the_interior_point_method_fails(monkeypatch):
    """The hand-over never leaves 'auto' worse off than the exchange method alone: an IPM that
    does not certify (here: forced to fail) hands back, and the exchange method certifies."""
    import ifir_ros.core.synthesis.exchange as exchange
    import ifir_ros.core.synthesis.interior_point as ipm_rounds
    from ifir_ros.core.synthesis.lmi_solver import IpmResult
    monkeypatch.setattr(exchange, '_SWITCH_ROWS', 20)
    calls = []

    def failing_ipm(problem, settings, x0=None):
        calls.append(1)
        return IpmResult(x=np.zeros(len(problem.q)), status='numerical_error: forced', iterations=1,
                         gap=np.inf, primal_residual=np.inf, dual_residual=np.inf, Z=None)
    monkeypatch.setattr(ipm_rounds, 'solve_lmi_qp', failing_ipm)
    g = mimo_gram(nc=3, m=40, n=4000, seed=4)
    opts = dict(eps=1e-3, rho0=2.0, rho=0.95, max_rounds=80)
    auto = synthesize_ifir(g, SynthesisOptions(**opts))
    alone = synthesize_ifir(g, SynthesisOptions(method='dual', **opts))
    assert calls == [1]
    assert auto.status == 'certified' and auto.solver == 'daqp/dual'
    assert auto.objective == pytest.approx(alone.objective, rel=1e-9)
