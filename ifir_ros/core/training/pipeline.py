"""Probe data -> passive iFIR (and baselines) -> controller files: what ``ifir_train`` and the trainer node run.

Stages (each timed): resample to the controller rate, virtual error e = M_r^-1(y) - y, optional
prefilter, Gram matrix by correlations, constrained solve, certificate. The PID baseline is fitted on
the same data at its own rate (1 kHz in the joint experiment).
"""
from dataclasses import dataclass, field
import time

import numpy as np
from threadpoolctl import threadpool_limits

from ifir_ros.core.synthesis import margin
from ifir_ros.core.prediction import channel as prediction
from ifir_ros.core.vrft import regularization
from ifir_ros.core.vrft import virtual_error as vrft
from ifir_ros.core.errors import InputError, SynthesisError
from ifir_ros.core.controllers.spec import ControllerSpec
from ifir_ros.core.vrft.gram import ifir_gram
from ifir_ros.core.synthesis.passive_pid import synthesize_pid
from ifir_ros.core.vrft.reference_model import ReferenceModel
from ifir_ros.core.synthesis.passive_ifir import SynthesisOptions, synthesize_ifir
from ifir_ros.core.training.limits import check_training_inputs
from ifir_ros.core.passivity.controller_certificate import verify_controller

# eps_rule predicted: each candidate costs one synthesis and one predicted step.
MAX_EPS_CANDIDATES = 16

# The IV Gram is projected on the PSD cone, so directions the excitation never reached have no
# curvature; this relative ridge (of trace(R)/p) makes the fit unique there without biasing it.
IV_RIDGE_FLOOR = 1e-6


@dataclass
class TrainingResult:
    """Controller specs by name (``ifir``, ``pid``, ``ifir_unconstrained``) and the training report.

    ``plant`` is the prediction's plant model of this record (``prediction.line_corrected_plant``)
    when the predicted eps rule built one, else None; a caller that predicts on the same record
    reuses it instead of fitting it again.
    """

    specs: dict = field(default_factory=dict)
    report: dict = field(default_factory=dict)
    plant: object = None


def train(data, config, progress=None):
    """Train every controller the configuration asks for (see `_train`), with BLAS on one thread.

    The dense kernels here (m ~ 500) ran 3x faster on one OpenBLAS thread than on two
    (bench/train_speed.py: 0.20 s against 0.63 s for the SISO solve), so training pins itself.
    """
    with threadpool_limits(limits=1, user_api='blas'):
        return _train(data, config, progress)


def _train(data, config, progress=None):
    """Train every controller the configuration asks for on one probe record.

    Parameters
    ----------
    data : ProbeData
        Validated probe data (u, y at data.ts, optional segments).
    config : TrainerConfig
    progress : callable(str), optional
        Receives one line per stage.

    Returns
    -------
    TrainingResult

    Raises
    ------
    InputError
        Data too short for the order, non-exciting data, bad reference model.
    SynthesisError
        The solver failed or no certified passive controller was found.
    """
    say = progress or (lambda line: None)
    check_training_inputs(data, config)
    model = ReferenceModel.from_params(config.reference_model, nc=data.u.shape[1])
    result = TrainingResult(report={'data': _data_summary(data), 'controllers': {}})

    prepared, stage_times = _prepare(data, config, model, config['ts'], say)
    _check_length(prepared, config['order'])
    t0 = time.perf_counter()
    gram = ifir_gram(prepared.e, prepared.u, config['order'], config['ts'], prepared.segments, prepared.valid)
    ls_gram = gram
    cond = gram.condition_number()
    if (cond > config['vrft.max_condition'] and config['ridge'] == 0.0
            and config['vrft.regularization'] == 'none'):
        raise InputError('data', f'the input does not excite the controller class: Gram condition number '
                                 f'{cond:.3g} > vrft.max_condition {config["vrft.max_condition"]:.3g} '
                                 f'(use richer excitation, a lower order, or ridge > 0)')
    ridge = config['ridge']
    if config['vrft.iv'] == 'period':
        gram = _period_iv_gram(prepared, _period_samples(data, config['ts']), config['order'], config['ts'])
        ridge = max(ridge, IV_RIDGE_FLOOR)
    stage_times['gram'] = time.perf_counter() - t0
    say(f'gram: {gram.n} rows, {gram.n_params} parameters per output, condition number {cond:.3g}'
        + (' (instrumental variables: one excitation period)' if config['vrft.iv'] == 'period' else '')
        + f' ({stage_times["gram"] * 1e3:.1f} ms)')
    fit_gram = gram
    if config['vrft.regularization'] != 'none':
        fit_gram = _apply_prior(ls_gram, gram, config, stage_times, result.report, say)

    pid = None
    if 'pid' in config['baselines'] or config['passivity.eps_rule'] in ('pid', 'predicted'):
        pid = _train_pid(data, config, model, say)
    eps, matrix = _epsilon(config, pid, result.report, say)
    variants = [('ifir', config['passivity.enforce'])]
    if 'ifir_unconstrained' in config['baselines']:
        variants.append(('ifir_unconstrained', False))
    for name, passive in variants:
        if passive and config['passivity.eps_rule'] == 'predicted':
            result.specs[name], result.plant = _train_ifir_by_prediction(
                data, model, pid, (eps, matrix), gram, fit_gram, config, stage_times, cond, ridge, result.report,
                say)
        else:   # the synthesis ignores the margin of an unconstrained fit
            result.specs[name] = _train_ifir(name, gram, fit_gram, config, passive, eps, stage_times, cond,
                                             ridge, say, matrix=matrix)
        result.report['controllers'][name] = result.specs[name].training
    if 'pid' in config['baselines']:
        result.specs['pid'] = pid
        result.report['controllers']['pid'] = pid.training
    return result


def _epsilon(config, pid, report, say):
    """Theorem 1's margin: as configured, or the PID rule (module parameters ``passivity.eps_rule``).

    The rule ties the margin to the damping the VRFT PID fitted on the same data: its certified
    min eig F is 2 kp (SISO) or min eig (Kp + Kp'), in the plant's units, so one fraction serves
    joint [Nm s/rad] and Cartesian [N s/m] data alike. The configured eps stays as the floor. With
    ``passivity.eps_shape: pid`` a MIMO margin is the matrix fraction (Kp + Kp') (``core/synthesis/margin.py``),
    whose smallest eigenvalue is that eps. The ``predicted`` rule picks its fraction later
    (``_train_ifir_by_prediction``); this returns the margin of ``eps_fraction`` for the variants it
    does not apply to.

    Returns
    -------
    (eps, margin matrix or None)
    """
    eps, matrix = config['passivity.eps'], None
    if config['passivity.eps_rule'] in ('pid', 'predicted'):
        eps, matrix = _pid_scaled_margin(config, pid, config['passivity.eps_fraction'])
    if config['passivity.eps_rule'] == 'pid':
        say(f'eps: {eps:.4g} = max(passivity.eps, {config["passivity.eps_fraction"]:g} x the PID margin '
            f'{max(float(pid.passivity["bound"]), 0.0):.4g})' + _matrix_note(matrix))
    report['eps'] = _with_eigenvalues({'rule': config['passivity.eps_rule'], 'value': float(eps)}, matrix)
    return eps, matrix


def _with_eigenvalues(entry, matrix):
    """``entry`` with the matrix margin's ``margin_eigenvalues`` where there is one."""
    if matrix is not None:
        entry['margin_eigenvalues'] = np.linalg.eigvalsh(matrix).tolist()
    return entry


def _matrix_note(matrix):
    if matrix is None:
        return ''
    return f'; margin fraction x (Kp + Kp\'), eigenvalues {np.round(np.linalg.eigvalsh(matrix), 4).tolist()}'


def _band_below_the_loop(data, model):
    """(the record's band entry, why the prediction cannot judge eps on it: '' when it can).

    eps acts on Re C over all of [0, pi], and what it costs or buys shows up around the closed
    loop's band, up to M_r's fastest pole. A probe whose excitation stops below twice that (the
    paper's ten lines end at 10 rad/s, M_r1's pole is 20 rad/s) leaves the model there to
    extrapolation: on test/test_flexible_plant.py's strip it ranked the candidates wrongly
    (predicted 0.065 / 0.027 / 0.057 / 0.102 for fractions 0.5 / 1 / 2 / 4, true 0.036 / 0.043 /
    0.066 / 0.084). The band is the record's named lines, or for a record that names none its
    input's spectrum (``prediction.prediction_band``); a spectrum with no excited band cannot judge
    eps either.
    """
    band = prediction.prediction_band(data, model)
    if not band['extrapolated']:
        return band, ''
    twice = f"twice M_r's fastest pole ({band['loop_band_rad_s'] / 2:.3g} rad/s)"
    if band['edge_rad_s'] is None:
        return band, f"the input's spectrum shows no excited band ({band['reason']}), none up to {twice}"
    where = "the probe's lines stop" if band['source'] == 'metadata' else "the input's spectrum stops"
    return band, f"{where} at {band['edge_rad_s']:.3g} rad/s, below {twice}"


def _pid_scaled_margin(config, pid, fraction):
    """(eps, margin matrix or None) for one fraction of the PID's margin (``_epsilon``)."""
    eps = max(config['passivity.eps'], fraction * max(float(pid.passivity['bound']), 0.0))
    if config['passivity.eps_shape'] != 'pid':
        return eps, None
    return eps, margin.pid_margin(pid.kp, fraction, config['passivity.eps'])


def _train_ifir_by_prediction(data, model, pid, pid_rule, gram, fit_gram, config, stage_times, cond, ridge,
                              report, say):
    """The passive iFIR whose eps, among ``passivity.eps_fractions`` of the PID margin, the probe data
    predict to track a step best (``prediction``: the plant model from this record, a step of the
    record's rms output on every channel, the controller at its rate with the runtime's timing).

    A larger eps holds Re C up over all of [0, pi]: damping where the data say little, at the price
    of fit where they say much; which side wins depends on the plant, so the data decide. Where the
    probe cannot judge it, ``pid_rule`` (``_epsilon``'s (eps, matrix), from ``eps_fraction``) is used.

    Returns (spec, the plant model the choice was predicted on, or None after the fallback).
    """
    fractions = list(config['passivity.eps_fractions'])
    if not 1 <= len(fractions) <= MAX_EPS_CANDIDATES:
        raise InputError('passivity.eps_fractions', f'needs 1 to {MAX_EPS_CANDIDATES} fractions, got '
                                                    f'{len(fractions)}')
    band, short = _band_below_the_loop(data, model)
    if short:
        eps, matrix = pid_rule
        report['eps'].update({'rule': 'predicted', 'value': float(eps), 'fallback': f'pid ({short})',
                              'band': band})
        say(f'eps: {eps:.4g} by the pid rule: {short}' + _matrix_note(matrix))
        return _train_ifir('ifir', gram, fit_gram, config, True, eps, stage_times, cond, ridge, say,
                           matrix=matrix), None
    t0 = time.perf_counter()
    plant = prediction.line_corrected_plant(data)
    amplitude = np.sqrt(np.mean(np.asarray(data.y, float) ** 2, axis=0))
    tried, best = [], None
    candidates = {}
    for fraction in fractions:
        eps, matrix = _pid_scaled_margin(config, pid, fraction)
        candidates.setdefault(eps, matrix)
    for eps in sorted(candidates):
        matrix = candidates[eps]
        entry = _with_eigenvalues({'eps': float(eps)}, matrix)
        tried.append(entry)
        try:
            spec = _train_ifir('ifir', gram, fit_gram, config, True, eps, stage_times, cond, ridge, say,
                               matrix=matrix)
        except SynthesisError as exc:
            say(f'eps {eps:.4g}: {exc}')
            entry['predicted_step_nrmse'] = None
            continue
        score = prediction.predicted_step_nrmse(plant, spec, model, amplitude)
        entry['predicted_step_nrmse'] = score if np.isfinite(score) else None
        say(f'eps {eps:.4g}: predicted step NRMSE {score:.4g}')
        if best is None or score < best[0]:
            best = (score, entry, spec)
    if best is None:
        raise SynthesisError('ifir: no eps candidate gave a certified passive controller '
                             f'(passivity.eps_fractions {fractions})')
    score, chosen, spec = best
    eps = chosen['eps']
    seconds = time.perf_counter() - t0
    report['eps'] = {'rule': 'predicted', 'value': eps, 'candidates': tried, 'seconds': round(seconds, 4),
                     'band': band}
    if 'margin_eigenvalues' in chosen:
        report['eps']['margin_eigenvalues'] = chosen['margin_eigenvalues']
    spec.training['eps_selection_seconds'] = round(seconds, 4)
    say(f'eps: {eps:.4g} (the lowest predicted step NRMSE, {score:.4g}, of {len(tried)} candidates; '
        f'{seconds:.2f} s)')
    return spec, plant


def _prepare(data, config, model, ts, say):
    t0 = time.perf_counter()
    factor = vrft.factor_for(data.ts, ts)
    u, y = vrft.resample(data.u, data.y, factor, method=config['vrft.resample'], segments=data.segments)
    segments = vrft.resample_segments(data.segments, factor)
    t1 = time.perf_counter()
    e, valid = vrft.virtual_error(y, model, ts, method=config['vrft.inverse'], segments=segments,
                                  fast_pole=config['vrft.fast_pole_tau'] or None)
    if config['vrft.prefilter'] == 'campi':
        L = vrft.default_prefilter(model, ts)
        u = vrft.apply_prefilter(u, L, segments)
        e = vrft.apply_prefilter(e, L, segments)
    t2 = time.perf_counter()
    say(f'data: {len(data.u)} samples at {1 / data.ts:g} Hz -> {len(u)} at {1 / ts:g} Hz '
        f'({(t1 - t0) * 1e3:.1f} ms); virtual error ({(t2 - t1) * 1e3:.1f} ms)')
    prepared = _Prepared(u=u, e=e, valid=valid, segments=segments)
    return prepared, {'resample': t1 - t0, 'virtual_error': t2 - t1}


@dataclass
class _Prepared:
    u: np.ndarray
    e: np.ndarray
    valid: np.ndarray
    segments: object


def _period_samples(data, ts):
    """Samples per period of the probe excitation at ts (period IV needs a whole number)."""
    period = (data.meta.get('excitation') or {}).get('period_s')
    if not period:
        raise InputError('vrft.iv', "'period' needs a periodic excitation: the data's meta has no "
                                    'excitation.period_s')
    samples = period / ts
    if abs(samples - round(samples)) > 1e-6 * samples:
        raise InputError('vrft.iv', f'the excitation period {period} s is not a whole number of samples '
                                    f'at ts = {ts} s')
    return int(round(samples))


def _period_iv_gram(prepared, period, order, ts):
    """IV Gram pairing each sample with the same instant one excitation period later.

    Within each segment [a, b): record 1 is e[a:b-P] with its u, the instrument e[a+P:b]. The
    excitation repeats exactly, the measurement noise does not, so the noise that plain least
    squares fits (e.g. the probe's PD reacting to noise, an anti-passive u-e relation) averages out.
    """
    e, u, valid = prepared.e, prepared.u, prepared.valid
    starts = [0] if prepared.segments is None else [int(s) for s in prepared.segments]
    bounds = list(zip(starts, starts[1:] + [len(e)]))
    parts = [(a, b) for a, b in bounds if b - a > period + order]
    if not parts:
        raise InputError('vrft.iv', f'no segment is longer than one excitation period ({period} samples) '
                                    f'plus the order {order}')
    e1 = np.concatenate([e[a:b - period] for a, b in parts])
    e2 = np.concatenate([e[a + period:b] for a, b in parts])
    u1 = np.concatenate([u[a:b - period] for a, b in parts])
    v = np.concatenate([valid[a:b - period] & valid[a + period:b] for a, b in parts])
    seg = np.cumsum([0] + [b - a - period for a, b in parts[:-1]]).astype(np.int64)
    return vrft.iv_gram(e1, e2, u1, order, ts, segments=seg, valid=v)


def _check_length(prepared, order):
    usable = int(np.count_nonzero(prepared.valid))
    needed = 4 * (order + 1)
    if usable < needed:
        raise InputError('data', f'{usable} usable samples at the controller rate are too few for order '
                                 f'{order} (need at least {needed}); record longer or lower the order')


def _apply_prior(ls_gram, gram, config, stage_times, report, say):
    """Fit the kernel prior's hyperparameters on the least-squares Gram; return gram with the prior.

    The marginal likelihood is that of the least-squares regression, so the hyperparameters come
    from ``ls_gram`` even when ``gram`` is the instrumental-variable one.
    """
    t0 = time.perf_counter()
    prior = regularization.fit_prior(ls_gram, config['vrft.regularization'])
    fit_gram = regularization.regularized_gram(gram, prior)
    stage_times['prior'] = time.perf_counter() - t0
    report['prior'] = prior.to_dict(config['ts'])
    say(f'prior: {prior.kind} kernel, decay time {report["prior"]["decay_time_s"]:.3g} s, corr {prior.rho:.3g}, '
        f'gamma {prior.gamma:.3g} (marginal likelihood, {prior.evaluations} evaluations, '
        f'{stage_times["prior"] * 1e3:.0f} ms)')
    return fit_gram


def _train_ifir(name, gram, fit_gram, config, passive, eps, stage_times, cond, ridge, say, matrix=None):
    """One synthesis at margin eps I, or at the matrix margin ``matrix`` (F >= matrix) when given."""
    options = SynthesisOptions(
        enforce_passivity=passive, eps=eps, grid_M=config['passivity.grid_M'],
        rho0=config['passivity.rho0'], rho=config['passivity.rho'], ridge=ridge,
        solver=config['solver'], method=config['passivity.method'], max_rounds=config['passivity.max_rounds'],
        certificate_grid=config['passivity.certificate_grid'], lift_gap=config['passivity.lift_gap'])
    say(f'{name}: solving ({"passive" if passive else "unconstrained"}, solver {options.solver})')
    sol = synthesize_ifir(fit_gram, options, margin=matrix)
    fit_cost = gram.cost(regularization.pack_taps(sol.H, sol.Gamma))   # the data fit, without the prior
    if passive and not sol.certificate.certified:
        raise SynthesisError(f'{name}: no certified passive controller after {sol.rounds} rounds '
                             f'(status {sol.status}, certificate bound {sol.certificate.bound:.3g}); '
                             f'try a larger passivity.eps or passivity.grid_M'
                             + (', or passivity.eps_shape: isotropic' if matrix is not None else ''))
    times = dict(stage_times)
    times.update(sol.timings)
    seconds = sum(times.values())
    cert = sol.certificate.to_dict()
    say(f'{name}: cost {fit_cost:.6g}, certified {cert["certified"]} '
        f'(bound {cert["bound"]:.3g}), {seconds:.2f} s')
    training = {'samples': int(gram.n), 'seconds': round(seconds, 4), 'solver': sol.solver,
                'status': str(sol.status), 'objective': float(fit_cost), 'rounds': int(sol.rounds),
                'gram_condition': float(cond), 'timings': {k: round(v, 5) for k, v in times.items()}}
    if fit_gram is not gram:
        training['objective_with_prior'] = float(sol.objective)
    if np.isfinite(sol.lower_bound):
        training['objective_lower_bound'] = float(sol.lower_bound)
    return ControllerSpec(kind='ifir', ts=config['ts'], nc=gram.nc, order=gram.m, H=sol.H, Gamma=sol.Gamma,
                          reference_model=config.reference_model, passivity=cert, training=training)


def _train_pid(data, config, model, say):
    """Passive VRFT PID fitted at pid.fit_ts and written for pid.ts (the gains are rate-free)."""
    fit_ts, ts = config.pid_fit_ts, config.pid_ts
    prepared, times = _prepare(data, config, model, fit_ts, say)
    t0 = time.perf_counter()
    fit = synthesize_pid(prepared.u, prepared.e, fit_ts, segments=prepared.segments, valid=prepared.valid,
                         derivative_filter_tau=config['pid.derivative_filter_tau'],
                         passive=config['pid.passive'])
    times['solve'] = time.perf_counter() - t0
    seconds = sum(times.values())
    spec = ControllerSpec(kind='pid', ts=ts, nc=data.u.shape[1], kp=fit.kp, ki=fit.ki, kd=fit.kd,
                          derivative_filter_tau=config['pid.derivative_filter_tau'],
                          reference_model=config.reference_model, passivity={},
                          training={'samples': int(np.count_nonzero(prepared.valid)),
                                    'seconds': round(seconds, 4), 'solver': 'pid_vrft',
                                    'objective': float(fit.cost), 'fit_ts': fit_ts,
                                    'timings': {k: round(v, 5) for k, v in times.items()}})
    spec.passivity = verify_controller(spec).to_dict()
    if config['pid.passive'] and not spec.passivity['certified']:
        raise SynthesisError(f'pid: the passive PID fit did not pass the passivity check '
                             f'(bound {spec.passivity["bound"]:.3g})')
    say(f'pid: kp {np.round(fit.kp, 4).tolist()} ki {np.round(fit.ki, 4).tolist()} '
        f'kd {np.round(fit.kd, 5).tolist()} (fitted at {1 / fit_ts:g} Hz, runs at {1 / ts:g} Hz), '
        f'passive {spec.passivity["certified"]}')
    return spec


def _data_summary(data):
    n, nc = data.u.shape
    return {'samples': int(n), 'channels': int(nc), 'ts': float(data.ts), 'seconds': float(n * data.ts),
            'segments': None if data.segments is None else [int(s) for s in data.segments],
            'u_rms': np.sqrt(np.mean(data.u ** 2, axis=0)).tolist(),
            'y_rms': np.sqrt(np.mean(data.y ** 2, axis=0)).tolist()}
