"""IFIRController vs the batch reference, the integrator's form, bumpless swaps, state, FRF."""
import numpy as np
import pytest

from ifir_ros.core.errors import InputError
from ifir_ros.core.controllers.ifir import IFIRController, ifir_filter

TS = 0.005


def _random_ifir(rng, m, nc):
    H = rng.normal(size=(m, nc, nc)) / m
    A = rng.normal(size=(nc, nc))
    return H, A @ A.T


def _stream(ctrl, e):
    return np.array([ctrl.step(ek) for ek in e])


@pytest.mark.parametrize('m,nc', [(1, 1), (7, 1), (50, 1), (20, 3)], ids=['m1', 'siso7', 'siso50', 'mimo3'])
def test_streaming_matches_batch(m, nc):
    rng = np.random.default_rng(m + nc)
    H, G = _random_ifir(rng, m, nc)
    e = rng.normal(size=(400, nc))
    u = _stream(IFIRController(H, G, TS), e)
    np.testing.assert_allclose(u, ifir_filter(H, G, TS, e), rtol=0, atol=1e-12)


def test_siso_scalar_forms():
    rng = np.random.default_rng(0)
    h = rng.normal(size=30)
    e = rng.normal(size=200)
    ctrl = IFIRController(h, 2.0, TS)
    u = np.array([ctrl.step(float(ek))[0] for ek in e])
    # Independent direct sum of the definition.
    ref = [sum(h[k] * e[t - k] for k in range(30) if t - k >= 0) + TS * 2.0 * e[:t + 1].sum()
           for t in range(200)]
    np.testing.assert_allclose(u, ref, atol=1e-12)
    np.testing.assert_allclose(ifir_filter(h, 2.0, TS, e), ref, atol=1e-12)


def test_integrator_includes_current_error():
    H = np.array([[[0.3, 0.1], [0.0, 0.2]], [[1.0, 0.0], [0.0, 1.0]]])
    G = np.array([[4.0, 1.0], [1.0, 3.0]])
    ctrl = IFIRController(H, G, TS)
    e = np.array([1.0, 1.0])
    np.testing.assert_allclose(ctrl.step(e), (H[0] + TS * G) @ e, atol=1e-15)
    np.testing.assert_allclose(ctrl.step(e), (H[0] + H[1] + 2 * TS * G) @ e, atol=1e-15)


def test_bumpless_swap_same_and_new_order():
    rng = np.random.default_rng(3)
    H1, G1 = _random_ifir(rng, 25, 3)
    e = rng.normal(size=(120, 3))
    for m2 in (25, 10, 40):
        H2, G2 = _random_ifir(rng, m2, 3)
        ctrl = IFIRController(H1, G1, TS)
        u = _stream(ctrl, e[:80])
        ctrl.swap(H2, G2)
        np.testing.assert_allclose(ctrl.last_output(), u[-1], atol=1e-12)
        after = _stream(ctrl, e[80:])
        # The new law's increments: a fresh new-law controller fed the history (zero-padded
        # beyond what the old buffer held) differs from the swapped one by a constant.
        hist = e[:80].copy()
        hist[:80 - min(25, m2)] = 0.0
        ref = ifir_filter(H2, G2, TS, np.vstack([hist, e[80:]]))
        np.testing.assert_allclose(np.diff(np.vstack([u[-1:], after]), axis=0),
                                   np.diff(ref[79:], axis=0), atol=1e-12)
        assert ctrl.order == m2


def test_swap_rejects_other_nc():
    ctrl = IFIRController(np.ones((3, 2, 2)), np.eye(2), TS)
    with pytest.raises(InputError, match='H'):
        ctrl.swap(np.ones(3), 1.0)


def test_state_round_trip_and_reset():
    rng = np.random.default_rng(5)
    H, G = _random_ifir(rng, 15, 2)
    e = rng.normal(size=(60, 2))
    a = IFIRController(H, G, TS)
    _stream(a, e[:30])
    state = a.get_state()
    assert state.window.shape == (15, 2)
    np.testing.assert_array_equal(state.window[0], e[29])
    b = IFIRController(H, G, TS)
    b.set_state(state)
    np.testing.assert_allclose(_stream(b, e[30:]), _stream(a, e[30:]), atol=1e-14)
    a.reset()
    np.testing.assert_allclose(_stream(a, e), ifir_filter(H, G, TS, e), atol=1e-12)
    with pytest.raises(InputError, match='window'):
        b.set_state(type(state)(np.zeros((3, 2)), np.zeros(2)))


def test_frequency_response_direct():
    rng = np.random.default_rng(7)
    H, G = _random_ifir(rng, 12, 2)
    theta = np.linspace(0, np.pi, 9)
    F = IFIRController(H, G, TS).frequency_response(theta)
    for n, th in enumerate(theta):
        direct = sum(H[k] * np.exp(-1j * k * th) for k in range(12))
        np.testing.assert_allclose(F[n], direct, atol=1e-13)
    # At theta = 0 it is the DC gain sum H_k.
    np.testing.assert_allclose(F[0].real, H.sum(axis=0), atol=1e-13)


def test_step_does_not_allocate_per_order():
    # The window is a view into the 2m buffer: stepping must keep the same buffer object.
    ctrl = IFIRController(np.ones(50), 1.0, TS)
    buf = ctrl._buf
    for _ in range(120):
        ctrl.step(1.0)
    assert ctrl._buf is buf
    np.testing.assert_allclose(ctrl.step(1.0), [50.0 + 121 * TS])


@pytest.mark.parametrize('args,field', [
    ((np.ones((3, 2, 3)), np.eye(2), TS), 'H'),
    ((np.zeros((0, 1, 1)), 1.0, TS), 'H'),
    ((np.ones(3), np.eye(2), TS), 'Gamma'),
    ((np.array([1.0, np.nan]), 1.0, TS), 'H'),
    ((np.ones(3), np.inf, TS), 'Gamma'),
    ((np.ones(3), 1.0, 0.0), 'ts'),
    ((np.ones(3), 1.0, -1.0), 'ts'),
], ids=['nonsquare', 'm0', 'gamma_shape', 'h_nan', 'gamma_inf', 'ts0', 'ts_neg'])
def test_validation(args, field):
    with pytest.raises(InputError) as exc:
        IFIRController(*args)
    assert exc.value.field == field


def test_step_validation():
    ctrl = IFIRController(np.ones((3, 2, 2)), np.eye(2), TS)
    with pytest.raises(InputError, match='e'):
        ctrl.step(1.0)
    with pytest.raises(InputError, match='e'):
        ctrl.step([1.0, np.nan])
    with pytest.raises(InputError, match='e'):
        ctrl.step([1.0, 2.0, 3.0])
