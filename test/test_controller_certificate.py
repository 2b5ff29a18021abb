"""The controller-file passivity check against closed forms."""
import numpy as np
import pytest

from ifir_ros.core.controllers.spec import ControllerSpec
from ifir_ros.core.passivity.controller_certificate import certify_controller


def pid(kp, ki, kd, tf=0.0, ts=0.005):
    return ControllerSpec(kind='pid', ts=ts, nc=1, kp=[[kp]], ki=[[ki]], kd=[[kd]], derivative_filter_tau=tf)


@pytest.mark.parametrize('tf', [0.0, 0.01])
def test_pid_with_psd_gains_is_bounded_by_twice_kp(tf):
    cert = certify_controller(pid(1.5, 4.0, 0.02, tf))
    assert cert.certified and cert.bound == pytest.approx(3.0) and cert.min_eig_F == pytest.approx(3.0)


def test_negative_kp_or_ki_is_refused():
    assert not certify_controller(pid(-0.1, 4.0, 0.0)).certified
    assert not certify_controller(pid(1.0, -1.0, 0.0)).certified


def test_plain_pid_with_negative_kd_gets_the_general_certificate():
    """F(theta) = 2 kp + 2 kd (1 - cos theta)/ts: kp = 1, kd = -1e-3, ts = 5e-3 -> min 2 - 0.8 = 1.2."""
    cert = certify_controller(pid(1.0, 1.0, -1e-3))
    assert cert.certified
    assert cert.bound <= 1.2 + 1e-12 and cert.bound == pytest.approx(1.2, abs=1e-3)
    assert not certify_controller(pid(0.1, 1.0, -1e-3)).certified       # 0.2 - 0.8 < 0 at theta = pi
    assert not certify_controller(pid(1.0, 1.0, -1e-3, tf=0.01)).certified  # no closed form: refused


def test_ifir_files_use_the_certificate():
    h = np.array([1.0, -0.5])[:, None, None]
    spec = ControllerSpec(kind='ifir', ts=0.005, nc=1, order=2, H=h, Gamma=[[1.0]])
    cert = certify_controller(spec)
    assert cert.certified and cert.min_eig_F == pytest.approx(1.0, abs=1e-6)  # 2 (1 - 0.5)
