"""Independent passivity check of a controller file (what the controller node runs on every load).

iFIR: ``passivity.certify`` on H and Gamma. PID: without a derivative filter the discrete PID *is* an
iFIR of order 2 (H_0 = Kp + Kd/ts, H_1 = -Kd/ts, Gamma = Ki), so the same certificate applies. With the
filter tf > 0 the derivative Kd (1 - z^-1)/(tf + ts - tf z^-1) has Hermitian part
Kd (2 tf + ts)(1 - cos theta)/|tf + ts - tf e^{-j theta}|^2, PSD when Kd is symmetric PSD, so
F(theta) >= 2 Kp and the bound is 2 lambda_min(Kp).
"""
from dataclasses import dataclass

import numpy as np

from .passivity import certify


@dataclass(frozen=True)
class FilteredPidCertificate:
    """Certificate of a PID with a filtered derivative (closed-form bound, see module docstring)."""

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


def verify_controller(spec, grid=2 ** 16):
    """Certificate of a ``ControllerSpec`` computed from its coefficients alone (never from its file)."""
    if spec.kind == 'ifir':
        return certify(spec.H, spec.Gamma, grid=grid)
    kp, ki, kd = (np.atleast_2d(np.asarray(g, dtype=float)) for g in (spec.kp, spec.ki, spec.kd))
    tf = float(spec.derivative_filter_tau or 0.0)
    if tf == 0.0:
        H = np.stack([kp + kd / spec.ts, -kd / spec.ts])
        return certify(H, ki, grid=grid)
    bound = 2.0 * _sym_min_eig(kp)
    kd_min, ki_min = _sym_min_eig(kd), _sym_min_eig(ki)
    return FilteredPidCertificate(certified=bool(bound >= 0 and kd_min >= 0 and ki_min >= 0),
                                  min_eig_F=bound, bound=bound if kd_min >= 0 else -np.inf,
                                  gamma_min_eig=ki_min)
