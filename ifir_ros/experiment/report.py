"""report.md, results.json and the PNG figures of one experiment, and the combined table."""
import json
import os

import numpy as np
from scipy import signal as sps

from ifir_ros import plots
from ifir_ros.core.passivity.hermitian import fir_hermitian
from ifir_ros.core.signals.metrics import dft_gain_phase
from ifir_ros.formats.plant_file import PLANT_FILE
from ifir_ros.params.nodes import plant_values, probe_config
from ifir_ros.experiment.evaluation import bode_point
from ifir_ros.experiment.results import NAMES, summary_rows


def _fmt(x, digits=3):
    if x is None:
        return '—'
    if isinstance(x, str):
        return x
    return f'{x:.{digits}f}'


def results_json(outcome):
    """The results object of docs/interfaces.md (plus Bode points and wall times)."""
    setup = outcome.setup
    res = {'experiment': setup.name, 'probe_design': probe_config(setup.probe).design,
           'rows': summary_rows(outcome),
           'training_seconds': {n: s.training.get('seconds') for n, s in outcome.specs.items()},
           'passivity': {n: {'certified': bool(s.passivity.get('certified')),
                             'min_eig_F': s.passivity.get('min_eig_F'), 'bound': s.passivity.get('bound')}
                         for n, s in outcome.specs.items()},
           'bode': bode_table(outcome), 'wall_seconds': {k: round(v, 2) for k, v in outcome.wall.items()},
           'prediction_model': outcome.training.get('prediction_model'),
           'prediction_fallback': outcome.training.get('prediction_fallback')}
    return res


def bode_table(outcome):
    """{controller: {'w': [...], 'gain': [[per channel]], 'phase': [...]}} from the Bode runs."""
    out = {}
    settle = outcome.setup.exp['bode.settle']
    for run in outcome.runs:
        if run.profile != 'bode':
            continue
        point = bode_point(run, settle)
        entry = out.setdefault(run.controller, {'w': [], 'gain': [], 'phase': [], 'stable': []})
        entry['w'].append(run.w)
        entry['stable'].append(run.stable)
        entry['gain'].append(None if point is None else point[0].tolist())
        entry['phase'].append(None if point is None else point[1].tolist())
    return out


def open_loop_estimate(outcome):
    """Plant u -> y at the probe's excitation frequencies by DFT ratio (exact for the excited bins),
    over whole periods of the first segment; frequencies with less than one period there are left
    out."""
    data = outcome.data
    meta = data.meta
    exc = meta.get('excitation', {})
    ws = np.asarray(exc.get('frequencies_rad_s') or np.linspace(1, 10, 10), float)
    segments = list(data.segments) if data.segments is not None else [0]
    bounds = segments + [len(data.u)]
    s0, s1 = bounds[0], bounds[1]
    u, y = data.u[s0:s1, 0], data.y[s0:s1, 0]
    # The DFT needs one whole period of w in the first segment; a shorter probe has no estimate there.
    ws = ws[ws * len(u) * data.ts >= 2 * np.pi]
    resp = []
    for w in ws:
        gain, phase = dft_gain_phase(u, y, data.ts, w)
        resp.append(gain * np.exp(1j * phase))
    return ws, np.array(resp)


def write_report(outcome, out_dir):
    """Write results.json, report.md and the figures; returns the results dict."""
    setup, exp = outcome.setup, outcome.setup.exp
    options = setup.trainer.training
    res = results_json(outcome)
    figures = write_figures(outcome, out_dir)
    with open(os.path.join(out_dir, 'results.json'), 'w') as f:
        json.dump(res, f, indent=2)
    lines = [f'# {setup.name}: {exp["title"] or setup.name}', '',
             f'Setup: probed with payload `{exp["train.payload"]}`'
             + (f' (strip {exp["train.strip_length"]:.2f} m)' if exp['train.payload'] == 'strip' else '')
             + f' at pose `{exp["train.pose"]}`; evaluated with `{exp["eval.payload"]}`'
             + (f' (strip {exp["eval.strip_length"]:.2f} m)' if exp['eval.payload'] == 'strip' else '')
             + f' at pose `{exp["eval.pose"]}`. Reference model: `{options.reference_model.as_params()}`. '
             f'iFIR order {options.order} at {1 / options.ts:g} Hz; PID at '
             f'{1 / options.pid_ts:g} Hz. Configuration: `{os.path.basename(setup.path)}`.', '',
             plant_line(setup), '',
             '## Results (simulation) and the paper', '',
             '| case | profile | PID | iFIR | iFIR unconstrained | improvement % | stable (PID / iFIR / unc.) '
             '| paper PID | paper iFIR | paper improvement % |', '|' + '---|' * 10]
    for row in res['rows']:
        n, st, paper = row['nrmse'], row['stable'], row.get('paper', {})
        unc = n['ifir_unconstrained'] if st['ifir_unconstrained'] is not False else 'unstable'
        lines.append(f'| {row["case"]} | {row["profile"]} | {_fmt(n["pid"])} | {_fmt(n["ifir"])} | '
                     f'{_fmt(unc)} | {_fmt(row["improvement_pct"], 1)} | '
                     + ' / '.join('—' if st[c] is None else ('yes' if st[c] else 'NO') for c in NAMES)
                     + f' | {_fmt(paper.get("pid"))} | {_fmt(paper.get("ifir"))} | '
                     f'{_fmt(paper.get("improvement_pct"), 1)} |')
    lines += ['', *torque_lines(res)]
    lines += ['', *prediction_lines(res, setup), '', *comparison_notes(res), '', '## Controllers', '',
              '| controller | training [s] | solver | certified passive | min eig F (grid) | bound on [0, π] |',
              '|---|---|---|---|---|---|']
    for name, spec in outcome.specs.items():
        p = spec.passivity
        lines.append(f'| {name} | {_fmt(spec.training.get("seconds"), 2)} | {spec.training.get("solver")} | '
                     f'{"yes" if p.get("certified") else "NO"} | {_fmt(p.get("min_eig_F"), 6)} | '
                     f'{_fmt(p.get("bound"), 6)} |')
    lines += ['', margin_line(outcome.training)]
    data = outcome.data
    lines += ['', '## Probing data', '',
              f'{data.u.shape[0]} samples at {1 / data.ts:g} Hz ({data.u.shape[0] * data.ts:.0f} s), '
              f'{data.u.shape[1]} channel(s), {len(data.segments) if data.segments is not None else 1} '
              f'segment(s); excitation {exp_band(data)}. The estimated open-loop response is in '
              '`open_loop.png`.', '', '## Figures', '']
    lines += [f'![{name}]({name})' for name in figures]
    if exp['notes']:
        lines += ['', '## Choices in the simulated setup', ''] + [f'- {n}' for n in exp['notes']]
    lines += ['', f'Wall time: {outcome.wall.get("total", 0):.1f} s (probe + training '
                  f'{outcome.wall.get("probe_and_train", 0):.1f} s).', '']
    with open(os.path.join(out_dir, 'report.md'), 'w') as f:
        f.write('\n'.join(lines))
    return res


def torque_lines(res):
    """The torque each controller asked for, per row (`evaluation.Run.torque`)."""
    lines = ['The torque the controllers commanded (the commanded joints, the whole run, sampled at '
             '200 Hz): RMS about its mean [Nm] and RMS rate [Nm/s].', '',
             '| case | profile | ' + ' | '.join(f'{c} RMS | {c} rate RMS' for c in NAMES) + ' |',
             '|' + '---|' * (2 + 2 * len(NAMES))]
    for row in res['rows']:
        rms, rate = row.get('torque_rms') or {}, row.get('torque_rate_rms') or {}
        lines.append(f'| {row["case"]} | {row["profile"]} | '
                     + ' | '.join(f'{_fmt(rms.get(c))} | {_fmt(rate.get(c), 1)}' for c in NAMES) + ' |')
    return lines


def margin_line(training):
    """Theorem 1's margin the passive iFIR was held to, from the training report (per axis for
    per-axis SISO designs)."""
    if 'per_axis' in training:
        return "Theorem 1's margin, per axis: " + '; '.join(
            f'{"xyz"[i]}: {_margin_text(r["eps"])}' for i, r in enumerate(training['per_axis'])) + '.'
    return f"Theorem 1's margin: {_margin_text(training['eps'])}."


def _margin_text(eps):
    text = f'ε = {eps["value"]:.4g} (`passivity.eps_rule: {eps["rule"]}`'
    if 'candidates' in eps:
        text += (f', the lowest predicted {eps.get("profile", "step")} NRMSE of '
                 f'{len(eps["candidates"])} candidates')
    if 'fallback' in eps:
        text += f', fallback: {eps["fallback"]}'
    if eps.get('band'):
        band = eps['band']
        edge = 'none' if band['edge_rad_s'] is None else f'{band["edge_rad_s"]:.3g} rad/s'
        text += f'; excited band edge {edge}, from the {band["source"]}'
    text += ')'
    if 'margin_eigenvalues' in eps:
        text += (", held as F(θ) ⪰ f (Kp + Kp′) of the VRFT PID, eigenvalues "
                 + ' / '.join(f'{v:.4g}' for v in eps['margin_eigenvalues']))
    return text


def plant_line(setup):
    """The simulated plant as it ran: the ``plant`` choice applied to the bridge parameters."""
    v = plant_values(setup.bridge)
    origin = {'ideal': 'every effect off', 'custom': 'every value from its bridge parameter',
              'calibrated': f'values of `{v["plant_file"] or os.path.join("config", PLANT_FILE)}`'}
    k7 = v['joint_stiffness'][6]
    bandwidth, dq_filter = v['torque_bandwidth_hz'], v['dq_filter_hz']
    effects = [f'command delay {v["delay_ticks"]} tick(s)',
               f'torque loop {bandwidth:g} Hz' if bandwidth else 'ideal torque loop',
               f'dq filter {dq_filter:g} Hz' if dq_filter else 'unfiltered dq',
               f'dq noise {v["dq_noise_std"]:g} rad/s',
               'Gaz friction on joint 7, Coulomb on the others' if v['friction'] == 'gaz'
               else 'Coulomb friction',
               f'joint 7 stiffness {k7:g} Nm/rad' if k7 else 'rigid joints']
    exp = setup.exp
    if 'strip' in (exp['train.payload'], exp['eval.payload']):
        effects.insert(0, f'plate {v["strip_width"]:g} m wide x {v["strip_thickness"] * 1e3:g} mm, '
                          f'damping ratio {v["strip_damping_ratio"]:g}, clamped at its {v["strip_mount"]}')
    return f'Simulated plant: `{v["plant"]}` ({origin[v["plant"]]}): ' + '; '.join(effects) + '.'


CHANNEL_MODEL_TEXT = (
    'A plant model of the probe record (`core/prediction/channel.py`): a first-order ARX model corrected to '
    'the frequency response at the probe\'s lines where each segment holds two periods in steady '
    'state, a rigid impedance (M s + D) e^{sT} fitted to the lines where it holds one, the ARX model '
    'with a Coulomb term where it holds less. It runs in closed loop at 1 kHz with each trained '
    'controller at its own rate on the same references.')
ARM_MODEL_TEXT = (
    'An arm model of the probe\'s joint record (`core/prediction/arm_model.py`): the joint-space mass matrix at '
    'the probe\'s pose, each joint\'s viscous and Coulomb friction and the torque path\'s delay, '
    'identified by least squares on the filtered inverse dynamics. It runs at 1 kHz under each '
    'trained controller at its own rate with the controller node\'s Cartesian law (J_v^T u plus the '
    'pose task), the friction set-valued so that a joint sticks until its torque breaks away, from '
    'the evaluation\'s start pose, on the same references.')


def prediction_lines(res, setup):
    """The NRMSE the trainer predicted from the probe data beside what the simulation measured."""
    arm = res.get('prediction_model') == 'arm'
    lines = ['## Predicted before the evaluation (from the probe data alone)', '',
             (ARM_MODEL_TEXT if arm else CHANNEL_MODEL_TEXT) + changed_load_caveat(setup, arm) +
             (f' The channel model predicts this Cartesian record: {res["prediction_fallback"]}.'
              if res.get('prediction_fallback') else ''), '',
             *band_lines(res),
             '| profile | PID predicted | PID measured | iFIR predicted | iFIR measured | '
             'iFIR unconstrained predicted | measured |', '|' + '---|' * 7]
    warnings = []
    for row in res['rows']:
        pr, n = row.get('predicted', {}), row['nrmse']
        mark = EXTRAPOLATED_MARK if (row.get('prediction_band') or {}).get('extrapolated') else ''

        def cell(c):
            if c not in pr or (pr[c] is None and n[c] is None):
                return '—'
            return 'unstable' if pr[c] is None else _fmt(pr[c]) + mark
        lines.append(f'| {row["profile"]} | {cell("pid")} | {_fmt(n["pid"])} | {cell("ifir")} | '
                     f'{_fmt(n["ifir"])} | {cell("ifir_unconstrained")} | {_fmt(n["ifir_unconstrained"])} |')
        if pr.get('pid') is not None and n['ifir'] is not None and (pr.get('ifir') is None
                                                                   or pr['ifir'] > pr['pid']):
            warnings.append(f'**Warning:** the passive iFIR was predicted to lose to the PID on '
                            f'`{row["profile"]}`.')
    return lines + ([''] + warnings if warnings else [])


# Marks a predicted value whose loop band lies outside the band the record excites.
EXTRAPOLATED_MARK = ' (extrapolated)'


def band_lines(res):
    """The band the prediction's model was identified on, against the loop's band ([] when the
    results carry none)."""
    band = next((row['prediction_band'] for row in res['rows'] if row.get('prediction_band')), None)
    if band is None:
        return []
    return [band_text(band) + (' Each predicted value below is therefore marked extrapolated.'
                               if band['extrapolated'] else ''), '']


def band_text(band):
    """One sentence: the record's excited band, where it was read, and whether the loop's band
    (``prediction.loop_band``) lies inside it."""
    source = ("its excitation metadata's lines" if band['source'] == 'metadata'
              else "its input's spectrum against the noise floor")
    loop = f"the loop's band (twice M_r's fastest pole) reaches {band['loop_band_rad_s']:.3g} rad/s"
    if band['edge_rad_s'] is None:
        return f'The record shows no excited band ({source}); {loop}, so the model extrapolates there.'
    where = 'inside it' if not band['extrapolated'] else 'beyond it: the model extrapolates there'
    return (f"The model was identified on the record's excited band, up to {band['edge_rad_s']:.3g} rad/s "
            f'(from {source}); {loop}, {where}.')


def changed_load_caveat(setup, arm=False):
    """A sentence when the evaluation's load or pose is not the probed one, else ''.

    The arm model runs from the evaluation's pose, so a new pose with the probed load changes its
    kinematics but keeps the probed pose's mass matrix; any other change it cannot foresee.
    """
    train, evaluated = setup.phase('train'), setup.phase('eval')
    if train == evaluated:
        return ''
    head = f' The probe ran with {_phase_text(train)} and the evaluation with {_phase_text(evaluated)}: '
    same_load = all(train[k] == evaluated[k] for k in ('payload', 'strip_length'))
    if arm and same_load:
        return head + ('the arm model runs from the evaluation\'s pose, with the mass matrix and '
                       'friction of the probed one.')
    return head + 'the prediction is that of the probed plant, so it cannot foresee the change.'



def _phase_text(phase):
    load = (f'the {phase["strip_length"] * 100:g} cm strip' if phase['payload'] == 'strip'
            else f'payload `{phase["payload"]}`')
    return f'{load} at pose `{phase["pose"]}`'


def exp_band(data):
    meta = data.meta
    exc = meta.get('excitation', {})
    if 'w_min' in exc:
        design = exc.get('design', 'paper')
        spacing = 'log-spaced harmonic lines' if design == 'broadband' else 'sines'
        return (f'design `{design}`, {exc.get("n_sines", "?")} {spacing} in '
                f'[{exc["w_min"]:g}, {exc["w_max"]:g}] rad/s')
    return 'see probe.npz meta'


# A gain with the paper's sign but under this fraction of the paper's is called out too.
SMALL_GAIN_FRACTION = 0.5


def comparison_notes(res):
    """Plain statements where the simulation's sign or ordering differs from the paper's, or its
    gain is under half the paper's."""
    notes = []
    for row in res['rows']:
        paper, imp = row.get('paper'), row['improvement_pct']
        if paper and paper.get('improvement_pct') is not None and imp is not None:
            theirs = paper['improvement_pct']
            if np.sign(imp) != np.sign(theirs):
                notes.append(f'- **Differs from the paper** ({row["case"]}, {row["profile"]}): the simulation '
                             f'gives {imp:+.1f} % where the paper reports {theirs:+.1f} %; '
                             'see the time responses, F(θ) and the open-loop estimate below.')
            elif abs(imp) < SMALL_GAIN_FRACTION * abs(theirs):
                notes.append(f'- **Smaller gain than the paper\'s** ({row["case"]}, {row["profile"]}): the '
                             f'simulation gives {imp:+.1f} % where the paper reports {theirs:+.1f} %, under half '
                             "of it; the README's results section gives what was measured about it.")
        if row['stable'].get('ifir_unconstrained') is True and paper and paper.get('ifir_unconstrained'):
            notes.append(f'- **Differs from the paper** ({row["case"]}): the unconstrained iFIR stayed stable '
                         f'here; the paper reports "{paper["ifir_unconstrained"]}".')
        for c in ('pid', 'ifir'):
            if row['stable'].get(c) is False:
                notes.append(f'- {c} was unstable on {row["profile"]} (velocity-limit abort).')
    return notes or ['Signs and orderings agree with the paper for every row above, each gain at least half '
                     "the paper's."]


def write_figures(outcome, out_dir):
    """All PNGs of the report; returns their file names."""
    names = []
    setup = outcome.setup
    joint = setup.exp['space'] == 'joint'
    unit = 'rad/s' if joint else 'm/s'
    channels = None if joint else ['$v_x$ [m/s]', '$v_y$ [m/s]', '$v_z$ [m/s]']
    # The first channel, the one the Bode and open-loop figures show, by its joint or axis name.
    first = setup.controller['joints'][0] if joint else '$v_x$'
    # Units of F(theta) = H + H^*: the controller's gain from velocity error to torque or force.
    f_unit = 'N m s/rad' if joint else 'N s/m'
    for profile in [p for p in setup.exp['profiles'] if p != 'bode']:
        runs = [r for r in outcome.runs if r.profile == profile]
        if not runs:
            continue
        name = f'time_{profile}.png'
        plots.time_response_plot(os.path.join(out_dir, name), runs[0].t, runs[0].target,
                                 {r.controller: r.y for r in runs}, f'{setup.name}: {profile} response',
                                 f'velocity [{unit}]', channels)
        names.append(name)
    bode = bode_table(outcome)
    if bode:
        w = np.logspace(np.log10(min(setup.exp['bode.frequencies']) / 2),
                        np.log10(max(setup.exp['bode.frequencies']) * 2), 200)
        model = setup.model
        b, a = model.num, model.den
        _, h = sps.freqs(b, a, worN=w)
        points = {}
        for c, entry in bode.items():
            ok = [i for i, g in enumerate(entry['gain']) if g is not None]
            if ok:
                points[c] = (np.array(entry['w'])[ok], np.array([entry['gain'][i][0] for i in ok]),
                             np.array([entry['phase'][i][0] for i in ok]))
        plots.bode_points_plot(os.path.join(out_dir, 'bode.png'), w, h, points,
                               f'{setup.name}: sampled closed-loop Bode points, {first}')
        names.append('bode.png')
    curves = {}
    for c, spec in outcome.specs.items():
        H = np.asarray(spec.H) if spec.kind == 'ifir' else np.stack(
            [np.asarray(spec.kp) + np.asarray(spec.kd) / spec.ts, -np.asarray(spec.kd) / spec.ts])
        theta, F = fir_hermitian(H, 4096)[:2]
        curves[c] = (theta / spec.ts, np.linalg.eigvalsh(F)[:, 0] if F.ndim == 3 else F)
    plots.passivity_plot(os.path.join(out_dir, 'passivity.png'), curves,
                         f'{setup.name}: passivity, $\\lambda_{{min}} F(\\theta)$',
                         eps=setup.trainer.training.passivity.eps, unit=f_unit)
    names.append('passivity.png')
    ws, resp = open_loop_estimate(outcome)
    if not ws.size:
        return names
    wm = np.logspace(np.log10(ws.min() / 3), np.log10(ws.max() * 10), 200)
    _, hm = sps.freqs(setup.model.num, setup.model.den, worN=wm)
    plots.open_loop_plot(os.path.join(out_dir, 'open_loop.png'), ws, resp, wm, hm,
                         f'{setup.name}: open-loop estimate from probing data, {first}',
                         plant_unit='rad/s per N m' if joint else 'm/s per N')
    names.append('open_loop.png')
    return names
