"""``ifir_calibrate``: fit the simulated FR3's unknowns to the paper's PID column, and only to it.

Every candidate plant runs the experiment pipeline (probe -> VRFT PID -> evaluate) of the three
joint-space experiments with the PID as the only evaluated controller; the candidate whose worst
joint row is closest to the paper's PID NRMSE wins. The Cartesian experiments are then run once with
the chosen plant as a check. The iFIR column is never evaluated here, so it stays a prediction.

The plant's effects with a published or libfranka figure are fixed at it (:data:`FIXED`); the
unknowns of the paper's wooden plate are searched on a grid that spans their plausible ranges
(:data:`SEARCH`). ``docs/plant.md`` gives each value's range and source.
"""
import argparse
from concurrent.futures import ProcessPoolExecutor
import itertools
import multiprocessing
import os
import sys
import tempfile
import time

import yaml

from ifir_ros.core.errors import IfirError, InputError
from ifir_ros.formats.atomic import atomic_write
from ifir_ros.formats.plant_file import PLANT_KEYS

JOINT_EXPERIMENTS = ('joint_nominal', 'joint_dynamics_change', 'joint_retrained')
CARTESIAN_EXPERIMENTS = ('cartesian_siso_mr1', 'cartesian_mimo_mr1', 'cartesian_mimo_mr2')
TOLERANCE = 0.25

# value, plausible range, source
FIXED = {
    'delay_ticks': (1, (0, 3), 'libfranka: a command acts one or more 1 ms ticks after the state it '
                    'was computed from; 1 extra tick on top of the zero-order hold'),
    'torque_bandwidth_hz': (200.0, (100.0, 1000.0), 'no Franka figure; joint torque loops of '
                            'torque-sensing arms close at a few hundred Hz'),
    'dq_filter_hz': (200.0, (50.0, 500.0), 'no Franka figure (fr3.md: dq is the derivative of the '
                     'measured position, filtered)'),
    'friction': ('gaz', ('coulomb', 'gaz'), 'Gaz et al. 2019, identified Panda joint 7 sigmoid (fr3.md)'),
    'joint_stiffness': ([0.0] * 6 + [5000.0], (2000.0, 15000.0), 'harmonic drive of a wrist joint '
                        'in series with its torque sensor, order 10^3-10^4 Nm/rad (joint 7 only)'),
    'transmission_damping': ([0.0] * 7, (0.0, 1.0), 'none modelled; the discrete integrator damps the '
                             'transmission mode numerically (zeta ~ pi f h)'),
    'strip_mount': ('end', ('end', 'middle'), 'the paper: a long plate carried by joint 7; clamped at '
                    'one end'),
    'strip_damping_ratio': (0.01, (0.005, 0.02), 'wood 0.5-1 % (Wood Handbook), plus air and clamp '
                            'losses'),
}
# Each grid runs from one end of its range to the other, so that the fit cannot stop at the edge of
# the grid inside the range.
SEARCH = {
    'strip_width': ((0.02, 0.05, 0.10, 0.15, 0.20, 0.25, 0.30), (0.02, 0.30),
                    'unknown (paper: "long plate"); a wooden plate on a 3 kg-payload arm: at 3 mm, 0.30 m '
                    'wide weighs 0.65 kg'),
    'strip_thickness': ((0.002, 0.003, 0.004, 0.005, 0.006, 0.008, 0.010), (0.002, 0.010),
                        'unknown; the 100 cm plate\'s first mode is 1.3 Hz at 2 mm, 2.0 Hz at 3 mm (f1 grows '
                        'with the thickness)'),
}


def candidate_values(point):
    """Bridge parameters of one candidate plant: the fixed effects plus the searched unknowns."""
    values = {k: v[0] for k, v in FIXED.items()}
    values.update(point)
    return values


def pid_rows(name, values, cache, work, say):
    """[(experiment, profile, pid NRMSE, paper PID NRMSE)] of one experiment on a candidate plant."""
    from ifir_ros.experiment.results import summary_rows
    from ifir_ros.experiment.run import run_experiment
    from ifir_ros.experiment.setup_config import load_setup
    profiles = list(load_setup(name).exp['paper.profiles'])
    # The paper's PID figures come from the paper's protocol, so the candidates run it too: its
    # ten-line probe, whatever the experiments' default design. Another probe would put its own
    # effect on the VRFT PID into the fitted plant.
    overrides = [('bridge', 'plant', 'custom'), ('probe', 'design', 'paper'),
                 ('experiment', 'controllers', ['pid']), ('experiment', 'profiles', profiles),
                 ('trainer', 'baselines', ['pid'])]
    overrides += [('bridge', k, v) for k, v in values.items()]
    setup = load_setup(name, overrides)
    outcome = run_experiment(setup, os.path.join(work, name), say=lambda line: None, cache=cache)
    rows = []
    for row in summary_rows(outcome):
        paper = (row.get('paper') or {}).get('pid')
        if paper is not None:
            rows.append((name, row['profile'], row['nrmse']['pid'], paper))
    say(rows_text(rows))
    return rows


def rows_text(rows):
    """One log line of PID rows against the paper's."""
    return '  ' + '  '.join(f'{n}/{p}: ' + (f'{v:.3f}' if v is not None else 'unstable') + f' (paper {r:.3f})'
                            for n, p, v, r in rows)


def worst_error(rows):
    """Largest relative deviation |pid / paper - 1| over the rows (inf for an unstable PID)."""
    return max((abs(v / r - 1.0) if v is not None else float('inf')) for _, _, v, r in rows)


def _candidate(point, work):
    """(point, joint rows, worst error) of one grid point; the body of one worker process."""
    cache = {}      # joint_dynamics_change reuses joint_nominal's probe and PID
    work = os.path.join(work, '_'.join(f'{k}={v:g}' for k, v in point.items()))
    rows = [r for name in JOINT_EXPERIMENTS
            for r in pid_rows(name, candidate_values(point), cache, work, lambda line: None)]
    return point, rows, worst_error(rows)


def search(grid, work, say, jobs=1):
    """Evaluate every grid point on the joint rows; returns [(point, rows, worst error)] in grid order.

    The candidates are independent deterministic runs, so ``jobs`` worker processes (spawned, so
    that none inherits another's state) give the same fits as one.
    """
    names = list(grid)
    points = [dict(zip(names, combo)) for combo in itertools.product(*(grid[n] for n in names))]
    fits = []
    context = multiprocessing.get_context('spawn')
    with ProcessPoolExecutor(max_workers=jobs, mp_context=context) as pool:
        for fit in pool.map(_candidate, points, [work] * len(points)):
            fits.append(fit)
            point, rows, error = fit
            say(f'candidate {len(fits)}/{len(points)}: '
                + ', '.join(f'{k}={v:g}' for k, v in point.items()))
            say(rows_text(rows))
            say(f'  worst joint-row deviation {error:.1%}')
    return fits


def plant_document(point, joint_rows, cartesian_rows, fits):
    """The plant file: values, ranges, sources and the fit they come from."""
    values = candidate_values(point)
    table = dict(FIXED, **{k: (point[k],) + v[1:] for k, v in SEARCH.items()})

    def row(r):
        return {'experiment': r[0], 'profile': r[1], 'pid': round(r[2], 4) if r[2] is not None else None,
                'paper_pid': r[3], 'deviation': round(r[2] / r[3] - 1.0, 4) if r[2] is not None else None}
    return {'plant': {
        'values': {k: values[k] for k in PLANT_KEYS if k in values},
        'ranges': {k: list(v[1]) for k, v in table.items()},
        'sources': {k: v[2] for k, v in table.items()},
        'fit': {'target': "the paper's PID NRMSE only (joint rows searched, Cartesian rows checked)",
                'searched': {k: list(v[0]) for k, v in SEARCH.items()},
                'joint': [row(r) for r in joint_rows], 'cartesian': [row(r) for r in cartesian_rows],
                'grid': [{'point': p, 'worst_joint_deviation': round(e, 4)} for p, _, e in fits]},
        'command': 'ifir_calibrate',
    }}


def report_text(doc, seconds):
    """Markdown report of a calibration."""
    plant = doc['plant']
    lines = ['# Plant calibration against the paper\'s PID column', '',
             f'`ifir_calibrate` ({seconds:.0f} s). The iFIR column was not evaluated.', '',
             '| parameter | value | plausible range | source |', '|---|---|---|---|']
    for key, value in plant['values'].items():
        lines.append(f'| {key} | {value} | {plant["ranges"].get(key, "")} | {plant["sources"].get(key, "")} |')
    lines += ['', '| experiment | profile | PID (sim) | PID (paper) | deviation |', '|---|---|---|---|---|']
    for r in plant['fit']['joint'] + plant['fit']['cartesian']:
        dev = f'{r["deviation"]:+.1%}' if r['deviation'] is not None else 'unstable'
        pid = f'{r["pid"]:.3f}' if r['pid'] is not None else '-'
        lines.append(f'| {r["experiment"]} | {r["profile"]} | {pid} | {r["paper_pid"]:.3f} | {dev} |')
    lines += ['', '## Grid (worst joint-row deviation)', '', '| candidate | worst |', '|---|---|']
    for g in plant['fit']['grid']:
        lines.append(f'| {g["point"]} | {g["worst_joint_deviation"]:.1%} |')
    return '\n'.join(lines) + '\n'


def build_parser():
    p = argparse.ArgumentParser(prog='ifir_calibrate', description=__doc__.splitlines()[0])
    p.add_argument('--out', default=os.path.join('config', 'plant', 'calibrated.yaml'),
                   help='plant file to write (default config/plant/calibrated.yaml)')
    p.add_argument('--report', default=os.path.join('results', 'calibration.md'),
                   help='markdown report (default results/calibration.md)')
    p.add_argument('--no-cartesian', action='store_true', help='skip the Cartesian check')
    p.add_argument('--jobs', type=int, default=1, help='candidates run at once, one process each (default 1)')
    return p


def main(argv=None):
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.jobs < 1:
        parser.error(f'--jobs must be at least 1, got {args.jobs}')

    def say(line):
        print(f'[ifir_calibrate] {line}', flush=True)
    t0 = time.perf_counter()
    try:
        with tempfile.TemporaryDirectory(prefix='ifir_calibrate_') as work:
            fits = search({k: v[0] for k, v in SEARCH.items()}, work, say, args.jobs)
            point, joint_rows, error = min(fits, key=lambda f: f[2])
            say(f'chosen: {point} (worst joint-row deviation {error:.1%})')
            cartesian_rows = []
            if not args.no_cartesian:
                cache = {}
                for name in CARTESIAN_EXPERIMENTS:
                    cartesian_rows += pid_rows(name, candidate_values(point), cache, work, say)
        doc = plant_document(point, joint_rows, cartesian_rows, fits)
        for path, text in ((args.out, yaml.safe_dump(doc, sort_keys=False, width=100)),
                           (args.report, report_text(doc, time.perf_counter() - t0))):
            os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
            atomic_write(path, lambda f, text=text: f.write(text.encode()))
            os.chmod(path, 0o644)      # a shipped file, readable like the rest of config/
            say(f'wrote {path}')
    except (InputError, IfirError) as exc:
        print(f'ifir_calibrate: error: {exc}', file=sys.stderr)
        return 2
    return 0


if __name__ == '__main__':
    sys.exit(main())
