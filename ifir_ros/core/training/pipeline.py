"""Probe data -> passive iFIR (and baselines) -> controller files: what ``ifir_train`` and the trainer node run.

Stages (each timed): resample to the controller rate, virtual error e = M_r^-1(y) - y, optional
prefilter (``preparation``), Gram matrix by correlations, constrained solve, certificate. The PID
baseline is fitted on the same data at its own rate (1 kHz in the joint experiment).
"""
from dataclasses import dataclass, field, replace
import time

import numpy as np
from threadpoolctl import threadpool_limits

from ifir_ros.core.synthesis import margin
from ifir_ros.core.prediction import channel as prediction
from ifir_ros.core.vrft import regularization, smoothness
from ifir_ros.core.errors import InputError, SynthesisError
from ifir_ros.core.controllers.spec import ControllerSpec, band_gains
from ifir_ros.core.vrft.gram import ifir_gram
from ifir_ros.core.synthesis.passive_pid import synthesize_pid
from ifir_ros.core.synthesis.passive_ifir import synthesize_ifir
from ifir_ros.core.training.limits import check_training_inputs
from ifir_ros.core.training.options import HF_RULE_TRACKING_COST, HF_RULE_WEIGHTS
from ifir_ros.core.training.preparation import period_iv_gram, period_samples, prepare_signals
from ifir_ros.core.training.records import join_records
from ifir_ros.core.probe_data import ProbeData
from ifir_ros.core.passivity.controller_certificate import certify_controller

__all__ = ['TrainingResult', 'train', 'train_checked', 'IV_RIDGE_FLOOR']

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


def train(data, options, progress=None):
    """Check the inputs (`check_training_inputs`), then train every controller `options` ask for.

    Parameters
    ----------
    data : ProbeData or sequence of ProbeData
        Validated probe data (u, y at data.ts, optional segments); several records (payloads,
        poses) train one controller on the sum of their costs, each record's share the same
        (`records.join_records`).
    options : TrainingOptions
    progress : callable(str), optional
        Receives one line per stage.

    Returns
    -------
    TrainingResult

    Raises
    ------
    InputError
        Rates, segments or size that cannot work (`check_training_inputs`), data too short for the
        order, non-exciting data, a bad reference model.
    SynthesisError
        The solver failed or no certified passive controller was found.
    """
    for record in _records(data):
        check_training_inputs(record, options)
    return train_checked(data, options, progress)


def train_checked(data, options, progress=None):
    """`train` on inputs that have passed `check_training_inputs`, with BLAS on one thread.

    ``ifir_train`` checks the inputs itself before it checks the record, so that a record too
    short or too large is named as such first. The dense kernels here (m ~ 500) ran 3x faster on
    one OpenBLAS thread than on two (bench/train_speed.py: 0.20 s against 0.63 s for the SISO
    solve), so training pins itself.
    """
    with threadpool_limits(limits=1, user_api='blas'):
        return _train(data, options, progress or (lambda line: None))


@dataclass(frozen=True)
class _TrainingRun:
    """One training run's record (the records it was given, joined), options, reference model,
    report (filled in) and progress line."""

    data: object
    records: list
    options: object
    model: object
    report: dict
    say: object


@dataclass(frozen=True)
class _FitProblem:
    """The Gram stage's result: what each iFIR synthesis of the run fits.

    ``gram`` is the data fit (least squares or instrumental variables), ``fit_gram`` the same with
    the kernel prior when there is one (and, for the passive iFIR, the price on its gain above the
    loop's band: `_smoothed`); ``ridge`` is the run's relative ridge after the IV floor;
    ``stage_times`` the seconds of the stages so far, by name, in their order; ``e_power`` the
    virtual error's mean power per channel (the scale of that price).
    """

    gram: object
    fit_gram: object
    condition: float
    ridge: float
    stage_times: dict
    e_power: float


def _train(data, options, say):
    """`train_checked` once BLAS is pinned: the Gram stage, the PID, the margin, each iFIR.

    Times what a user waits for (`_whole_seconds`): the report's ``seconds`` is the whole run, and
    the passive iFIR's ``seconds`` everything up to its file (the Gram stage, the PID its margin
    needs, every candidate of the eps selection), its final synthesis alone ``synthesis_seconds``.
    """
    start = time.perf_counter()
    records = _records(data)
    data = join_records(records)
    if len(records) > 1:   # the join's size, beyond each record's own (the caller checked those)
        check_training_inputs(data, options)
    model = options.reference_model.model(nc=data.u.shape[1])
    result = TrainingResult(report={'data': _data_summary(data), 'controllers': {}})
    if len(records) > 1:
        result.report['data']['conditions'] = [_data_summary(r) for r in records]
        say(f'data: {len(records)} records, each one share of the cost, as one of {data.n} samples')
    run = _TrainingRun(data=data, records=records, options=options, model=model, report=result.report,
                       say=say)
    problem = _fit_problem(run)
    rule = options.passivity.eps_rule
    pid = None
    if 'pid' in options.baselines or rule in ('pid', 'predicted') or options.vrft.hf_gain_rule == 'pid':
        pid = _train_pid(run)
    rule_margin = _epsilon(run, pid)
    variants = [('ifir', options.passivity.enforce)]
    if 'ifir_unconstrained' in options.baselines:
        variants.append(('ifir_unconstrained', False))
    needs_judge = rule == 'predicted' or options.vrft.hf_gain_rule == 'pid'
    judged = _judge(run) if needs_judge and options.passivity.enforce else (None, None, 'not asked')
    for name, passive in variants:
        # The unconstrained baseline is the paper's plain VRFT fit: no price on its band gain.
        fit = _smoothed(run, problem, pid, rule_margin, judged) if name == 'ifir' else problem
        if passive and rule == 'predicted':
            result.specs[name], result.plant = _train_ifir_by_prediction(run, pid, fit, rule_margin, judged)
        else:   # the synthesis ignores the margin of an unconstrained fit
            result.specs[name] = _train_ifir(run, name, fit, rule_margin, passive)
        if name == 'ifir':
            _whole_seconds(result.specs[name].training, start)
        result.report['controllers'][name] = result.specs[name].training
    if 'pid' in options.baselines:
        result.specs['pid'] = pid
        result.report['controllers']['pid'] = pid.training
    _report_band_gains(run, result.specs)
    result.report['seconds'] = round(time.perf_counter() - start, 4)
    return result


def _whole_seconds(training, start):
    """Count in ``training['seconds']`` all the run did since ``start`` [perf_counter s]; the
    controller's own synthesis stays as ``synthesis_seconds``."""
    training['synthesis_seconds'] = training['seconds']
    training['seconds'] = round(time.perf_counter() - start, 4)


def _prepare(run, ts):
    """`prepare_signals` at ``ts``, saying what it did."""
    prepared = prepare_signals(run.data, run.options.vrft, run.model, ts)
    data, times = run.data, prepared.timings
    run.say(f'data: {len(data.u)} samples at {1 / data.ts:g} Hz -> {len(prepared.u)} at {1 / ts:g} Hz '
            f'({times["resample"] * 1e3:.1f} ms); virtual error ({times["virtual_error"] * 1e3:.1f} ms)')
    return prepared


def _fit_problem(run):
    """Prepare the signals at the iFIR's period and build the Gram matrix (with the prior, if any).

    Raises
    ------
    InputError
        ``data`` when too few samples remain for the order, or when the Gram matrix is too badly
        conditioned to fit without a ridge or a prior.
    """
    options, say = run.options, run.say
    order, ts, vrft = options.order, options.ts, options.vrft
    prepared = _prepare(run, ts)
    stage_times = dict(prepared.timings)
    _check_length(prepared, order)
    t0 = time.perf_counter()
    gram = ifir_gram(prepared.e, prepared.u, order, ts, prepared.segments, prepared.valid)
    ls_gram = gram
    cond = gram.condition_number()
    if cond > vrft.max_condition and options.ridge == 0.0 and vrft.regularization == 'none':
        raise InputError('data', f'the input does not excite the controller class: Gram condition number '
                                 f'{cond:.3g} > vrft.max_condition {vrft.max_condition:.3g} '
                                 f'(use richer excitation, a lower order, or ridge > 0)')
    ridge = options.ridge
    if vrft.iv == 'period':
        gram = period_iv_gram(prepared, period_samples(run.data, ts), order, ts)
        ridge = max(ridge, IV_RIDGE_FLOOR)
    stage_times['gram'] = time.perf_counter() - t0
    say(f'gram: {gram.n} rows, {gram.n_params} parameters per output, condition number {cond:.3g}'
        + (' (instrumental variables: one excitation period)' if vrft.iv == 'period' else '')
        + f' ({stage_times["gram"] * 1e3:.1f} ms)')
    fit_gram = gram
    if vrft.regularization != 'none':
        fit_gram = _apply_prior(run, ls_gram, gram, stage_times)
    e = prepared.e[prepared.valid]
    return _FitProblem(gram=gram, fit_gram=fit_gram, condition=cond, ridge=ridge, stage_times=stage_times,
                       e_power=float(np.mean(e ** 2)))


def _epsilon(run, pid):
    """Theorem 1's margin: as configured, or the PID rule (``PassivityOptions.eps_rule``).

    The rule ties the margin to the damping the VRFT PID fitted on the same data: its certified
    min eig F is 2 kp (SISO) or min eig (Kp + Kp'), in the plant's units, so one fraction serves
    joint [Nm s/rad] and Cartesian [N s/m] data alike. The configured eps stays as the floor. With
    ``eps_shape`` pid a MIMO margin is the matrix fraction (Kp + Kp') (``core/synthesis/margin.py``),
    whose smallest eigenvalue is that eps. The ``predicted`` rule picks its fraction later
    (`_train_ifir_by_prediction`); this returns the margin of ``eps_fraction`` for the variants it
    does not apply to.

    Returns
    -------
    (eps, margin matrix or None)
    """
    passivity = run.options.passivity
    eps, matrix = passivity.eps, None
    if passivity.eps_rule in ('pid', 'predicted'):
        eps, matrix = _pid_scaled_margin(passivity, pid, passivity.eps_fraction)
    if passivity.eps_rule == 'pid':
        run.say(f'eps: {eps:.4g} = max(passivity.eps, {passivity.eps_fraction:g} x the PID margin '
                f'{max(float(pid.passivity["bound"]), 0.0):.4g})' + _matrix_note(matrix))
    run.report['eps'] = _with_eigenvalues({'rule': passivity.eps_rule, 'value': float(eps)}, matrix)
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


def _pid_scaled_margin(passivity, pid, fraction):
    """(eps, margin matrix or None) for one fraction of the PID's margin (`_epsilon`)."""
    eps = max(passivity.eps, fraction * max(float(pid.passivity['bound']), 0.0))
    if passivity.eps_shape != 'pid':
        return eps, None
    return eps, margin.pid_margin(pid.kp, fraction, passivity.eps)


@dataclass(frozen=True)
class _Judge:
    """What the probe records predict of a controller on ``eps_selection_profile``: the plant model
    of each record (``prediction``), the profile at that record's rms output on every channel, the
    controller at its rate with the runtime's timing; over several records, the mean."""

    plants: list
    amplitudes: list
    profile: str
    model: object

    def __call__(self, spec):
        """(mean predicted NRMSE, one per record); inf where a predicted loop diverges."""
        scores = [prediction.predicted_selection_nrmse(plant, spec, self.model, amplitude, self.profile)
                  for plant, amplitude in zip(self.plants, self.amplitudes)]
        return float(np.mean(scores)), scores


def _judge(run):
    """(`_Judge`, the band entry, ''), or (None, the band entry, why the records cannot judge): a
    record whose excitation stops below the loop's band (`_band_below_the_loop`)."""
    records = run.records
    for i, record in enumerate(records):
        band, short = _band_below_the_loop(record, run.model)
        if short:
            return None, band, short if len(records) == 1 else f'record {i + 1}: {short}'
    return _Judge(plants=[prediction.line_corrected_plant(r) for r in records],
                  amplitudes=[np.sqrt(np.mean(np.asarray(r.y, float) ** 2, axis=0)) for r in records],
                  profile=run.options.passivity.eps_selection_profile, model=run.model), band, ''


def _train_ifir_by_prediction(run, pid, problem, pid_rule, judged):
    """The passive iFIR whose eps, among ``eps_fractions`` of the PID margin, the probe data
    predict to track ``eps_selection_profile`` best (``judged``: `_judge`'s result).

    A larger eps holds Re C up over all of [0, pi]: damping where the data say little, at the price
    of fit where they say much; which side wins depends on the plant, so the data decide. Where the
    probe cannot judge it, ``pid_rule`` (`_epsilon`'s (eps, matrix), from ``eps_fraction``) is used.

    Returns (spec, the plant model the choice was predicted on, or None after the fallback or
    over several records).
    """
    records, passivity, report, say = run.records, run.options.passivity, run.report, run.say
    fractions = passivity.candidate_fractions()
    judge, band, short = judged
    if short:
        eps, matrix = pid_rule
        report['eps'].update({'rule': 'predicted', 'value': float(eps), 'fallback': f'pid ({short})',
                              'band': band})
        say(f'eps: {eps:.4g} by the pid rule: {short}' + _matrix_note(matrix))
        return _train_ifir(run, 'ifir', problem, pid_rule), None
    t0 = time.perf_counter()
    profile = judge.profile
    tried, best = [], None
    candidates = {}
    for fraction in fractions:
        eps, matrix = _pid_scaled_margin(passivity, pid, fraction)
        candidates.setdefault(eps, matrix)
    for eps in sorted(candidates):
        matrix = candidates[eps]
        entry = _with_eigenvalues({'eps': float(eps)}, matrix)
        tried.append(entry)
        try:
            spec = _train_ifir(run, 'ifir', problem, (eps, matrix))
        except SynthesisError as exc:
            say(f'eps {eps:.4g}: {exc}')
            entry['predicted_nrmse'] = None
            continue
        score, scores = judge(spec)
        entry['predicted_nrmse'] = score if np.isfinite(score) else None
        if len(records) > 1:
            entry['predicted_nrmse_by_record'] = [x if np.isfinite(x) else None for x in scores]
        say(f'eps {eps:.4g}: predicted {profile} NRMSE {score:.4g}')
        if best is None or score < best[0]:
            best = (score, entry, spec)
    if best is None:
        raise SynthesisError('ifir: no eps candidate gave a certified passive controller '
                             f'(passivity.eps_fractions {fractions})')
    score, chosen, spec = best
    eps = chosen['eps']
    seconds = time.perf_counter() - t0
    report['eps'] = {'rule': 'predicted', 'value': eps, 'profile': profile, 'candidates': tried,
                     'seconds': round(seconds, 4), 'band': band}
    if 'margin_eigenvalues' in chosen:
        report['eps']['margin_eigenvalues'] = chosen['margin_eigenvalues']
    spec.training['eps_selection_seconds'] = round(seconds, 4)
    say(f'eps: {eps:.4g} (the lowest predicted {profile} NRMSE, {score:.4g}, of {len(tried)} candidates; '
        f'{seconds:.2f} s)')
    return spec, (judge.plants[0] if len(records) == 1 else None)


def _check_length(prepared, order):
    usable = int(np.count_nonzero(prepared.valid))
    needed = 4 * (order + 1)
    if usable < needed:
        raise InputError('data', f'{usable} usable samples at the controller rate are too few for order '
                                 f'{order} (need at least {needed}); record longer or lower the order')


def _apply_prior(run, ls_gram, gram, stage_times):
    """Fit the kernel prior's hyperparameters on the least-squares Gram; return gram with the prior.

    The marginal likelihood is that of the least-squares regression, so the hyperparameters come
    from ``ls_gram`` even when ``gram`` is the instrumental-variable one.
    """
    t0 = time.perf_counter()
    prior = regularization.fit_prior(ls_gram, run.options.vrft.regularization)
    fit_gram = regularization.regularized_gram(gram, prior)
    stage_times['prior'] = time.perf_counter() - t0
    report = run.report
    report['prior'] = prior.to_dict(run.options.ts)
    run.say(f'prior: {prior.kind} kernel, decay time {report["prior"]["decay_time_s"]:.3g} s, corr '
            f'{prior.rho:.3g}, gamma {prior.gamma:.3g} (marginal likelihood, {prior.evaluations} '
            f'evaluations, {stage_times["prior"] * 1e3:.0f} ms)')
    return fit_gram


def _hf_band(run):
    """[w_lo, w_hi] [rad/s]: from ``vrft.hf_band_start`` times M_r's fastest pole to the iFIR's
    pi / ts (the PID is judged on the same band).

    Raises
    ------
    InputError
        ``vrft.hf_band_start`` when the band is empty at the iFIR's period.
    """
    w_lo = smoothness.band_start(run.model, run.options.vrft.hf_band_start)
    w_hi = np.pi / run.options.ts
    if w_lo >= w_hi:
        raise InputError('vrft.hf_band_start', f'the band starts at {w_lo:.4g} rad/s, at or above '
                                               f'pi / ts = {w_hi:.4g} rad/s')
    return w_lo, w_hi


def _smoothed(run, problem, pid, margin, judged):
    """``problem`` with the price on the passive iFIR's gain above the loop's band
    (``vrft.hf_gain_rule``): the fixed weight, or by the pid rule the weights of `HF_RULE_WEIGHTS`
    in turn, each iFIR synthesised at ``margin`` (the pid eps rule's), until its RMS band gain is at
    most the PID's, as long as the records predict (``judged``: `_judge`'s) that it tracks the
    selection profile within `HF_RULE_TRACKING_COST` of the unpriced iFIR; a weight past that is
    refused and the one before kept. Where the records cannot judge, no price. The choice and every
    weight tried go to the report's ``smoothness``.
    """
    vrft = run.options.vrft
    if vrft.hf_gain_rule == 'fixed' and vrft.hf_gain_weight == 0.0:
        return problem
    t0 = time.perf_counter()
    w_lo, w_hi = _hf_band(run)
    entry = {'rule': vrft.hf_gain_rule, 'band_rad_s': [w_lo, w_hi], 'e_power': problem.e_power}
    run.report['smoothness'] = entry
    judge, _, short = judged
    if vrft.hf_gain_rule == 'fixed':
        weight = vrft.hf_gain_weight
    elif judge is None:
        weight = 0.0
        entry['note'] = f'no price: the records cannot judge its cost ({short})'
    else:
        weight = _priced_weight(run, problem, pid, margin, judge, entry, (w_lo, w_hi))
    entry['hf_gain_weight'] = weight
    entry['seconds'] = round(time.perf_counter() - t0, 4)
    run.say(f'smoothness: weight {weight:g} on the mean |C|^2 over {w_lo:.3g}-{w_hi:.3g} rad/s '
            f'({vrft.hf_gain_rule} rule)')
    return _with_price(problem, weight, w_lo)


def _priced_weight(run, problem, pid, margin, judge, entry, band):
    """The pid rule's weight (`_smoothed`), every weight tried recorded in ``entry``."""
    target = band_gains(pid, *band)[0]
    entry.update(pid_band_gain_rms=target, tracking_cost=HF_RULE_TRACKING_COST, candidates=[])
    kept, unpriced = 0.0, None
    for weight in HF_RULE_WEIGHTS:
        try:
            spec = _train_ifir(run, 'ifir', _with_price(problem, weight, band[0]), margin)
        except SynthesisError as exc:
            entry['candidates'].append({'weight': weight, 'failed': str(exc)})
            break
        gain = band_gains(spec, *band)[0]
        score, _ = judge(spec)
        tried = {'weight': weight, 'band_gain_rms': gain,
                 'predicted_nrmse': score if np.isfinite(score) else None}
        entry['candidates'].append(tried)
        run.say(f"smoothness: weight {weight:g}: band gain RMS {gain:.4g} (the PID's {target:.4g}), "
                f'predicted {judge.profile} NRMSE {score:.4g}')
        if unpriced is None:
            unpriced = score
        elif not score <= (1.0 + HF_RULE_TRACKING_COST) * unpriced:
            tried['refused'] = 'tracking'
            break
        kept = weight
        if gain <= target:
            break
    return kept


def _with_price(problem, weight, w_lo):
    """``problem`` whose fit carries weight x e_power x the band's mean |C|_F^2 (none at 0)."""
    if weight == 0.0:
        return problem
    return replace(problem, fit_gram=smoothness.penalised_gram(problem.fit_gram, problem.e_power,
                                                               weight, w_lo))


def _report_band_gains(run, specs):
    """Each controller's gain above the loop's band (`band_gains`), into its training entry."""
    try:
        w_lo, w_hi = _hf_band(run)
    except InputError:
        return   # no band above M_r's at this period: nothing to report
    for spec in specs.values():
        rms, peak = band_gains(spec, w_lo, w_hi)
        spec.training['band_gain'] = {'band_rad_s': [w_lo, w_hi], 'rms': rms, 'peak': peak}


def _train_ifir(run, name, problem, eps_margin, passive=True):
    """One synthesis of ``problem`` at ``eps_margin`` = (eps, matrix): margin eps I, or F >= matrix
    when the matrix is given."""
    eps, matrix = eps_margin
    options, say = run.options, run.say
    gram = problem.gram
    synthesis = options.synthesis_options(passive, eps, problem.ridge)
    say(f'{name}: solving ({"passive" if passive else "unconstrained"}, solver {synthesis.solver})')
    sol = synthesize_ifir(problem.fit_gram, synthesis, margin=matrix)
    fit_cost = gram.cost(regularization.pack_taps(sol.H, sol.Gamma))   # the data fit, without the prior
    if passive and not sol.certificate.certified:
        raise SynthesisError(f'{name}: no certified passive controller after {sol.rounds} rounds '
                             f'(status {sol.status}, certificate bound {sol.certificate.bound:.3g}); '
                             f'try a larger passivity.eps or passivity.grid_M'
                             + (', or passivity.eps_shape: isotropic' if matrix is not None else ''))
    times = dict(problem.stage_times)
    times.update(sol.timings)
    seconds = sum(times.values())
    cert = sol.certificate.to_dict()
    say(f'{name}: cost {fit_cost:.6g}, certified {cert["certified"]} '
        f'(bound {cert["bound"]:.3g}), {seconds:.2f} s')
    training = {'samples': int(gram.n), 'seconds': round(seconds, 4), 'solver': sol.solver,
                'status': str(sol.status), 'objective': float(fit_cost), 'rounds': int(sol.rounds),
                'gram_condition': float(problem.condition),
                'timings': {k: round(v, 5) for k, v in times.items()}}
    if problem.fit_gram is not gram:
        training['objective_with_prior'] = float(sol.objective)
    if np.isfinite(sol.lower_bound):
        training['objective_lower_bound'] = float(sol.lower_bound)
    return ControllerSpec(kind='ifir', ts=options.ts, nc=gram.nc, order=gram.m, H=sol.H, Gamma=sol.Gamma,
                          reference_model=options.reference_model.as_params(), passivity=cert,
                          training=training)


def _train_pid(run):
    """Passive VRFT PID fitted at the PID's fit period and written for its run period (the gains
    are rate-free)."""
    options, pid = run.options, run.options.pid
    fit_ts, ts = options.pid_fit_ts, options.pid_ts
    prepared = _prepare(run, fit_ts)
    times = dict(prepared.timings)
    t0 = time.perf_counter()
    fit = synthesize_pid(prepared.u, prepared.e, fit_ts, segments=prepared.segments, valid=prepared.valid,
                         derivative_filter_tau=pid.derivative_filter_tau, passive=pid.passive)
    times['solve'] = time.perf_counter() - t0
    seconds = sum(times.values())
    spec = ControllerSpec(kind='pid', ts=ts, nc=run.data.u.shape[1], kp=fit.kp, ki=fit.ki, kd=fit.kd,
                          derivative_filter_tau=pid.derivative_filter_tau,
                          reference_model=options.reference_model.as_params(), passivity={},
                          training={'samples': int(np.count_nonzero(prepared.valid)),
                                    'seconds': round(seconds, 4), 'solver': 'pid_vrft',
                                    'objective': float(fit.cost), 'fit_ts': fit_ts,
                                    'timings': {k: round(v, 5) for k, v in times.items()}})
    spec.passivity = certify_controller(spec).to_dict()
    if pid.passive and not spec.passivity['certified']:
        raise SynthesisError(f'pid: the passive PID fit did not pass the passivity check '
                             f'(bound {spec.passivity["bound"]:.3g})')
    run.say(f'pid: kp {np.round(fit.kp, 4).tolist()} ki {np.round(fit.ki, 4).tolist()} '
            f'kd {np.round(fit.kd, 5).tolist()} (fitted at {1 / fit_ts:g} Hz, runs at {1 / ts:g} Hz), '
            f'passive {spec.passivity["certified"]}')
    return spec


def _records(data):
    """The records ``train`` was given, as a list."""
    return [data] if isinstance(data, ProbeData) else list(data)


def _data_summary(data):
    n, nc = data.u.shape
    return {'samples': int(n), 'channels': int(nc), 'ts': float(data.ts), 'seconds': float(n * data.ts),
            'segments': None if data.segments is None else [int(s) for s in data.segments],
            'u_rms': np.sqrt(np.mean(data.u ** 2, axis=0)).tolist(),
            'y_rms': np.sqrt(np.mean(data.y ** 2, axis=0)).tolist()}
