"""The plant file and the plant parameters under ``plant: calibrated``, through ``ifir_experiment``:
every bad file or conflicting value is one stderr line naming the field, exit 2, no traceback."""
import contextlib
import io
import os
import subprocess
import sys

import pytest

from ifir_ros.core.errors import InputError
from ifir_ros.experiment_cli import main as experiment_main
from ifir_ros.formats.plant_file import MAX_BYTES, load_plant_values
from ifir_ros.params.nodes import BRIDGE_SCHEMA, plant_values

ENV = dict(os.environ, OPENBLAS_NUM_THREADS='1', MPLBACKEND='Agg')


def _experiment(tmp_path, *sets, process=False):
    """``ifir_experiment joint_nominal --set ...``: (exit code, stderr lines).

    In this process by default (an exception escaping ``main`` fails the test as a traceback
    would); as a process where a regression would block for good (a FIFO) and for the whole route.
    A run that passes the checks would go on to probe for minutes: the process timeout says so.
    """
    argv = ['joint_nominal', '--out', str(tmp_path / 'out')]
    for s in sets:
        argv += ['--set', s]
    if process:
        done = subprocess.run([os.path.join(os.path.dirname(sys.executable), 'ifir_experiment'),
                               *argv], capture_output=True, text=True, timeout=120, env=ENV,
                              stdin=subprocess.DEVNULL)
        code, err = done.returncode, done.stderr
    else:
        buf = io.StringIO()
        with contextlib.redirect_stderr(buf), contextlib.redirect_stdout(io.StringIO()):
            code = experiment_main(argv)
        err = buf.getvalue()
    return code, [line for line in err.splitlines() if line.strip()]


def _refused(tmp_path, setting, field, process=False):
    code, err = _experiment(tmp_path, setting, process=process)
    assert code == 2, (code, err)
    assert len(err) == 1 and 'Traceback' not in err[0], err
    assert err[0].startswith(f'ifir_experiment: error: {field}: '), err
    return err[0]


def test_plant_file_that_is_no_yaml_mapping_is_one_line(tmp_path):
    _refused(tmp_path, 'bridge.plant_file=/etc/passwd', 'plant_file', process=True)


@pytest.mark.parametrize('path', ['/dev/zero', '/tmp', 'fifo'])
def test_plant_file_that_is_no_regular_file_is_refused_unread(tmp_path, path):
    fifo = path == 'fifo'
    if fifo:  # no writer: reading it would block for ever, so it runs as a process with a timeout
        path = tmp_path / 'plant.fifo'
        os.mkfifo(path)
    assert 'not a regular file' in _refused(tmp_path, f'bridge.plant_file={path}', 'plant_file',
                                            process=fifo)


def test_plant_file_too_large_or_not_text_or_missing(tmp_path):
    big = tmp_path / 'big.yaml'
    big.write_text('#' * (MAX_BYTES + 1))
    assert 'bytes' in _refused(tmp_path, f'bridge.plant_file={big}', 'plant_file')
    binary = tmp_path / 'bin.yaml'
    binary.write_bytes(b'\xff\xfe\x00plant')
    _refused(tmp_path, f'bridge.plant_file={binary}', 'plant_file')
    _refused(tmp_path, f'bridge.plant_file={tmp_path / "none.yaml"}', 'plant_file')
    bad = tmp_path / 'bad.yaml'
    bad.write_text('plant: {values: [1, 2\n')
    assert 'YAML' in _refused(tmp_path, f'bridge.plant_file={bad}', 'plant_file')


@pytest.mark.parametrize('text, key', [
    ('{joint_stiffness: [1.0, 2.0]}', 'joint_stiffness'),
    ('{joint_stiffness: [0, 0, 0, 0, 0, 0, -5]}', 'joint_stiffness'),
    ('{transmission_damping: abc}', 'transmission_damping'),
    ('{delay_ticks: -1}', 'delay_ticks'),
    ('{strip_width: 7.0}', 'strip_width'),
    ('{friction: sticky}', 'friction'),
])
def test_bad_value_in_the_plant_file_is_named_as_written_in_the_file(tmp_path, text, key):
    path = tmp_path / 'plant.yaml'
    path.write_text(f'plant:\n  values: {text}\n')
    _refused(tmp_path, f'bridge.plant_file={path}', f'plant_file values.{key}')


@pytest.mark.parametrize('setting, key', [('bridge.strip_width=0.04', 'strip_width'),
                                          ('bridge.strip_thickness=0.004', 'strip_thickness'),
                                          ('bridge.delay_ticks=3', 'delay_ticks')])
def test_a_set_plant_value_the_file_would_replace_is_refused_with_the_way_out(tmp_path, setting, key):
    line = _refused(tmp_path, setting, key)
    assert 'plant: custom' in line


def test_the_rule_on_set_plant_values():
    file = load_plant_values()
    base = {'plant': 'calibrated'}
    # Unset (the schema default) or equal to the file's value: the file's value runs.
    assert plant_values(BRIDGE_SCHEMA.validate(base))['strip_width'] == file['strip_width']
    same = BRIDGE_SCHEMA.validate(dict(base, strip_width=file['strip_width']))
    assert plant_values(same)['strip_width'] == file['strip_width']
    # The experiment files' 30 x 3 mm strip is the schema default: they keep running.
    assert BRIDGE_SCHEMA.defaults()['strip_width'] == 0.030
    assert BRIDGE_SCHEMA.defaults()['strip_thickness'] == 0.003
    # custom: the value as set; ideal: the strip as set.
    for plant in ('custom', 'ideal'):
        assert plant_values(BRIDGE_SCHEMA.validate(dict(strip_width=0.04, plant=plant)))[
            'strip_width'] == 0.04
    with pytest.raises(InputError) as err:
        plant_values(BRIDGE_SCHEMA.validate(dict(base, strip_width=0.04)))
    assert err.value.field == 'strip_width'
