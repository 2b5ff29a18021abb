"""``ifir_experiment NAME_OR_YAML [--out DIR] [--ros]`` (docs/interfaces.md); ``all`` runs every experiment.

Runs probe -> train -> evaluate and writes DIR/report.md, the figures and DIR/results.json. With
``all``, DIR/<name>/ per experiment and the combined table DIR/README.md.
"""
import argparse
import os
import sys
import time

import yaml

from ifir_ros.core.errors import IfirError, InputError


def build_parser():
    p = argparse.ArgumentParser(prog='ifir_experiment', description='Reproduce an experiment of the paper '
                                "(Tables I and II) in simulation: probe, train, evaluate, report.")
    p.add_argument('experiment', help="experiment name in config/ (e.g. joint_nominal), a YAML path, or 'all'")
    p.add_argument('--out', default=None, help='output directory (default results/NAME)')
    p.add_argument('--ros', action='store_true', help='run the evaluation through the ROS graph (lockstep)')
    p.add_argument('--set', action='append', default=[], metavar='SECTION.NAME=VALUE',
                   help='override one parameter, e.g. trainer.passivity.eps=3.0 (YAML value; repeatable)')
    p.add_argument('--quiet', action='store_true', help='no progress output')
    return p


def parse_overrides(items):
    """``section.name=value`` strings -> (section, name, value) with YAML-typed values."""
    out = []
    for item in items:
        key, sep, text = item.partition('=')
        section, dot, name = key.partition('.')
        if not sep or not dot or not name:
            raise InputError('--set', f'expected SECTION.NAME=VALUE, got {item!r}')
        try:
            value = yaml.safe_load(text)
        except yaml.YAMLError:
            raise InputError('--set', f'{item!r}: the value is not valid YAML') from None
        out.append((section, name, value))
    return out


def run_one(name, out_dir, use_ros, say, cache=None, overrides=()):
    from ifir_ros.experiment.report import write_report
    from ifir_ros.experiment.run import run_experiment
    from ifir_ros.experiment.setup_config import load_setup
    setup = load_setup(name, overrides)
    say(f'== {setup.name}: {setup.exp["title"]}')
    if use_ros:
        from ifir_ros.experiment.ros_runner import run_experiment_ros
        outcome = run_experiment_ros(setup, out_dir, say=say, cache=cache)
    else:
        outcome = run_experiment(setup, out_dir, say=say, cache=cache)
    res = write_report(outcome, out_dir)
    say(f'wrote {os.path.join(out_dir, "report.md")} ({outcome.wall["total"]:.1f} s)')
    return res


def main(argv=None):
    from ifir_ros.experiment.progress import make_say
    args = build_parser().parse_args(argv)
    say = make_say('ifir_experiment', quiet=args.quiet)
    try:
        overrides = parse_overrides(args.set)
        if args.experiment == 'all':
            from ifir_ros.experiment.config import experiment_names
            from ifir_ros.experiment.summary import write_summary
            out = args.out or 'results'
            cache, results, t0 = {}, [], time.perf_counter()
            names = experiment_names()
            for i, name in enumerate(names):
                say(f'[{i + 1}/{len(names)}] {name}')
                results.append(run_one(name, os.path.join(out, name), args.ros, say, cache, overrides))
            path = write_summary(results, out, time.perf_counter() - t0, overrides=args.set)
            say(f'wrote {path}')
        else:
            name = args.experiment
            out = args.out or os.path.join('results', os.path.splitext(os.path.basename(name))[0])
            run_one(name, out, args.ros, say, overrides=overrides)
    except InputError as exc:
        print(f'ifir_experiment: error: {exc}', file=sys.stderr)
        return 2
    except IfirError as exc:
        print(f'ifir_experiment: failed: {exc}', file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
