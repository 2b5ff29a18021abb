"""Reference models M_r of the VRFT design: construction, validation, ZOH discretisation, inverse.

A reference model is a continuous, stable, strictly proper SISO transfer function applied to every
channel (diagonal MIMO). VRFT needs it discretised at the controller rate by zero-order hold (a
Tustin model has a direct feedthrough that a strictly proper plant lacks) and it needs the virtual
reference r = M_r^{-1}(y), computed here offline with future samples.

Discrete polynomials ``(b, a)`` are returned with equal length, in descending powers of z, which is
the same as ascending powers of q^{-1}: ``scipy.signal.lfilter(b, a, r)`` simulates the model.
"""
import math
import warnings
from dataclasses import dataclass

import numpy as np

from ifir_ros.core.errors import InputError
from ifir_ros.core.validation import positive, signal_array

__all__ = ['ReferenceModel']

_KINDS = ('first_order', 'second_order', 'tf')
_UNIT_CIRCLE_TOL = 1e-9      # zeros closer than this to |z| = 1 cannot be inverted either way
_TRANSIENT_TOL = 1e-12       # relative size below which an inverse's start-up transient is ignored
# Bounds on the model. The reference models of a velocity loop are of order 1 or 2 (the paper's
# M_r); np.roots and the ZOH matrix exponential lose digits fast beyond a few tens of poles, so a
# tf is at most MAX_ORDER poles. Its poles lie within [MIN_POLE, MAX_POLE] rad/s: time constants
# from 1 us to 10^4 s, outside which the normalised polynomial over- or underflows (tau 1e-300).
MAX_ORDER = 10
MIN_POLE = 1e-4
MAX_POLE = 1e6
# At the controller period ts the fastest pole must lie within the Nyquist band (|p| ts <= pi:
# tau >= ts / pi) and the slowest must move the discrete pole off z = 1 by far more than rounding
# (|p| ts >= 1e-7: tau <= 1e7 ts), or M_r^-1 divides by a vanishing 1 - exp(-|p| ts).
MAX_POLE_TS = math.pi
MIN_POLE_TS = 1e-7
# 'fast_poles' approximates M_r^-1 by M_r^-1 / (tau_f s + 1)^n_rel, which is only meaningful when
# the fast pole lies well above M_r's band: tau_f at most the model's fastest time constant divided by
# FAST_POLE_FACTOR. At M_r's fastest corner frequency each factor then errs by at most
# |1 - 1 / (1 + j/3)| = 1/sqrt(10), 32 %; with a slower tau_f the filter, not M_r, sets the virtual
# reference's bandwidth (at tau_f = 1e9 s its start-up transient alone would be ~1e13 samples).
FAST_POLE_FACTOR = 3.0
_FIELD_OF_KIND = {'first_order': 'reference_model.tau', 'second_order': 'reference_model.wn',
                  'tf': 'reference_model.den'}


@dataclass(frozen=True)
class ReferenceModel:
    """Continuous SISO reference model num(s)/den(s), applied to each of ``nc`` channels.

    Attributes
    ----------
    num, den : tuple of float
        Coefficients, highest power of s first. Strictly proper, poles in the open left half plane.
    nc : int
        Number of channels (the same model on each: diagonal MIMO).
    kind : str
        'first_order', 'second_order' or 'tf' (how it was specified; used by ``to_params``).
    tau, wn, zeta : float or None
        The parameters of the first- and second-order kinds [s], [rad/s], [-].

    Raises
    ------
    InputError
        Non-finite coefficients, improper or biproper model, pole with real part >= 0, bad nc.
    """

    num: tuple
    den: tuple
    nc: int = 1
    kind: str = 'tf'
    tau: float = None
    wn: float = None
    zeta: float = None

    def __post_init__(self):
        num = _clean_poly(self.num, 'reference_model.num')
        den = _clean_poly(self.den, 'reference_model.den')
        if len(num) >= len(den):
            raise InputError('reference_model.num', 'model must be strictly proper '
                             f'(deg num {len(num) - 1} >= deg den {len(den) - 1})')
        if isinstance(self.nc, bool) or int(self.nc) != self.nc or self.nc < 1:
            raise InputError('nc', f'must be a positive integer, got {self.nc!r}')
        if self.kind not in _KINDS:
            raise InputError('reference_model.kind', f'must be one of {_KINDS}, got {self.kind!r}')
        if len(den) - 1 > MAX_ORDER:
            raise InputError('reference_model.den', f'{len(den) - 1} poles: at most {MAX_ORDER}')
        poles = np.roots(den)
        if np.any(poles.real >= 0):
            raise InputError('reference_model.den', f'unstable model: poles {poles}')
        size = np.abs(poles)
        if size.min() < MIN_POLE or size.max() > MAX_POLE:
            raise InputError(_FIELD_OF_KIND.get(self.kind, 'reference_model.den'),
                             f'pole magnitudes {size.min():.3g}..{size.max():.3g} rad/s outside '
                             f'[{MIN_POLE:g}, {MAX_POLE:g}] rad/s')
        dc = num[-1] / den[-1]
        if not math.isclose(dc, 1.0, rel_tol=1e-9, abs_tol=1e-12):
            warnings.warn(f'reference model DC gain is {dc:.6g}, not 1: the closed loop will not '
                          'track constant references', stacklevel=3)
        object.__setattr__(self, 'num', tuple(num / den[0]))
        object.__setattr__(self, 'den', tuple(den / den[0]))
        object.__setattr__(self, 'nc', int(self.nc))

    # ------------------------------------------------------------------ constructors
    @classmethod
    def first_order(cls, tau, nc=1):
        """1 / (tau s + 1), tau [s] > 0."""
        tau = positive('reference_model.tau', tau)
        if not 1.0 / MAX_POLE <= tau <= 1.0 / MIN_POLE:
            raise InputError('reference_model.tau', f'{tau:g} s outside [{1 / MAX_POLE:g}, {1 / MIN_POLE:g}] s')
        return cls((1.0,), (tau, 1.0), nc, 'first_order', tau=tau)

    @classmethod
    def second_order(cls, wn, zeta, nc=1):
        """wn^2 / (s^2 + 2 zeta wn s + wn^2), wn [rad/s] > 0, zeta > 0."""
        wn = positive('reference_model.wn', wn)
        if not MIN_POLE <= wn <= MAX_POLE:
            raise InputError('reference_model.wn', f'{wn:g} rad/s outside [{MIN_POLE:g}, {MAX_POLE:g}] rad/s')
        zeta = positive('reference_model.zeta', zeta)
        if zeta > 1.0 / MIN_POLE:
            raise InputError('reference_model.zeta', f'{zeta:g} above {1 / MIN_POLE:g}')
        return cls((wn ** 2,), (1.0, 2.0 * zeta * wn, wn ** 2), nc, 'second_order',
                   wn=wn, zeta=zeta)

    @classmethod
    def from_tf(cls, num, den, nc=1):
        """Any stable strictly proper num(s)/den(s), highest power first."""
        return cls(tuple(np.atleast_1d(num)), tuple(np.atleast_1d(den)), nc, 'tf')

    @classmethod
    def from_params(cls, params, nc=1):
        """Build from docs/interfaces.md's ``reference_model`` block.

        E.g. ``{'kind': 'first_order', 'tau': 0.05}``; errors name ``reference_model.<key>``.
        """
        if not isinstance(params, dict):
            raise InputError('reference_model', f'must be a mapping, got {type(params).__name__}')
        kind = params.get('kind')
        if kind == 'first_order':
            return cls.first_order(_required(params, 'tau'), nc)
        if kind == 'second_order':
            return cls.second_order(_required(params, 'wn'), _required(params, 'zeta'), nc)
        if kind == 'tf':
            return cls.from_tf(_required(params, 'num'), _required(params, 'den'), nc)
        raise InputError('reference_model.kind', f'must be one of {_KINDS}, got {kind!r}')

    def to_params(self):
        """The ``reference_model`` block that ``from_params`` reads back (plain Python types)."""
        if self.kind == 'first_order':
            return {'kind': 'first_order', 'tau': float(self.tau)}
        if self.kind == 'second_order':
            return {'kind': 'second_order', 'wn': float(self.wn), 'zeta': float(self.zeta)}
        return {'kind': 'tf', 'num': [float(c) for c in self.num],
                'den': [float(c) for c in self.den]}

    # ------------------------------------------------------------------ discrete model
    @property
    def continuous_relative_degree(self):
        """deg den - deg num of the continuous model."""
        return len(self.den) - len(self.num)

    def discretize(self, ts):
        """ZOH discretisation at period ts [s].

        Returns
        -------
        b, a : (n+1,) ndarray
            Descending powers of z (= ascending powers of q^-1), a[0] = 1. Leading numerical-noise
            coefficients of b are set to exactly 0 so that the discrete delay is exact.
        """
        from scipy import signal   # here, not at the top: importing it costs the nodes ~2 s of start-up
        ts = positive('ts', ts)
        self._check_poles_at(ts)
        numd, dend, _ = signal.cont2discrete((self.num, self.den), ts, method='zoh')
        b = np.atleast_1d(np.squeeze(numd)).astype(float)
        a = np.atleast_1d(np.squeeze(dend)).astype(float)
        b, a = b / a[0], a / a[0]
        b = np.concatenate([np.zeros(len(a) - len(b)), b])
        scale = np.max(np.abs(b))
        lead = 0
        while lead < len(b) and abs(b[lead]) <= 1e-12 * scale:
            lead += 1
        b[:lead] = 0.0
        return b, a

    def _check_poles_at(self, ts):
        size = np.abs(np.roots(self.den)) * ts
        if size.max() > MAX_POLE_TS or size.min() < MIN_POLE_TS:
            raise InputError(_FIELD_OF_KIND[self.kind],
                             f'at ts = {ts:g} s the poles give |p| ts = {size.min():.3g}..{size.max():.3g}, '
                             f'outside [{MIN_POLE_TS:g}, {MAX_POLE_TS:.4g}] (tau from ts/pi to 1e7 ts)')

    @property
    def fastest_pole(self):
        """The largest modulus of M_r's poles [rad/s]."""
        return float(np.max(np.abs(np.roots(self.den))))

    @property
    def slowest_time_constant(self):
        """1 over the smallest |Re| of M_r's poles [s]: the decay a step settles on."""
        return 1.0 / float(np.min(np.abs(np.roots(self.den).real)))

    def check_fast_pole(self, tau_f, field='fast_pole'):
        """Refuse a fast-pole time constant ``tau_f`` [s] not FAST_POLE_FACTOR times faster than
        the model's fastest pole (the approximation of 'fast_poles' is meaningless otherwise), or
        faster than MAX_POLE rad/s.

        Raises
        ------
        InputError
            ``field`` when tau_f is not finite and > 0 or too slow for this model.
        """
        tau_f = positive(field, tau_f)
        if tau_f < 1.0 / MAX_POLE:
            # the factor (tau_f s + 1)^n's coefficients over- or underflow as a model's would
            raise InputError(field, f'{tau_f:g} s is below {1 / MAX_POLE:g} s (a pole above '
                                    f'{MAX_POLE:g} rad/s)')
        tau_fastest = 1.0 / self.fastest_pole
        if tau_f > tau_fastest / FAST_POLE_FACTOR:
            raise InputError(field, f'{tau_f:g} s is not {FAST_POLE_FACTOR:g} times faster than the '
                                    f"reference model's fastest time constant {tau_fastest:.4g} s "
                                    f'(at most {tau_fastest / FAST_POLE_FACTOR:.4g} s, or '
                                    "vrft.inverse 'exact')")
        return tau_f

    def relative_degree(self, ts):
        """Discrete delay d: leading zero coefficients of b (1 for ZOH of a proper model)."""
        b, _ = self.discretize(ts)
        return int(np.argmax(b != 0))

    def simulate(self, r, ts):
        """y* = M_r(r) from zero initial state.

        Parameters
        ----------
        r : (N,) or (N, nc) array_like
            Reference, time along axis 0.
        ts : float
            Sample period [s].

        Returns
        -------
        y : ndarray, same shape as r
        """
        from scipy import signal   # here, not at the top: importing it costs the nodes ~2 s of start-up
        r = signal_array(r, 'r', self.nc)
        b, a = self.discretize(ts)
        return signal.lfilter(b, a, r, axis=0)

    # ------------------------------------------------------------------ inverse
    def inverse(self, y, ts, method='exact', fast_pole=None, initial_rest=True):
        """Virtual reference r = M_r^{-1}(y), offline.

        Parameters
        ----------
        y : (N,) or (N, nc) array_like
            Output record, time along axis 0.
        ts : float
            Sample period [s].
        method : {'exact', 'fast_poles'}
            'exact': A(q)/B(q) of the ZOH model using d future samples (d = discrete relative
            degree). Zeros of B inside the unit circle are inverted causally, zeros outside
            anti-causally (backwards in time), so the inverse is stable for non-minimum-phase
            models too. 'fast_poles': the paper's causal approximation
            M_r^{-1} / (tau_f s + 1)^n_rel, each factor ZOH-discretised (needs the discrete
            zeros inside the unit circle).
        fast_pole : float, optional
            tau_f [s] of 'fast_poles' (default ts); at most the model's fastest time constant
            divided by FAST_POLE_FACTOR (`check_fast_pole`).
        initial_rest : bool
            True (default): the record starts from rest (y and r zero before sample 0), so the
            causal part is exact from the first sample, consistent with an integrator summed from
            the segment start. False: the first samples, which depend on the unknown past, are
            invalid.

        Returns
        -------
        r : ndarray, same shape as y
            Virtual reference; 0 after the last valid sample (it needs data beyond the record);
            leading invalid samples hold the estimate made assuming rest before the record.
        valid : (N,) bool ndarray
            Samples where r is the exact inverse (up to a transient below 1e-12 relative) or, for
            'fast_poles', the approximation after the fast poles' start-up transient.

        Raises
        ------
        InputError
            Unknown method, bad or too slow fast_pole, zero of B on the unit circle, 'fast_poles'
            with a zero of B on or outside it.
        """
        y = signal_array(y, 'y', self.nc)
        if method == 'exact':
            r, valid = self._exact_inverse(np.asarray(y, float), ts, initial_rest)
        elif method == 'fast_poles':
            tau_f = self.check_fast_pole(ts if fast_pole is None else fast_pole)
            r, valid = self._fast_pole_inverse(np.asarray(y, float), ts, tau_f, initial_rest)
        else:
            raise InputError('method', f"must be 'exact' or 'fast_poles', got {method!r}")
        # No value after the last valid sample (future data missing); leading invalid samples
        # keep the estimate made under the rest assumption.
        last = np.flatnonzero(valid)[-1] + 1 if valid.any() else 0
        r[last:] = 0.0
        return r, valid

    def _exact_inverse(self, y, ts, initial_rest):
        from scipy import signal   # here, not at the top: importing it costs the nodes ~2 s of start-up
        b, a = self.discretize(ts)
        d = int(np.argmax(b != 0))
        bb = np.trim_zeros(b[d:], 'b')
        n_samples = y.shape[0]
        if n_samples <= d:                                # nothing can be produced
            return np.zeros_like(y), np.zeros(n_samples, bool)
        # w[t] = A(q^-1) y [t+d] = B'(q^-1) r[t]; y before sample 0 is zero (rest).
        w = np.zeros_like(y)
        w[:n_samples - d] = signal.lfilter(a, [1.0], y, axis=0)[d:]
        zeros = np.roots(bb) if len(bb) > 1 else np.zeros(0)
        if np.any(np.abs(np.abs(zeros) - 1.0) < _UNIT_CIRCLE_TOL):
            raise InputError('reference_model', f'discrete zero on the unit circle ({zeros}): '
                             'M_r cannot be inverted at this ts')
        inside, outside = zeros[np.abs(zeros) < 1], zeros[np.abs(zeros) > 1]
        valid = np.zeros(n_samples, bool)
        valid[:n_samples - d] = True
        # Causal part: 1 / prod(1 - z_i q^-1) over the stable zeros.
        x = signal.lfilter([1.0], np.real(np.poly(inside)), w[:n_samples - d], axis=0)
        if not initial_rest:
            valid[:len(a) - 1 + _transient_length(inside)] = False
        if len(outside):
            x, n_lost = _anticausal_inverse(x, outside)
            valid[n_samples - d - n_lost - _transient_length(1.0 / outside):] = False
        r = np.zeros_like(y)
        r[:n_samples - d] = x / bb[0]
        return r, valid

    def _fast_pole_inverse(self, y, ts, tau_f, initial_rest):
        # Both factors are ZOH-discretised separately, M_d^{-1} F_d: a ZOH of the biproper product
        # M_r^{-1} F would amplify the hold's half-sample error by tau/tau_f (a 50 % error on the
        # derivative action at tau_f = ts), whereas M_d^{-1} F_d inverts exactly the model that
        # ``simulate`` uses, up to the low-pass F_d.
        from scipy import signal   # here, not at the top: importing it costs the nodes ~2 s of start-up
        b, a = self.discretize(ts)
        d = int(np.argmax(b != 0))
        bb = np.trim_zeros(b[d:], 'b')
        zeros = np.roots(bb) if len(bb) > 1 else np.zeros(0)
        if np.any(np.abs(zeros) >= 1.0 - _UNIT_CIRCLE_TOL):
            raise InputError('method', f"'fast_poles' needs the discrete zeros {zeros} inside the "
                             "unit circle (they are poles of the causal inverse); use 'exact'")
        n_rel = self.continuous_relative_degree
        fast = np.poly(np.full(n_rel, -1.0 / tau_f)) * tau_f ** n_rel     # (tau_f s + 1)^n_rel
        fb, fa, _ = signal.cont2discrete(([1.0], fast), ts, method='zoh')
        fb = np.atleast_1d(np.squeeze(fb))
        fb = np.where(np.abs(fb) <= 1e-12 * np.max(np.abs(fb)), 0.0, fb)
        d_f = int(np.argmax(fb != 0))
        if d_f < d:
            raise InputError('fast_pole', f'fast-pole filter delay {d_f} < model delay {d}')
        # np.convolve, not np.polymul: q^-1 coefficients, leading zeros are a delay
        num = np.convolve(a, np.concatenate([np.zeros(d_f - d), np.trim_zeros(fb[d_f:], 'b')]))
        r = signal.lfilter(num, np.convolve(bb, np.squeeze(fa)), y, axis=0)
        valid = np.ones(y.shape[0], bool)
        # The fast poles' start-up transient: samples before it has settled are not used.
        n_bad = _transient_length(np.full(n_rel, math.exp(-ts / tau_f)))
        if not initial_rest:
            n_bad = max(n_bad, len(a) - 1 + _transient_length(zeros))
        valid[:n_bad] = False
        return r, valid


def _anticausal_inverse(v, zeros):
    """x = v / prod(1 - z_i q^-1) for |z_i| > 1, run backwards in time so that it is stable.

    prod(1 - z_i q^-1) = c q^-k prod(1 - q / z_i) with c = prod(-z_i), k = len(zeros), so
    x[t] = g[t + k] / c with g = v / prod(1 - q / z_i), a stable filter in reversed time. Terminal
    values are taken as zero; the last k samples of x are lost (returned as 0).
    """
    from scipy import signal   # here, not at the top: importing it costs the nodes ~2 s of start-up
    k = len(zeros)
    rev = np.real(np.poly(zeros))[::-1]                # prod(q - z_i), ascending powers of q
    rev = rev / rev[0]                                 # = prod(1 - q / z_i)
    c = np.real(np.prod(-zeros))
    g = signal.lfilter([1.0], rev, v[::-1], axis=0)[::-1]
    x = np.zeros_like(v)
    x[:len(v) - k] = g[k:] / c
    return x, k


def _transient_length(poles):
    """Samples until a start-up transient of these (|p| < 1) poles is below _TRANSIENT_TOL.

    A repeated pole's mode is bounded by C(k + n - 1, n - 1) rho^k, whose logarithm is concave in k:
    it rises to one peak and then falls, so its first k below the tolerance is found by bisection on
    the falling side, in O(log k) steps however close rho is to 1.
    """
    poles = np.atleast_1d(poles)
    if len(poles) == 0:
        return 0
    rho = float(np.max(np.abs(poles)))
    n_mult = len(poles)
    if rho == 0.0:
        return n_mult
    # A bound equal to the tolerance up to rounding (rho = 0.1 at k = 12) counts as above it: the
    # longer transient is the safe side.
    log_rho, log_tol = math.log(rho), math.log(_TRANSIENT_TOL) - 1e-9

    def above(k):
        # log C(k + n - 1, n - 1) as a sum of n - 1 logarithms: exact to rounding at any k, where
        # lgamma of a 1e13 argument would lose 0.03 of it
        return sum(math.log((k + i) / i) for i in range(1, n_mult)) + k * log_rho > log_tol

    # The terms grow while (k + n) / (k + 1) rho, the ratio of successive ones, is >= 1, so up to
    # this lo they are >= the first term, 1: above the tolerance.
    lo = max(0, math.floor((n_mult * rho - 1.0) / (1.0 - rho)))
    hi = lo + 1
    while above(hi):
        hi = 2 * hi
    while hi - lo > 1:            # above(lo), not above(hi)
        mid = (lo + hi) // 2
        lo, hi = (mid, hi) if above(mid) else (lo, mid)
    return hi + n_mult


def _clean_poly(coefs, field):
    try:
        c = np.atleast_1d(np.asarray(coefs, dtype=float))
    except (TypeError, ValueError) as exc:
        raise InputError(field, f'must be a list of numbers ({exc})') from None
    if c.ndim != 1 or c.size == 0:
        raise InputError(field, 'must be a non-empty list of numbers')
    if not np.all(np.isfinite(c)):
        raise InputError(field, 'contains non-finite values')
    c = np.trim_zeros(c, 'f')
    if c.size == 0:
        raise InputError(field, 'is identically zero')
    return c



def _required(params, key):
    if key not in params:
        raise InputError(f'reference_model.{key}', 'missing')
    return params[key]
