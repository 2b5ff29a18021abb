"""Property test: the commanded torque never exceeds the limits, whatever the inputs.

hypothesis draws the space, the controller coefficients (any sign and size, up to overflow), the
references (far beyond the velocity limits) and the measured states; every tick's torque must be
finite and inside +-tau_max, joint by joint.
"""
from collections import namedtuple

import numpy as np
from hypothesis import given, settings, strategies as st

from ifir_ros.core.controllers.spec import ControllerSpec
from ifir_ros.core.errors import InputError
from ifir_ros.core.robot.kinematics import TAU_MAX
from ifir_ros.runtime.controller import VelocityControllerRuntime
from ifir_ros.runtime.controller_config import ControllerConfig

_Cert = namedtuple('_Cert', 'certified min_eig_F bound')
# Non-passive on purpose (allow_non_passive): the limit must hold for any law, not just passive ones.
_NOT_CERTIFIED = lambda H, Gamma: _Cert(False, -1.0, -1.0)  # noqa: E731

big = st.floats(min_value=-1e200, max_value=1e200, allow_nan=False, allow_infinity=False)
moderate = st.floats(min_value=-1e4, max_value=1e4, allow_nan=False, allow_infinity=False)
coef = st.one_of(moderate, big)


@st.composite
def scenario(draw):
    space = draw(st.sampled_from(['joint', 'cartesian']))
    joints = draw(st.lists(st.sampled_from([f'fr3_joint{i}' for i in range(1, 8)]), min_size=1,
                           max_size=3, unique=True))
    nc = len(joints) if space == 'joint' else 3
    m = draw(st.integers(1, 4))
    H = np.array(draw(st.lists(coef, min_size=m * nc * nc, max_size=m * nc * nc))).reshape(m, nc, nc)
    gamma = np.array(draw(st.lists(coef, min_size=nc * nc, max_size=nc * nc))).reshape(nc, nc)
    ticks = draw(st.integers(1, 12))
    vec = lambda n, lim: st.lists(st.floats(-lim, lim, allow_nan=False), min_size=n, max_size=n)  # noqa: E731
    states = draw(st.lists(st.tuples(vec(7, 4.0), vec(7, 50.0)), min_size=ticks, max_size=ticks))
    refs = draw(st.lists(vec(nc, 100.0), min_size=ticks, max_size=ticks))
    return space, tuple(joints), H, gamma, states, refs


@settings(max_examples=60, deadline=None)
@given(scenario())
def test_torque_within_limits_for_any_reference_state_and_coefficients(case):
    space, joints, H, gamma, states, refs = case
    cfg = ControllerConfig(space=space, joints=joints, allow_non_passive=True, energy_bound=1e300)
    rt = VelocityControllerRuntime(cfg, certify=_NOT_CERTIFIED)
    rt.load(ControllerSpec(kind='ifir', ts=cfg.ts, nc=H.shape[1], order=H.shape[0], H=H, Gamma=gamma,
                           passivity={'certified': False}))
    for k, ((q, dq), r) in enumerate(zip(states, refs)):
        t = k * cfg.ts
        rt.on_state(t, q, dq)
        try:
            if space == 'joint':
                rt.on_joint_reference(t, None, r)
            else:
                rt.on_twist_reference(t, r[:3])
        except InputError:
            pass   # beyond the reference limit: refused, the last valid reference holds
        tau = rt.tick(t)
        assert tau.shape == (7,) and np.all(np.isfinite(tau))
        assert np.all(np.abs(tau) <= TAU_MAX), (tau, TAU_MAX)
        np.testing.assert_array_equal(tau, rt.last_tau)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(-1e3, 1e3, allow_nan=False), min_size=7, max_size=7),
       st.lists(st.floats(-1e3, 1e3, allow_nan=False), min_size=7, max_size=7))
def test_safe_torque_after_a_state_gap_is_within_limits_and_damping(q, dq):
    """Without fresh state the torque is the damping -D dq, clipped: it never adds energy."""
    cfg = ControllerConfig()
    rt = VelocityControllerRuntime(cfg)
    rt.on_state(0.0, q, dq)
    tau = rt.tick(1.0)  # state 1 s old: timed out
    expected = np.clip(-cfg.safe_damping * np.asarray(dq), -TAU_MAX, TAU_MAX)
    np.testing.assert_array_equal(tau, expected)
    assert float(tau @ np.asarray(dq)) <= 0.0 and rt.state_timed_out
