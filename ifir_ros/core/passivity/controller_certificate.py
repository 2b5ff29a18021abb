"""Independent passivity check of a controller file (what the controller node runs on every load).

iFIR: ``passivity.certify`` on H and Gamma. PID with symmetric PSD Kd: the Hermitian part of the
derivative, Kd (1 - cos theta)/ts for the plain one and Kd (2 tf + ts)(1 - cos theta)/
|tf + ts - tf e^{-j theta}|^2 for the filtered one, is PSD, so F(theta) >= 2 Kp exactly and the bound
is 2 lambda_min(Kp) (no grid, no floating-point allowance beyond eigvalsh's). A plain PID whose Kd is
not PSD is an iFIR of order 2 (H_0 = Kp + Kd/ts, H_1 = -Kd/ts, Gamma = Ki) and gets the general
certificate.
"""
from dataclasses import dataclass

import numpy as np

from ifir_ros.core.passivity.certificate import certify


@dataclass(frozen=True)
class PidCertificate:
    """Closed-form certificate of a PID with PSD derivative gain (see the module docstring)."""

    certified: bool
    min_eig_F: float
    bound: float
    gamma_min_eig: float

    def to_dict(self):
        return {'certified': bool(self.certified), 'min_eig_F': float(self.min_eig_F),
                'bound': float(self.bound), 'grid': 0}


def _sym_min_eig(a):
    a = np.atleast_2d(np.asarray(a, dtype=float))
    if not np.allclose(a, a.T, rtol=1e-12, atol=1e-12 * max(1.0, np.abs(a).max())):
        return -np.inf
    return float(np.linalg.eigvalsh(0.5 * (a + a.T))[0])


def certify_controller(spec, grid=2 ** 16):
    """Certificate of a ``ControllerSpec`` computed from its coefficients alone (never from its file)."""
    if spec.kind == 'ifir':
        return certify(spec.H, spec.Gamma, grid=grid)
    kp, ki, kd = (np.atleast_2d(np.asarray(g, dtype=float)) for g in (spec.kp, spec.ki, spec.kd))
    kd_min = _sym_min_eig(kd)
    if kd_min < 0 and not spec.derivative_filter_tau:
        return certify(np.stack([kp + kd / spec.ts, -kd / spec.ts]), ki, grid=grid)
    bound = 2.0 * _sym_min_eig(kp) if kd_min >= 0 else -np.inf
    ki_min = _sym_min_eig(ki)
    return PidCertificate(certified=bool(bound >= 0 and ki_min >= 0), min_eig_F=bound, bound=bound,
                          gamma_min_eig=ki_min)
