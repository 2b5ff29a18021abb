"""One-at-a-time sensitivity of the iFIR-vs-PID sign to each calibrated plant value.

Usage: ``python bench/sensitivity.py [EXPERIMENT ...] [--params a,b] [--save DIR]`` (default
``joint_nominal``). Runs the experiment with the calibrated plant (the baseline), then once per end of
each value's documented range in ``config/plant/calibrated.yaml`` (``plant.ranges``), every other
value kept: a categorical range (``friction``, ``strip_mount``) gives the alternatives to the
calibrated choice, and the per-joint lists (``joint_stiffness``, ``transmission_damping``) take the
range ends at joint 7 (index 6). A range end equal to the calibrated value is the baseline and is not
re-run. Each variant is a copy of the plant file with that one value changed, selected by
``--set bridge.plant_file=...``; probe, trainer and evaluation are the experiment's own, untouched.
Experiments given together share probe and training per variant (the experiment runner's cache).
Prints, per experiment, one table (parameter, value, PID and iFIR NRMSE per non-Bode profile,
improvement, whether the sign of the improvement equals the baseline's), the wall time and the
machine's state; ``--save DIR`` also writes ``DIR/sensitivity_<experiment>.txt``.
"""
import argparse
import copy
import os
import platform
import sys
import tempfile
import time

os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')
os.environ.setdefault('MPLBACKEND', 'Agg')
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..'))

import yaml  # noqa: E402

from ifir_ros.core.errors import IfirError  # noqa: E402
from ifir_ros.experiment.results import summary_rows  # noqa: E402
from ifir_ros.experiment.run import run_experiment  # noqa: E402
from ifir_ros.experiment.setup_config import load_setup  # noqa: E402
from ifir_ros.formats.plant_file import default_plant_path  # noqa: E402

JOINT = 6   # the per-joint lists are varied at joint 7 (0-based index 6)


def load_plant_document(path=''):
    """The whole plant file (``''``: the shipped ``config/plant/calibrated.yaml``) as a dict."""
    with open(path or default_plant_path()) as f:
        return yaml.safe_load(f)


def variants(values, ranges, only=None):
    """(parameter, label, new value) for each range end of each calibrated value.

    Parameters
    ----------
    values, ranges : dict
        ``plant.values`` and ``plant.ranges`` of the plant file.
    only : sequence of str, optional
        Parameters to vary (default: every one with a range).

    Returns
    -------
    list of tuple
        ``new value`` is the full value to write (the whole 7-list for per-joint parameters), or
        None when the range end equals the calibrated value (the baseline run stands for it).
    """
    out = []
    for name, ends in ranges.items():
        if only and name not in only:
            continue
        calibrated = values[name]
        if isinstance(calibrated, list):            # per joint: joint 7's entry
            for end in ends:
                new = list(calibrated)
                new[JOINT] = type(calibrated[JOINT])(end)
                out.append((name, f'[{JOINT}]={end:g}', None if new == calibrated else new))
        elif all(isinstance(e, str) for e in ends):  # categorical: the alternatives
            out.extend((name, e, e) for e in ends if e != calibrated)
        else:
            for end in ends:
                out.append((name, f'{end:g}', None if end == calibrated else type(calibrated)(end)))
    return out


def write_variant(document, name, value, folder):
    """A copy of the plant file with ``plant.values[name] = value``, in ``folder``; returns its path."""
    doc = copy.deepcopy(document)
    doc['plant']['values'][name] = value
    path = os.path.join(folder, f'plant_{len(os.listdir(folder)):02d}_{name}.yaml')
    with open(path, 'w') as f:
        yaml.safe_dump(doc, f, sort_keys=False)
    return path


def run_case(experiment, overrides, out_dir, cache):
    """Run one experiment quietly; returns ({profile: (pid, ifir, improvement)}, error line, seconds).

    An unstable evaluation gives None for that NRMSE; an exception gives its one-line message.
    """
    t0 = time.perf_counter()
    try:
        setup = load_setup(experiment, overrides)
        if setup.bridge['plant'] != 'calibrated':
            raise IfirError(f"bridge.plant is {setup.bridge['plant']!r}, not 'calibrated'")
        outcome = run_experiment(setup, out_dir, say=lambda line: None, cache=cache)
    except Exception as exc:  # noqa: BLE001 -- recorded in the table, as the run gave it
        line = (str(exc).strip().splitlines() or [''])[0]
        return {}, f'{type(exc).__name__}: {line}', time.perf_counter() - t0
    rows = {}
    for row in summary_rows(outcome):
        n, stable = row['nrmse'], row['stable']
        rows[row['profile']] = (n['pid'] if stable['pid'] else f'unstable', n['ifir'] if stable['ifir']
                                else 'unstable', row['improvement_pct'])
    unstable = [f'{r.controller} {r.profile}{"" if r.w is None else f" w={r.w:g}"}: {r.error}'
                for r in outcome.runs if not r.stable]
    return rows, ('; '.join(unstable) or None), time.perf_counter() - t0


def sign(result):
    """'+' if the iFIR beats the PID, '-' if it loses, None if either is missing."""
    _, _, imp = result
    return None if imp is None else ('+' if imp > 0 else '-')


def fmt(x, spec='.4f'):
    """A number in ``spec``, or the text it is (e.g. 'unstable'), or '-'."""
    if x is None:
        return '-'
    return format(x, spec) if isinstance(x, float) else str(x)


def table(experiment, records):
    """The text table of one experiment: one line per (run, non-Bode profile)."""
    base = records[0]['rows']
    head = f'{"parameter":<22} {"value":<14} {"profile":<9} {"PID":>8} {"iFIR":>8} {"impr %":>8}  ' \
           f'{"sign":<4} {"same":<5} {"s":>6}  note'
    lines = [f'## {experiment}', head, '-' * len(head)]
    for rec in records:
        profiles = rec['rows'] or {p: (None, None, None) for p in (base or {'step': None})}
        for profile, res in profiles.items():
            s, b = sign(res), (sign(base[profile]) if profile in base else None)
            same = '-' if s is None or b is None else ('yes' if s == b else 'NO')
            lines.append(f'{rec["param"]:<22} {rec["label"]:<14} {profile:<9} {fmt(res[0]):>8} '
                         f'{fmt(res[1]):>8} {fmt(res[2], "+.1f"):>8}  {s or "-":<4} {same:<5} '
                         f'{rec["seconds"]:6.0f}  {rec["note"] or ""}')
    return '\n'.join(lines)


def machine_state():
    """One line: CPUs, load averages, Python and BLAS threads."""
    load = ' / '.join(f'{v:.2f}' for v in os.getloadavg())
    return (f'machine: {os.cpu_count()} CPUs ({platform.processor() or platform.machine()}), load average '
            f'1/5/15 min {load}, Python {platform.python_version()}, OPENBLAS_NUM_THREADS='
            f'{os.environ.get("OPENBLAS_NUM_THREADS")}')


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('experiments', nargs='*', default=['joint_nominal'], help='experiment names or YAMLs')
    parser.add_argument('--params', default='', help='comma-separated parameters to vary (default: all)')
    parser.add_argument('--save', default=None, help='also write DIR/sensitivity_<experiment>.txt')
    args = parser.parse_args(argv)
    if args.save:
        os.makedirs(args.save, exist_ok=True)     # before the runs, not after them
    document = load_plant_document()
    values, ranges = document['plant']['values'], document['plant']['ranges']
    only = [p for p in args.params.split(',') if p]
    unknown = sorted(set(only) - set(ranges))
    if unknown:
        parser.error(f'no range for {", ".join(unknown)}; known: {", ".join(ranges)}')
    cases = [('baseline', 'calibrated', None)] + variants(values, ranges, only)
    start_state, t0 = machine_state(), time.perf_counter()
    records = {e: [] for e in args.experiments}
    cache = {}
    with tempfile.TemporaryDirectory(prefix='sensitivity_') as tmp:
        plants = os.path.join(tmp, 'plants')
        os.makedirs(plants)
        for i, (param, label, value) in enumerate(cases):
            if param != 'baseline' and value is None:
                for e in args.experiments:
                    base = records[e][0]
                    records[e].append(dict(param=param, label=label, rows=base['rows'], seconds=0.0,
                                           note='= calibrated value: the baseline run'))
                continue
            overrides = [] if value is None else [
                ('bridge', 'plant_file', write_variant(document, param, value, plants))]
            for e in args.experiments:
                out_dir = os.path.join(tmp, 'runs', f'{i:02d}_{e}')
                rows, note, seconds = run_case(e, overrides, out_dir, cache)
                records[e].append(dict(param=param, label=label, rows=rows, seconds=seconds, note=note))
                print(f'[sensitivity] {e} {param}={label}: {seconds:.0f} s '
                      + ' '.join(f'{p}: pid {fmt(r[0])} ifir {fmt(r[1])}' for p, r in rows.items())
                      + (f' ({note})' if note else ''), file=sys.stderr, flush=True)
    wall = time.perf_counter() - t0
    for e in args.experiments:
        text = '\n'.join([table(e, records[e]), '',
                          f'total wall time: {wall:.0f} s ({len(args.experiments)} experiment(s) in one '
                          'process; "s" is the wall time of each run, probe and training included unless '
                          'shared with an earlier experiment of the same variant)',
                          f'at start: {start_state}', f'at end:   {machine_state()}'])
        print(text + '\n', flush=True)
        if args.save:
            with open(os.path.join(args.save, f'sensitivity_{os.path.basename(e)}.txt'), 'w') as f:
                f.write(text + '\n')


if __name__ == '__main__':
    main()
