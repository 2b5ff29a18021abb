"""Closed-loop NRMSE predicted from the probe data alone, before a controller runs on the plant.

The plant model is a first-order ARX model y(t) = A y(t-1) + B x(t-1) (matrix coefficients, one
least-squares fit over every segment: the rigid body with its damping), driven through a
correction FIR x = D * u that the probe's own lines determine: where the record is periodic in
steady state, the frequency response at each excited line (sinusoids fitted by least squares over
each segment, ``line_response``) divided by the ARX model's gives D there, and D is interpolated
between the lines and held beyond them ("a non-parametric estimate at the excited lines plus a
low-order model elsewhere"). That puts the plate's modes, the torque path's delay and the filters
into the model, which a higher-order equation-error ARX fit does not: fitted to the PD-probed
records, orders 3 to 8 put fast poles and zeros into the model that make the loop diverge with
controllers that are stable on the simulated FR3.

A record with one period of steady data per segment but fewer than two (the Cartesian probe: 1.3
per direction) gives lines too rough to interpolate, but enough to fix a rigid impedance
(M s + D) e^{sT} across all of them (``fit_impedance``): the mass where the loop crosses over, the
damping and the torque path's delay, which the ARX fit at 1 kHz does not find (it put 22 kg on the
heavy direction where the lines show 9-13 kg from 10 to 100 rad/s). The ARX fit's Coulomb term is
taken out of the lines first and kept in the model (``impedance_plant``). Records without lines
keep the ARX model with its Coulomb term.

Each trained controller then runs against the model at the probe's 1 kHz with the runtime's law
(``core/controllers/law.py``): the iFIR at its own period on the mean of the samples since its
last tick, its command held; the PID every tick (its gains are rate-free). The NRMSE is taken
against y* = M_r(r) as the evaluation does.

These are models of the channels u -> y alone. A Cartesian record that carries its joint record is
predicted on the arm itself (``core/prediction/arm_model.py``), whose joints stick and break away.

Either model is identified on the band the record excites (``core/signals/excited_band.py``) and only
extrapolated beyond it: ``prediction_band`` says whether the loop's band lies outside it.
"""
from dataclasses import dataclass, replace

import numpy as np
from scipy.linalg import expm

from ifir_ros.core.controllers.law import VelocityLaw
from ifir_ros.core.controllers.spec import make_controller
from ifir_ros.core.errors import InputError
from ifir_ros.core.signals.excited_band import record_band
from ifir_ros.core.vrft.gram import segment_starts
from ifir_ros.core.signals.metrics import nrmse, torque_figures

# Order of the ARX plant model: one lag, the rigid body with its damping. The lines add the rest.
ARX_ORDER = 1
# A simulated output beyond this multiple of the reference's peak counts as an unstable loop.
DIVERGENCE_FACTOR = 1e3
# Coulomb friction's smoothing speed in the prediction model, as a fraction of the probe record's rms
# output. Without the term the model misses what friction does at the Cartesian trapezoid's start
# and reversals: it predicted 0.086 for both controllers where the simulation gave 0.110 / 0.105
# (cartesian_siso_mr1), with it 0.11 / 0.11.
FRICTION_SPEED = 0.2
# The line correction needs this many excitation periods of steady data in every segment: with
# fewer (the Cartesian probe holds 1.3 per direction between its settle and taper), the transients
# of the segment's start leak into the fitted lines, and interpolated they put that error into the
# loop (5 of the 16 Cartesian values within 30 %); the impedance fitted across them averages it.
MIN_PERIODS = 2.0
# The impedance model takes lines from one period of steady data per segment on: a sinusoid fit
# needs the fundamental's whole period to tell the lines apart from the offset and the drift.
IMPEDANCE_MIN_PERIODS = 1.0
# Delays the impedance's e^{sT} is fitted over [s]: the torque path's delay and filters, 0 to 12 ms.
IMPEDANCE_DELAYS = np.arange(0.0, 0.0125, 0.0005)
# Samples skipped after a segment's settle and fade-in before its lines are fitted: the PD loop's
# transient [s].
TRANSIENT_S = 0.5
# Correction FIR: designed on an FFT grid of FIR_FFT points, its first FIR_FFT // 4 taps kept with a
# cosine taper over the last quarter of those (the interpolated response is smooth, so its impulse
# response is short against the 4 s kept at 1 kHz).
FIR_FFT = 16384


@dataclass(frozen=True)
class ArxPlant:
    """y(t) = A [y(t-1); ...] + B [x(t-1); ...] + F tanh(y(t-1) / v), x = D * u; nc channels, period ts.

    F tanh(y / v) is Coulomb friction smoothed over the speed v, seen through the plant's input gain
    (None: none); D is the line correction, or the impedance model's delay (None: x = u).
    """

    A: np.ndarray
    B: np.ndarray
    ts: float
    correction: np.ndarray = None   # (taps, nc, nc) FIR D
    friction: np.ndarray = None     # (nc, nc) F
    friction_speed: np.ndarray = None   # (nc,) v

    @property
    def nc(self):
        return self.A.shape[0]

    @property
    def na(self):
        return self.A.shape[1] // self.nc

    @property
    def nb(self):
        return self.B.shape[1] // self.nc


def fit_arx(u, y, ts, order=ARX_ORDER, segments=None, friction=False, friction_speed=None):
    """Least-squares ARX model of u -> y (both (N, nc)) with na = nb = order, per segment.

    With ``friction``, a Coulomb term F tanh(y(t-1) / v) joins the regression, v per channel
    ``friction_speed`` or by default ``FRICTION_SPEED`` times the record's rms y (unit-free).

    Returns
    -------
    ArxPlant
    """
    u = np.atleast_2d(np.asarray(u, float).T).T
    y = np.atleast_2d(np.asarray(y, float).T).T
    if u.shape != y.shape:
        raise InputError('u', f'shape {u.shape} does not match y {y.shape}')
    nc = u.shape[1]
    speed = None
    if friction:
        speed = (FRICTION_SPEED * np.maximum(np.sqrt(np.mean(y ** 2, axis=0)), 1e-12)
                 if friction_speed is None else np.broadcast_to(np.asarray(friction_speed, float), (nc,)))
    rows, targets = [], []
    starts = segment_starts(segments, len(u))
    for a, b in zip(starts, list(starts[1:]) + [len(u)]):
        if b - a <= order + 1:
            continue
        t = np.arange(a + order, b)
        lags = np.arange(1, order + 1)
        parts = [y[t[:, None] - lags].reshape(len(t), -1), u[t[:, None] - lags].reshape(len(t), -1)]
        if friction:
            parts.append(np.tanh(y[t - 1] / speed))
        rows.append(np.concatenate(parts, axis=1))
        targets.append(y[t])
    if not rows:
        raise InputError('data', f'no segment is longer than the ARX order {order}')
    phi, target = np.concatenate(rows), np.concatenate(targets)
    theta = np.linalg.lstsq(phi, target, rcond=None)[0].T          # (nc, 2 order nc [+ nc])
    n = order * nc
    return ArxPlant(A=theta[:, :n], B=theta[:, n:2 * n], ts=float(ts),
                    friction=theta[:, 2 * n:] if friction else None, friction_speed=speed)


def line_response(data, min_periods=MIN_PERIODS):
    """Frequency response at the probe's excited lines, or None when the record cannot give it.

    Per segment, sinusoids at the lines (plus an offset and a drift) are fitted by least squares to
    u and y over the steady part: after the settle, the fade-in and ``TRANSIENT_S``, before the
    fade-out. With nc channels and S segments, P(w) = Y U^+ over the segments (one direction each in
    Cartesian space).

    Returns
    -------
    (w, P) : ((K,) ndarray [rad/s], (K, nc, nc) complex ndarray), or None when the meta names no
    periodic excitation or a segment holds fewer than ``min_periods`` periods of steady data.
    """
    exc = data.meta.get('excitation') or {}
    w, period = exc.get('frequencies_rad_s'), exc.get('period_s')
    if not w or not period:
        return None
    w = np.asarray(w, float)
    taper = float(exc.get('taper_s', 0.0))
    skip = int(round((float(exc.get('settle_s', 0.0)) + taper + TRANSIENT_S) / data.ts))
    starts = segment_starts(data.segments, len(data.u))
    U, Y = [], []
    for a, b in zip(starts, list(starts[1:]) + [len(data.u)]):
        i0, i1 = a + skip, b - int(round(taper / data.ts))
        if (i1 - i0) * data.ts < min_periods * period:
            return None
        t = np.arange(i1 - i0) * data.ts
        basis = np.concatenate([np.cos(np.outer(t, w)), np.sin(np.outer(t, w)),
                                np.ones((t.size, 1)), t[:, None]], axis=1)
        coef = np.linalg.lstsq(basis, np.concatenate([data.u[i0:i1], data.y[i0:i1]], axis=1),
                               rcond=None)[0]
        phasor = coef[:w.size] - 1j * coef[w.size:2 * w.size]           # (K, 2 nc)
        nc = data.u.shape[1]
        U.append(phasor[:, :nc])
        Y.append(phasor[:, nc:])
    U, Y = np.stack(U, axis=-1), np.stack(Y, axis=-1)                   # (K, nc, S)
    return w, np.einsum('kis,ksj->kij', Y, np.linalg.pinv(U))


def arx_response(plant, w):
    """(K, nc, nc) frequency response of the ARX part of ``plant`` (order 1) at w [rad/s]."""
    if plant.na != 1 or plant.nb != 1:
        raise InputError('plant', 'the frequency response is implemented for first-order ARX models')
    eye = np.eye(plant.nc)
    z1 = np.exp(-1j * np.asarray(w, float) * plant.ts)
    return np.stack([np.linalg.solve(eye - plant.A * z, plant.B * z) for z in z1])


def correction_fir(w, D, ts, n_fft=FIR_FFT):
    """Causal FIR (taps, nc, nc) whose response is D at the lines w, interpolated in between.

    Log-magnitude and unwrapped phase are interpolated linearly in log w; below the lowest line both
    are held, above the highest the magnitude is held and the phase goes on with the slope of the
    last two lines (a delay).
    """
    grid = np.fft.rfftfreq(n_fft, ts) * 2 * np.pi
    log_w, log_g = np.log(w), np.log(np.clip(grid, w[0], None))
    nc = D.shape[1]
    response = np.zeros((grid.size, nc, nc), complex)
    for i in range(nc):
        for j in range(nc):
            mag = np.log(np.maximum(np.abs(D[:, i, j]), 1e-300))
            phase = np.unwrap(np.angle(D[:, i, j]))
            slope = (phase[-1] - phase[-2]) / (w[-1] - w[-2]) if w.size > 1 else 0.0
            ph = np.where(grid <= w[-1], np.interp(log_g, log_w, phase),
                          phase[-1] + slope * (grid - w[-1]))
            response[:, i, j] = np.exp(np.interp(log_g, log_w, mag) + 1j * ph)
    response[0] = response[0].real
    response[-1] = response[-1].real
    taps = np.fft.irfft(response, n=n_fft, axis=0)[:n_fft // 4]
    fade = n_fft // 16
    taps[-fade:] *= (0.5 * (1.0 + np.cos(np.linspace(0.0, np.pi, fade))))[:, None, None]
    return taps


def fit_impedance(w, P, delays=IMPEDANCE_DELAYS):
    """Rigid impedance Z(s) = (M s + D) e^{sT} fitted to a plant's response P = Z^-1 at the lines.

    For each delay T, M and D are linear least squares on P^-1 e^{-jwT} = jw M + D, entry by
    entry over every line, then symmetrised; the delay with the smallest residual and a positive
    definite M is kept.

    Returns
    -------
    (M, D, T) : ((nc, nc), (nc, nc), float), or None when no delay gives a positive definite M.
    """
    w = np.asarray(w, float)
    Z = np.linalg.inv(P)                                                 # (K, nc, nc)
    basis = np.concatenate([np.stack([np.zeros_like(w), np.ones_like(w)], 1),    # Re: D
                            np.stack([w, np.zeros_like(w)], 1)])                 # Im: w M
    nc = Z.shape[1]
    best = None
    for T in delays:
        shifted = (Z * np.exp(-1j * w * T)[:, None, None]).reshape(w.size, -1)
        target = np.concatenate([shifted.real, shifted.imag])            # (2K, nc nc)
        coef, residual = np.linalg.lstsq(basis, target, rcond=None)[:2]
        M, D = (c.reshape(nc, nc) for c in coef)
        M, D = (M + M.T) / 2, (D + D.T) / 2
        cost = float(np.sum(residual))
        if np.linalg.eigvalsh(M)[0] > 0 and (best is None or cost < best[0]):
            best = (cost, M, D, float(T))
    return None if best is None else best[1:]


def impedance_plant(M, D, T, ts, friction_force=None, friction_speed=None):
    """The plant M dv/dt = u(t - T) - D v - f(v) as an ArxPlant at ts.

    The rigid part is exact under a zero-order hold; the delay is rounded to whole periods, a
    correction FIR with one identity tap. ``friction_force`` (nc, nc) maps tanh(v / friction_speed)
    to a force, applied like the input.
    """
    nc = M.shape[0]
    generator = np.zeros((2 * nc, 2 * nc))
    generator[:nc, :nc] = -np.linalg.solve(M, D)
    generator[:nc, nc:] = np.linalg.inv(M)
    held = expm(generator * ts)
    A, B = held[:nc, :nc], held[:nc, nc:]
    delay = int(round(T / ts))
    correction = np.zeros((delay + 1, nc, nc))
    correction[delay] = np.eye(nc)
    return ArxPlant(A=A, B=B, ts=float(ts), correction=correction,
                    friction=None if friction_force is None else B @ friction_force,
                    friction_speed=friction_speed)


def line_corrected_plant(data):
    """The prediction's plant at the record's own period: ARX(1) corrected at the lines where the
    record has two periods per segment, a rigid impedance fitted to them where it has one, else
    ARX(1) with Coulomb friction.

    Returns
    -------
    ArxPlant
        ``correction`` is None where the record gives no lines (then the ARX model alone).
    """
    lines = line_response(data)
    # The response at the lines is the best linear approximation at the probe's amplitude, so it
    # holds what friction does there already; a Coulomb term beside it would count it twice (on
    # joint_retrained it took the prediction from 0.035 / 0.021 to 0.37 / 0.40 against a measured
    # 0.048 / 0.028). Without lines the term stands in for it.
    plant = fit_arx(data.u, data.y, data.ts, order=ARX_ORDER, segments=data.segments,
                    friction=lines is None)
    if lines is None:
        return _impedance_or_arx(data, plant)
    w, P = lines
    Pa = arx_response(plant, w)
    D = np.stack([P[k] @ np.linalg.inv(Pa[k]) for k in range(w.size)])
    return replace(plant, correction=correction_fir(w, D, data.ts))


def _impedance_or_arx(data, arx):
    """The impedance fitted to the lines of one period, with ``arx``'s Coulomb term taken out of
    them (as a force added to the input) and kept in the model; ``arx`` where that cannot be had."""
    force = np.linalg.solve(arx.B, arx.friction)
    coulomb = np.tanh(data.y / arx.friction_speed) @ force.T
    lines = line_response(replace(data, u=data.u + coulomb), IMPEDANCE_MIN_PERIODS)
    fit = None if lines is None else fit_impedance(*lines)
    if fit is None:
        return arx
    return impedance_plant(*fit, data.ts, friction_force=force, friction_speed=arx.friction_speed)


def model_law(spec, ts, size):
    """(law, every): ``spec``'s `VelocityLaw` as the prediction runs it against a model of period ts.

    A PID runs every period (its gains are rate-free, so at ts); an iFIR every ``every`` periods,
    its own period over ts, which must be a whole multiple. ``size`` is the length of one of the
    model's measurements the law averages (nc channel outputs, or 7 joint velocities).
    """
    if spec.kind == 'pid':
        return VelocityLaw(size, spec.nc, make_controller(replace(spec, ts=ts))), 1
    ratio = spec.ts / ts
    every = int(round(ratio))
    if every < 1 or abs(ratio - every) > 1e-9 * ratio:
        raise InputError('spec.ts', f'{spec.ts} s is not a whole multiple of the model period {ts} s')
    return VelocityLaw(size, spec.nc, make_controller(spec)), every


def simulate_closed_loop(plant, spec, r, command=None):
    """Output of the loop e = r - y, u = C(e), plant ARX (after its correction), from rest.

    The loop runs at the plant's period with the runtime's `VelocityLaw`: a PID every tick (at
    plant.ts: its gains are rate-free); an iFIR whose period is k plant periods every k-th tick on
    the mean of the k outputs since its last tick, its command held in between.

    Parameters
    ----------
    plant : ArxPlant
    spec : ControllerSpec
    r : (N, nc) ndarray
        Reference at plant.ts.
    command : (N, nc) ndarray, optional
        Filled with the controller's command u at each period (held between its ticks).

    Returns
    -------
    y : (N, nc) ndarray, or None when the loop diverges.
    """
    r = np.asarray(r, float)
    n, nc = r.shape
    law, every = model_law(spec, plant.ts, nc)
    na, nb = plant.na, plant.nb
    fir = plant.correction
    y_hist = np.zeros((na, nc))            # y(t-1), ..., y(t-na)
    x_hist = np.zeros((nb, nc))            # x(t-1), ..., x(t-nb)
    # The FIR's input history u(t), u(t-1), ... is the window u_ring[slot:slot + taps] of a doubled
    # ring: each u is written at slot and slot + taps, so the window is contiguous without a shift.
    taps = 0 if fir is None else len(fir)
    u_ring, slot = np.zeros((2 * taps, nc)), 0
    y = np.zeros((n, nc))
    u = np.zeros(nc)
    limit = DIVERGENCE_FACTOR * max(float(np.max(np.abs(r))), 1e-12)
    friction, speed = plant.friction, plant.friction_speed
    for t in range(n):
        y[t] = plant.A @ y_hist.ravel() + plant.B @ x_hist.ravel()
        if friction is not None:
            y[t] += friction @ np.tanh(y_hist[0] / speed)
        if not np.abs(y[t]).max() <= limit:   # also a NaN or inf
            return None
        law.sample(y[t])
        if t % every == 0:
            u, _ = law.step(r[t], law.end_period())
        if command is not None:
            command[t] = u
        if fir is None:
            x = u
        else:
            slot = (slot - 1) % taps
            u_ring[slot] = u_ring[slot + taps] = u
            x = np.einsum('kij,kj->i', fir, u_ring[slot:slot + taps])
        # Newest first; a shift in place (np.roll's copy and axis handling cost more than the loop).
        y_hist[1:] = y_hist[:-1]
        y_hist[0] = y[t]
        x_hist[1:] = x_hist[:-1]
        x_hist[0] = x
    return y


def predict_nrmse(plant, specs, references, model):
    """Predicted NRMSE per profile and controller.

    Parameters
    ----------
    plant : ArxPlant
    specs : dict name -> ControllerSpec
    references : dict profile -> (N, nc) reference at plant.ts
    model : ReferenceModel
        M_r, for the target y* = M_r(r).

    Returns
    -------
    dict profile -> {name: NRMSE or None (the loop diverged)}
    """
    return nrmse_of(predict_loops(plant, specs, references, model, commands=False))


def predict_loops(plant, specs, references, model, commands=True):
    """`predict_nrmse` with the command's figures (``commands``; the eps selection, which needs
    none, logs no command): {profile: {name: {'nrmse', 'torque_rms', 'torque_rate_rms'} or None}}
    (`loop_predictions`)."""
    return loop_predictions(lambda spec, r, command: simulate_closed_loop(plant, spec, r, command),
                            specs, references, model, plant.ts, plant.nc if commands else None)


def loop_nrmse(loop, specs, references, model, ts):
    """``predict_nrmse`` for any model: ``loop(spec, r)`` gives the output at ``ts``, or None when
    the loop diverges (``arm_model.simulate_cartesian_loop`` is the other one)."""
    return nrmse_of(loop_predictions(lambda spec, r, command: loop(spec, r), specs, references,
                                     model, ts, None))


def loop_predictions(loop, specs, references, model, ts, command_width):
    """Each controller's predicted NRMSE and command figures per profile, on any model.

    Parameters
    ----------
    loop : callable(spec, r, command) -> y or None
        The closed loop at ``ts``; it fills ``command`` ((N, command_width) array, or None) with
        what the controller commands.
    command_width : int or None
        Columns of the command (None: no command figures).

    Returns
    -------
    dict profile -> {name: {'nrmse', 'torque_rms', 'torque_rate_rms'} or None (diverged)}
        The torque figures are `metrics.torque_figures` of the command (None without one).
    """
    out = {}
    for profile, r in references.items():
        target = model.simulate(r, ts)
        out[profile] = {}
        for name, spec in specs.items():
            command = None if command_width is None else np.zeros((len(r), command_width))
            y = loop(spec, r, command)
            if y is None:
                out[profile][name] = None
                continue
            rms, rate = (None, None) if command is None else torque_figures(command, ts)
            out[profile][name] = {'nrmse': float(nrmse(y, target)), 'torque_rms': rms,
                                  'torque_rate_rms': rate}
    return out


def nrmse_of(predictions):
    """The NRMSEs alone of `loop_predictions`' result: {profile: {name: NRMSE or None}}."""
    return {profile: {name: None if v is None else v['nrmse'] for name, v in values.items()}
            for profile, values in predictions.items()}


# The profiles the trainer's eps selection predicts on (``passivity.eps_selection_profile``, whose
# choices `training.options.EPS_SELECTION_PROFILES` lists).
# random_steps (the default) is a generic task in M_r's band, no evaluation's profile: from rest,
# SELECTION_HOLDS levels drawn uniformly in [-amplitude, amplitude] on every channel at once, each
# held for a time drawn uniformly in SELECTION_HOLD_RANGE times M_r's slowest time constant (1 over
# the smallest |Re| of its poles: a step settles on it), from a fixed seed. step is a step from rest
# at STEP_T0 held for STEP_DURATION [s] (the joint experiments' evaluation step, which selected eps
# before random_steps did).
SELECTION_HOLDS = 12
SELECTION_HOLD_RANGE = (4.0, 12.0)
SELECTION_SEED = 0
STEP_T0 = 0.2
STEP_DURATION = 2.5


def selection_reference(profile, model, amplitude, ts, nc):
    """The reference the eps selection predicts on, at ``ts``.

    Parameters
    ----------
    profile : {'random_steps', 'step'}
    model : ReferenceModel
        M_r: its slowest pole sets the random steps' holds.
    amplitude : float or (nc,) array_like
        The steps' largest level per channel.
    ts : float
    nc : int

    Returns
    -------
    (N, nc) ndarray
    """
    amplitude = np.broadcast_to(np.asarray(amplitude, float), (nc,))
    if profile == 'step':
        r = np.zeros((int(round(STEP_DURATION / ts)) + 1, nc))
        r[int(round(STEP_T0 / ts)):] = amplitude
        return r
    if profile != 'random_steps':
        raise ValueError(f'unknown selection profile {profile!r}')
    slowest = model.slowest_time_constant
    rng = np.random.default_rng(SELECTION_SEED)
    holds = rng.uniform(*SELECTION_HOLD_RANGE, size=SELECTION_HOLDS + 1) * slowest
    levels = rng.uniform(-1.0, 1.0, size=(SELECTION_HOLDS + 1, nc)) * amplitude
    levels[0] = 0.0   # from rest, as a task starts
    counts = np.maximum(1, np.round(holds / ts).astype(int))
    return np.repeat(levels, counts, axis=0)


def predicted_selection_nrmse(plant, spec, model, amplitude, profile):
    """Predicted NRMSE of ``spec`` on the selection profile (`selection_reference`).

    Returns
    -------
    float, or inf when the predicted loop diverges.
    """
    r = selection_reference(profile, model, amplitude, plant.ts, plant.nc)
    value = predict_nrmse(plant, {'spec': spec}, {profile: r}, model)[profile]['spec']
    return float('inf') if value is None else value


# The loop's band: up to this multiple of M_r's fastest pole. The tracking error of a step is the
# loop's deviation from M_r there (a first-order M_r is 3 dB down at its pole, 7 dB at twice it).
LOOP_BAND_POLE_MULTIPLE = 2.0


def loop_band(model):
    """The band [rad/s] a loop that tracks M_r works in: ``LOOP_BAND_POLE_MULTIPLE`` times the
    largest modulus of M_r's poles."""
    return LOOP_BAND_POLE_MULTIPLE * model.fastest_pole


def prediction_band(data, model):
    """The band a prediction on ``data`` was identified on, against the loop's band.

    Returns
    -------
    dict
        ``source`` ('metadata' or 'spectrum': ``excited_band.record_band``), ``edge_rad_s`` (None
        when the spectrum shows no excited band), ``loop_band_rad_s`` (``loop_band``) and
        ``extrapolated``: True where the excited band stops below the loop's band or is unknown.
    """
    band = record_band(data)
    loop = loop_band(model)
    entry = band.to_dict()
    entry.update(loop_band_rad_s=loop,
                 extrapolated=bool(band.edge_rad_s is None or band.edge_rad_s < loop))
    return entry
