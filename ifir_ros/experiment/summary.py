"""The combined table of all experiments (results/README.md), beside the paper's Tables I and II.

A run of ``ifir_experiment all`` also writes ``summary.json`` (its ``--set`` overrides). When the output
folder holds ``variants/<name>/`` from earlier runs with other settings (``make reproduce`` writes the
ideal plant and the paper's probe design there), their rows stand beside this run's in one more table.

The headline table gives the PID, row by row, the probe design that serves it best: this run's, or
that of a variant which changes only ``probe.design`` (`_probe_variants`), with the other beside it.
That choice reads the evaluation, so it is made for the baseline only, where it can only make the
comparison harder for the iFIR; the iFIR keeps the design its experiment file declares, with the
other design's figure beside it too.
"""
import json
import os

PROBE_DESIGN = 'probe.design='


def _fmt(x, digits=3):
    if x is None:
        return '—'
    return x if isinstance(x, str) else f'{x:.{digits}f}'


def _pid_ifir(row):
    return f'{_fmt(_shown(row, "pid"))} / {_fmt(_shown(row, "ifir"))} ({_fmt(row["improvement_pct"], 1)} %)'


def _variants(out_dir):
    """[(name, overrides, {experiment: results dict})] of the runs under ``out_dir/variants``."""
    root = os.path.join(out_dir, 'variants')
    found = []
    for name in sorted(os.listdir(root)) if os.path.isdir(root) else ():
        folder = os.path.join(root, name)
        try:
            with open(os.path.join(folder, 'summary.json')) as f:
                overrides = json.load(f)['overrides']
        except (OSError, ValueError, KeyError):
            continue
        results = {}
        for exp in sorted(os.listdir(folder)):
            path = os.path.join(folder, exp, 'results.json')
            if os.path.isfile(path):
                with open(path) as f:
                    results[exp] = json.load(f)
        found.append((name, overrides, results))
    return found


def _variant_table(results, variants):
    """Rows of this run beside the same rows of each variant run, and the paper's."""
    head = '| experiment | case | profile | this run: PID / iFIR (improvement) | ' + ' | '.join(
        f'`{name}`' for name, _, _ in variants) + ' | paper |'
    lines = [head, '|' + '---|' * (5 + len(variants))]
    for res in results:
        name = res['experiment']
        for i, row in enumerate(res['rows']):
            cells = []
            for _, _, other in variants:
                rows = other.get(name, {}).get('rows', [])
                cells.append(_pid_ifir(rows[i]) if i < len(rows) else '—')
            paper = row.get('paper', {})
            paper_cell = (f'{_fmt(paper.get("pid"))} / {_fmt(paper.get("ifir"))} '
                          f'({_fmt(paper.get("improvement_pct"), 1)} %)') if paper else '—'
            lines.append(f'| {name} | {row["case"]} | {row["profile"]} | {_pid_ifir(row)} | '
                         + ' | '.join(cells) + f' | {paper_cell} |')
    return lines


def _probe_variants(variants):
    """{design: results by experiment} of the variants whose one override is ``probe.design``."""
    return {ov[0][len(PROBE_DESIGN):]: results for _, ov, results in variants
            if len(ov) == 1 and ov[0].startswith(PROBE_DESIGN)}


def _shown(row, name):
    """A controller's NRMSE in a row, 'unstable' when its run aborted."""
    return 'unstable' if row['stable'].get(name) is False else row['nrmse'].get(name)


def _headline_pid(res, i, row, designs):
    """(row the headline's PID comes from, its design, the other designs' PID cells) for row i."""
    own = res.get('probe_design', '—')
    candidates = [(own, row)]
    for design, results in designs.items():
        rows = results.get(res['experiment'], {}).get('rows', [])
        if design != own and i < len(rows):
            candidates.append((design, rows[i]))
    tracked = [(r['nrmse']['pid'], d, r) for d, r in candidates
               if r['stable'].get('pid') and r['nrmse'].get('pid') is not None]
    _, best_design, best = min(tracked, key=lambda t: t[0]) if tracked else (None, own, row)
    others = [f'{_fmt(_shown(r, "pid"))} ({d})' for d, r in candidates if d != best_design]
    return best, best_design, others


def _other_ifir(res, i, designs):
    """The iFIR's cells for row i under the other probe designs."""
    own = res.get('probe_design')
    cells = []
    for design, results in designs.items():
        rows = results.get(res['experiment'], {}).get('rows', [])
        if design != own and i < len(rows):
            cells.append(f'{_fmt(_shown(rows[i], "ifir"))} ({design})')
    return cells


def _torque_cell(row, name, digits=1):
    rate = (row.get('torque_rate_rms') or {}).get(name)
    return _fmt(rate, digits)


def _headline(results, designs):
    """The table's lines: the PID on its best probe design per row, the iFIR on its own."""
    lines = ['| experiment | case | profile | PID (its best probe) | PID probe | PID, other probe | '
             'iFIR | iFIR, other probe | iFIR unconstrained | improvement % | torque rate RMS PID / '
             'iFIR [Nm/s] | paper PID | paper iFIR | paper improvement % |', '|' + '---|' * 14]
    for res in results:
        name = res['experiment']
        for i, row in enumerate(res['rows']):
            pid_row, design, others = _headline_pid(res, i, row, designs)
            pid, ifir = _shown(pid_row, 'pid'), _shown(row, 'ifir')
            improvement = (100.0 * (pid - ifir) / pid if not isinstance(pid, str) and pid
                           and not isinstance(ifir, str) and ifir is not None else None)
            paper = row.get('paper', {})
            lines.append(
                f'| [{name}]({name}/report.md) | {row["case"]} | {row["profile"]} | {_fmt(pid)} | '
                f'{design} | {", ".join(others) or "—"} | {_fmt(ifir)} | '
                f'{", ".join(_other_ifir(res, i, designs)) or "—"} | '
                f'{_fmt(_shown(row, "ifir_unconstrained"))} | {_fmt(improvement, 1)} | '
                f'{_torque_cell(pid_row, "pid")} / {_torque_cell(row, "ifir")} | '
                f'{_fmt(paper.get("pid"))} | {_fmt(paper.get("ifir"))} | '
                f'{_fmt(paper.get("improvement_pct"), 1)} |')
    return lines


def _sign_count(results, designs):
    """(rows where the headline's improvement has the paper's sign, rows with a paper figure)."""
    kept = total = 0
    for res in results:
        for i, row in enumerate(res['rows']):
            paper = (row.get('paper') or {}).get('improvement_pct')
            if paper is None:
                continue
            total += 1
            pid_row, _, _ = _headline_pid(res, i, row, designs)
            pid, ifir = _shown(pid_row, 'pid'), _shown(row, 'ifir')
            if not isinstance(pid, str) and not isinstance(ifir, str) and None not in (pid, ifir):
                kept += int((pid - ifir) * paper > 0)
    return kept, total


def write_summary(results, out_dir, seconds, overrides=()):
    """Write out_dir/README.md and summary.json from the results dicts of several experiments.

    Parameters
    ----------
    results : list of dict
        The ``results.json`` objects of this run, in table order.
    out_dir : str
    seconds : float
        Wall time of the run.
    overrides : sequence of str
        The run's ``--set`` arguments, recorded so that a later run can show this one as a variant.

    Returns
    -------
    str
        The path of README.md.
    """
    variants = _variants(out_dir)
    designs = _probe_variants(variants)
    kept, total = _sign_count(results, designs)
    lines = ['# Reproduction of Tables I and II in simulation', '',
             'Generated by `make reproduce` (`ifir_experiment all --out results`). Every number below is '
             'what the simulation gave; the paper\'s numbers (measured on a real FR3) stand beside them. '
             'Each experiment has its own report with figures: follow the links.', '',
             'The PID gets, row by row, the probe design that serves it best'
             + (f' ({" or ".join(sorted(designs))} beside this run\'s)' if designs else
                ' (no run with another design is here: this run\'s)')
             + ', the other beside it; the iFIR keeps the design its experiment file declares. '
             'Improvement is against that PID. The torque rate RMS is of the commanded joints\' torque '
             'over the whole run, sampled at 200 Hz. '
             f'The passive iFIR has the paper\'s sign on {kept} of its {total} entries.', '']
    lines += _headline(results, designs)
    lines += ['', '| experiment | controller | training [s] | certified passive | bound on min eig F |',
              '|---|---|---|---|---|']
    for res in results:
        for c, p in res['passivity'].items():
            lines.append(f'| {res["experiment"]} | {c} | {_fmt(res["training_seconds"].get(c), 2)} | '
                         f'{"yes" if p["certified"] else "NO"} | {_fmt(p.get("bound"), 6)} |')
    if overrides:
        lines += ['', 'Settings changed from the experiment files: '
                  + ', '.join(f'`--set {o}`' for o in overrides) + '.']
    if variants:
        lines += ['', '## The same experiments with other settings', '',
                  'Each column is one run of `ifir_experiment all` with the settings named below, from '
                  'the same code; its reports are under `variants/<name>/`.', '']
        lines += [f'- `{name}`: ' + (', '.join(f'`--set {o}`' for o in ov) or 'the experiment files as they are')
                  for name, ov, _ in variants]
        lines += [''] + _variant_table(results, variants)
    lines += ['', f'Total wall time: {seconds:.0f} s.', '']
    path = os.path.join(out_dir, 'README.md')
    os.makedirs(out_dir, exist_ok=True)
    with open(os.path.join(out_dir, 'summary.json'), 'w') as f:
        json.dump({'overrides': list(overrides), 'experiments': [r['experiment'] for r in results],
                   'seconds': round(seconds, 1)}, f, indent=2)
    with open(path, 'w') as f:
        f.write('\n'.join(lines))
    return path
