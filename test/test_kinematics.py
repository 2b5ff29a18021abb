"""FR3 kinematics: documented check pose, DH convention, Jacobian vs finite differences."""

import numpy as np
import pytest

from ifir_ros.core.robot import kinematics as kin
from ifir_ros.core.errors import InputError

Q_CHECK = np.array([0, -np.pi / 4, 0, -3 * np.pi / 4, 0, np.pi / 2, np.pi / 4])


def test_check_pose_from_fr3_md():
    np.testing.assert_allclose(kin.flange_position(Q_CHECK), [0.3069, 0.0, 0.5903], atol=1e-4)
    T = kin.forward_kinematics(Q_CHECK)
    np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)
    # At this "ready" pose the flange points down.
    np.testing.assert_allclose(T[:3, 2], [0, 0, -1], atol=1e-9)


def test_zero_pose_stacks_offsets_vertically():
    # q = 0: a straight column, z = 0.333 + 0.316 + 0.384 - 0.107 (flange points down after
    # joint 7's alpha), x = 0.0825 - 0.0825 + 0.088.
    np.testing.assert_allclose(kin.flange_position(np.zeros(7)), [0.088, 0.0, 1.033 - 0.107],
                               atol=1e-12)


def _skew_vee(S):
    return np.array([S[2, 1] - S[1, 2], S[0, 2] - S[2, 0], S[1, 0] - S[0, 1]]) / 2


@pytest.mark.parametrize('seed', range(4))
def test_jacobian_vs_finite_differences(seed):
    rng = np.random.default_rng(seed)
    q = rng.uniform(kin.Q_MIN, kin.Q_MAX)
    J = kin.jacobian(q)
    h = 1e-6
    for i in range(7):
        dq = np.zeros(7)
        dq[i] = h
        Tp, Tm = kin.forward_kinematics(q + dq), kin.forward_kinematics(q - dq)
        np.testing.assert_allclose(J[:3, i], (Tp[:3, 3] - Tm[:3, 3]) / (2 * h), atol=1e-8)
        R = kin.forward_kinematics(q)[:3, :3]
        omega = _skew_vee((Tp[:3, :3] - Tm[:3, :3]) / (2 * h) @ R.T)
        np.testing.assert_allclose(J[3:, i], omega, atol=1e-8)


def test_joint_frames_and_constants():
    F = kin.joint_frames(kin.HOME)
    assert F.shape == (8, 4, 4)
    np.testing.assert_allclose(F[0, :3, 3], [0, 0, 0.333])
    assert kin.JOINT_NAMES == tuple(f'fr3_joint{i}' for i in range(1, 8))
    assert np.all(kin.Q_MIN < kin.Q_MAX) and np.all((kin.HOME >= kin.Q_MIN) & (kin.HOME <= kin.Q_MAX))
    assert kin.TAU_MAX[0] == 87.0 and kin.DQ_MAX[4] == 5.26


def test_bad_q():
    with pytest.raises(InputError, match='q'):
        kin.jacobian(np.zeros(6))
    with pytest.raises(InputError, match='q'):
        kin.flange_position(np.full(7, np.nan))
