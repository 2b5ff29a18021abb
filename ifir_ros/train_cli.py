"""``ifir_train --data DATA [--data DATA ...] --config EXPERIMENT.yaml --out OUT_DIR`` (docs/interfaces.md).

Several ``--data`` records (payloads, poses) train one controller on the sum of their VRFT costs,
each record one equal share (``core/training/records.py``).

Exit 0 on success; on bad input (data, configuration, ``--out``) exit 2 with one line on stderr naming
the offending field; exit 1 with one line when the synthesis itself fails (no certified controller)
or memory runs out.
"""
import argparse
import sys

from ifir_ros.core.errors import IfirError, InputError
from ifir_ros.formats.probe_bag import read_record
from ifir_ros.params.nodes import load_trainer_config
from ifir_ros.core.training.pipeline import train_checked
from ifir_ros.core.training.limits import check_record, check_training_inputs, named_by
from ifir_ros.formats.output_set import check_out_dir, write_outputs


def build_parser():
    p = argparse.ArgumentParser(prog='ifir_train', description='Train passive iFIR (and baseline) '
                                'velocity controllers from probe data by VRFT with certified passivity.')
    p.add_argument('--data', required=True, action='append',
                   help='probe data: .npz or rosbag2 directory; repeat it to train one controller '
                        'on several records (each an equal share of the cost)')
    p.add_argument('--config', required=True, help='experiment parameter YAML (trainer section)')
    p.add_argument('--out', required=True, help='output directory for the controller files')
    p.add_argument('--quiet', action='store_true', help='no progress output')
    return p


def main(argv=None):
    args = build_parser().parse_args(argv)
    progress = None if args.quiet else (lambda line: print(f'[ifir_train] {line}', flush=True))
    try:
        check_out_dir(args.out)
        options = load_trainer_config(args.config).training
        records = [read_record(path) for path in args.data]
        # A record too short or too large is named as such first, then what is wrong inside one.
        for check in (lambda record: check_training_inputs(record, options), check_record):
            for path, record in zip(args.data, records):
                named_by(path if len(records) > 1 else None, check, record)
        result = train_checked(records, options, progress=progress)
        paths = write_outputs(result, args.out)
    except InputError as exc:
        print(f'ifir_train: error: {exc}', file=sys.stderr)
        return 2
    except IfirError as exc:  # a solver failure or no certified controller: not the input's fault
        print(f'ifir_train: training failed: {exc}', file=sys.stderr)
        return 1
    except MemoryError:
        # Sizes are bounded before allocation (core/training/limits.py, formats/probe_file.py); this
        # is the last line of defence on a machine with less free memory than the bounds assume.
        print('ifir_train: training failed: out of memory', file=sys.stderr)
        return 1
    if progress:
        for name, path in paths.items():
            progress(f'wrote {path}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
