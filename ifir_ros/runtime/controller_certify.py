"""Passivity certification of a controller before the runtime runs it, from its coefficients alone.

The controller node certifies every controller it loads, inline (`VelocityControllerRuntime.load`,
``swap``) or in the loader's worker (``runtime/loader.py``), with the package's one passivity check,
``core/passivity/controller_certificate.certify_controller``. A file's own verdict is never trusted,
only its grid resolution.
"""
from ifir_ros.core.passivity.controller_certificate import certify_controller

__all__ = ['certify_for_loading']

# The certificate's grid: the file's recorded resolution or MIN_GRID, whichever is finer, and at
# most MAX_GRID (close to a second of work, off the control path).
MIN_GRID = 2 ** 16
MAX_GRID = 2 ** 21


def certify_for_loading(spec, certify=None):
    """Whether a controller spec is passive, re-checked from its coefficients.

    Parameters
    ----------
    spec : ControllerSpec
    certify : callable, optional
        ``(H, Gamma) -> Certificate`` used for an iFIR instead of the package's check (tests).

    Returns
    -------
    (certified, reason) : (bool, str)
        ``reason`` names the failing bound ('' when the certificate holds).
    """
    if certify is not None and spec.kind == 'ifir':
        cert = certify(spec.H, spec.Gamma)
    else:
        grid = int((spec.passivity or {}).get('grid') or 0)
        cert = certify_controller(spec, grid=min(max(grid, MIN_GRID), MAX_GRID))
    if not cert.certified:
        return False, (f'passivity certificate fails: min eig F = {cert.min_eig_F:.3g}, '
                       f'bound on [0, pi] = {cert.bound:.3g}')
    return True, ''
