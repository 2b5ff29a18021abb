"""``ifir_train`` against hostile input and faults: one line naming the field, never a
traceback, and an output set that readers see whole, old or new, never mixed."""
import errno
import io
import json
import os
import stat
import subprocess
import sys
import time
import zipfile

import numpy as np
import pytest
import yaml

from ifir_ros import train_cli
from ifir_ros.core.controllers.spec import ControllerSpec
from ifir_ros.core.probe_data import ProbeData
from ifir_ros.core.training.pipeline import TrainingResult
from ifir_ros.formats import atomic
from ifir_ros.formats.controller_file import load_controller
from ifir_ros.formats.output_set import CURRENT_LINK, SETS_DIR, write_outputs
from ifir_ros.formats.probe_file import save_probe_data
from test_reliability_inputs import _LAUGHS
from test_training import plant_data

SET = ['ifir.yaml', 'pid.yaml', 'training.json']


def _result(run, unconstrained=False):
    """A small output set whose every file carries ``run`` (to tell sets apart)."""
    ifir = ControllerSpec(kind='ifir', ts=0.005, nc=1, order=2, H=np.array([[[0.5]], [[0.1]]]),
                          Gamma=np.array([[2.0]]), passivity={'certified': True},
                          training={'run': run})
    pid = ControllerSpec(kind='pid', ts=0.005, nc=1, kp=np.eye(1), ki=np.eye(1), kd=np.zeros((1, 1)),
                         passivity={'certified': True}, training={'run': run})
    specs = {'ifir': ifir, 'pid': pid}
    if unconstrained:
        specs['ifir_unconstrained'] = ControllerSpec(
            kind='ifir', ts=0.005, nc=1, order=1, H=np.array([[[0.5]]]), Gamma=np.array([[1.0]]),
            passivity={'certified': False}, training={'run': run})
    return TrainingResult(specs=specs, report={'run': run})


def _runs_seen(out):
    """The run id each file of the set resolves to (None for a file that is missing)."""
    seen = {}
    for name in SET:
        path = out / name
        if not path.exists():
            seen[name] = None
        elif name.endswith('.json'):
            seen[name] = json.loads(path.read_text())['run']
        else:
            seen[name] = load_controller(path).training['run']
    return seen


def _inputs(tmp, params=None):
    data, cfg = tmp / 'probe.npz', tmp / 'exp.yaml'
    save_probe_data(data, plant_data(seconds=3.0))
    cfg.write_text(yaml.safe_dump({'trainer': {'ros__parameters': params or {'order': 10,
                                                                            'baselines': []}}}))
    return data, cfg


def _main(data, cfg, out, capsys):
    code = train_cli.main(['--data', str(data), '--config', str(cfg), '--out', str(out), '--quiet'])
    return code, capsys.readouterr().err


# -- --out -----------------------------------------------------------------------------------------
@pytest.mark.parametrize('where', ['file', 'under_file', 'empty', 'proc'])
def test_bad_out_exits_2_in_one_line(tmp_path, capsys, where):
    data, cfg = _inputs(tmp_path)
    (tmp_path / 'f').write_text('x')
    out = {'file': tmp_path / 'f', 'under_file': tmp_path / 'f' / 'out', 'empty': '',
           'proc': '/proc/ifir_out'}[where]
    code, err = _main(data, cfg, out, capsys)
    assert code == 2, err
    assert err.count('\n') == 1 and err.startswith('ifir_train: error: out: '), err
    assert (tmp_path / 'f').read_text() == 'x'


def test_full_disk_is_a_named_error_and_keeps_the_old_set(tmp_path, capsys, monkeypatch):
    data, cfg = _inputs(tmp_path)
    out = tmp_path / 'out'
    write_outputs(_result(1), out)

    def no_space(fd):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    monkeypatch.setattr(atomic.os, 'fsync', no_space)
    code, err = _main(data, cfg, out, capsys)
    assert code == 2 and err.count('\n') == 1, err
    assert err.startswith('ifir_train: error: out: ') and 'No space left on device' in err
    assert _runs_seen(out) == dict.fromkeys(SET, 1)
    assert len(os.listdir(out / SETS_DIR)) == 1          # the failed set's directory is gone


@pytest.mark.parametrize('name', ['pid.yaml', 'training.json'])
def test_a_directory_in_place_of_a_set_file_changes_nothing(tmp_path, capsys, name):
    out = tmp_path / 'out'
    out.mkdir()
    (out / name).mkdir()
    (out / 'ifir.yaml').write_text('old')
    data, cfg = _inputs(tmp_path, {'order': 10, 'baselines': ['pid']})
    code, err = _main(data, cfg, out, capsys)
    assert code == 2 and err.startswith('ifir_train: error: out: ') and name in err, err
    assert (out / 'ifir.yaml').read_text() == 'old' and (out / name).is_dir()
    assert sorted(os.listdir(out)) == sorted(['ifir.yaml', name])


# -- the output set ---------------------------------------------------------------------------------
def test_stale_unconstrained_file_does_not_stay_beside_the_new_set(tmp_path):
    write_outputs(_result(1, unconstrained=True), tmp_path)
    assert (tmp_path / 'ifir_unconstrained.yaml').exists()
    write_outputs(_result(2), tmp_path)
    assert not os.path.lexists(tmp_path / 'ifir_unconstrained.yaml')
    assert _runs_seen(tmp_path) == dict.fromkeys(SET, 2)


def test_plain_files_of_an_earlier_run_are_replaced(tmp_path):
    for name in SET + ['ifir_unconstrained.yaml']:
        (tmp_path / name).write_text('earlier layout')
    write_outputs(_result(3), tmp_path)
    assert _runs_seen(tmp_path) == dict.fromkeys(SET, 3)
    assert not os.path.lexists(tmp_path / 'ifir_unconstrained.yaml')


def test_files_respect_the_umask(tmp_path):
    old = os.umask(0o022)
    try:
        write_outputs(_result(1), tmp_path / 'out')
    finally:
        os.umask(old)
    for name in SET:
        assert stat.S_IMODE(os.stat(tmp_path / 'out' / name).st_mode) == 0o644, name
    assert stat.S_IMODE(os.stat(os.path.realpath(tmp_path / 'out' / CURRENT_LINK)).st_mode) == 0o755


_KILLER = """
import json, os, random, signal, sys, time
sys.path.insert(0, 'test')
from test_train_cli_hardening import _result, _runs_seen, SET
from ifir_ros.formats.output_set import SETS_DIR, write_outputs
out, trials, seed = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
rng = random.Random(seed)
from pathlib import Path
out = Path(out)
durations = []
for k in range(3):
    t0 = time.perf_counter()
    write_outputs(_result(0), out)
    durations.append(time.perf_counter() - t0)
window = 2 * sorted(durations)[1]
for trial in range(trials):
    read, write = os.pipe()
    pid = os.fork()
    if pid == 0:
        os.close(read)
        try:
            for k in range(1, 10 ** 6):
                write_outputs(_result(1000 * (trial + 1) + k), out)
                os.write(write, b'x')         # write k is complete
        finally:
            os._exit(0)
    os.close(write)
    waited = rng.randint(1, 3)            # the kill lands after 1-3 complete writes, whatever the
    got = 0                               # machine's load does to the child's pace
    while got < waited:
        got += len(os.read(read, waited - got))
    time.sleep(rng.uniform(0.0, window))
    os.kill(pid, signal.SIGKILL)
    os.waitpid(pid, 0)
    os.close(read)
    print(json.dumps({'seen': _runs_seen(out), 'waited': 1000 * (trial + 1) + waited,
                      'staged': sorted(os.listdir(out / SETS_DIR)),
                      'visible': sorted(e for e in os.listdir(out) if not e.startswith('.'))}),
          flush=True)
"""


def test_kill_9_mid_write_leaves_the_old_or_the_new_set(tmp_path):
    """A writer replaces the set in a loop and is SIGKILLed at a random instant after 1-3 complete
    writes, 20 times.

    The writers are forked by a fresh process (forking pytest, which may hold other threads, can
    deadlock the child). After every kill each file resolves to one complete write, no older than
    the last one the writer reported; the next write leaves one set and no temporary file.
    """
    out = tmp_path / 'out'
    run = subprocess.run([sys.executable, '-c', _KILLER, str(out), '20', '14'], capture_output=True,
                         text=True, timeout=120, env=dict(os.environ, PYTHONPATH=os.getcwd()))
    assert run.returncode == 0, run.stderr[-3000:]
    trials = [json.loads(line) for line in run.stdout.splitlines()]
    assert len(trials) == 20
    for trial in trials:
        seen = trial['seen']
        assert len(set(seen.values())) == 1 and None not in seen.values(), trial
        assert seen['ifir.yaml'] >= trial['waited'] and seen['ifir.yaml'] // 1000 == trial[
            'waited'] // 1000, trial
        assert trial['visible'] == sorted(SET)
    # The kills landed inside writes (a staged set beside the current one), not only between them.
    assert sum(len(trial['staged']) > 1 for trial in trials) >= 3, trials
    write_outputs(_result(-1), out)
    assert sorted(os.listdir(out)) == sorted(SET + [SETS_DIR, CURRENT_LINK])
    (only,) = os.listdir(out / SETS_DIR)
    assert sorted(os.listdir(out / SETS_DIR / only)) == sorted(SET)
    assert _runs_seen(out) == dict.fromkeys(SET, -1)


# -- the real process: no traceback for any bad input -----------------------------------------------
def _huge_header_npz(path):
    member = io.BytesIO()
    np.lib.format.write_array_header_1_0(member, {'descr': '<f8', 'fortran_order': False,
                                                  'shape': (10 ** 9, 1)})
    with zipfile.ZipFile(path, 'w') as z:
        z.writestr('u.npy', member.getvalue())


def _cases(tmp):
    good_data, good_cfg = _inputs(tmp)
    rng = np.random.default_rng(0)
    cases = []

    def data_case(name, field, **arrays):
        base = {'u': rng.normal(size=(3000, 1)), 'y': rng.normal(size=(3000, 1)), 'ts': 0.001}
        base.update(arrays)
        np.savez(tmp / f'{name}.npz', **base)
        cases.append((name, field, tmp / f'{name}.npz', good_cfg, tmp / f'out_{name}'))

    def config_case(name, field, text):
        (tmp / f'{name}.yaml').write_bytes(text if isinstance(text, bytes) else text.encode())
        cases.append((name, field, good_data, tmp / f'{name}.yaml', tmp / f'out_{name}'))

    data_case('u_string', 'u', u=np.full((3000, 1), 'abc'))
    data_case('u_complex', 'u', u=rng.normal(size=(3000, 1)) + 1j)
    data_case('u_datetime', 'u', u=np.arange(3000).astype('datetime64[ms]').reshape(-1, 1))
    data_case('one_sample', 'u', u=np.zeros((1, 1)), y=np.zeros((1, 1)))
    data_case('four_samples', 'data', u=np.zeros((4, 1)), y=np.zeros((4, 1)))
    data_case('last_segment_2', 'segments', segments=np.array([0, 2998]))
    data_case('ts_tiny', 'ts', ts=1e-300)
    data_case('meta_deep', 'meta', meta=np.array('[' * 100000 + ']' * 100000))
    _huge_header_npz(tmp / 'huge.npz')
    cases.append(('huge_header', 'u', tmp / 'huge.npz', good_cfg, tmp / 'out_huge'))
    config_case('trainr', 'config', 'trainr:\n  ros__parameters: {order: 10}\n')
    config_case('int_key', 'config', '3: {ros__parameters: {order: 10}}\n')
    config_case('binary', 'config', bytes(range(256)) * 8)
    config_case('recursive', 'config', 'trainer: &t {ros__parameters: {x: *t}}\n')
    config_case('laughs', 'config', _LAUGHS)
    config_case('invalid', 'config', 'trainer:\n  ros__parameters: {order: [1, 2\n')
    config_case('tau_huge', 'reference_model.tau', 'trainer: {ros__parameters: {order: 10, '
                'baselines: [], reference_model: {kind: first_order, tau: 1.0e+300}}}\n')
    config_case('grid', 'passivity.certificate_grid', 'trainer: {ros__parameters: {passivity: '
                '{certificate_grid: 4294967296}}}\n')
    config_case('pid_ts', 'pid.ts', 'trainer: {ros__parameters: {order: 10, pid: {ts: 0.0015}}}\n')
    (tmp / 'a_file').write_text('x')
    cases.append(('out_file', 'out', good_data, good_cfg, tmp / 'a_file'))
    cases.append(('out_empty', 'out', good_data, good_cfg, ''))
    return cases


_DRIVER = '''
import json, sys
from ifir_ros import train_cli
for data, cfg, out in json.loads(sys.argv[1]):
    code = train_cli.main(['--data', data, '--config', cfg, '--out', out, '--quiet'])
    print(code, flush=True)
    print('--', file=sys.stderr, flush=True)
'''


def test_the_process_prints_one_named_line_and_no_traceback_for_each_case(tmp_path):
    cases = _cases(tmp_path)
    argv = json.dumps([[str(d), str(c), str(o)] for _, _, d, c, o in cases])
    t0 = time.perf_counter()
    run = subprocess.run([sys.executable, '-c', _DRIVER, argv], capture_output=True, text=True,
                         timeout=120, env=dict(os.environ, PYTHONPATH=os.getcwd()))
    seconds = time.perf_counter() - t0
    assert 'Traceback' not in run.stderr, run.stderr[-3000:]
    assert run.returncode == 0, run.stderr[-3000:]
    codes = run.stdout.split()
    errors = run.stderr.split('--\n')[:-1]
    assert len(codes) == len(errors) == len(cases)
    for (name, field, *_), code, err in zip(cases, codes, errors):
        assert code == '2', (name, err)
        assert err.count('\n') == 1 and err.startswith(f'ifir_train: error: {field}: '), (name, err)
        assert len(err) < 1000, (name, len(err))
    assert seconds < 60          # the alias bombs return at once (they took 20 s or never)


# -- records that must not be trained on ---------------------------------------------------------------
def _record(tmp, meta=None, y_scale=1.0):
    clean = plant_data(seconds=3.0)
    data = tmp / 'probe.npz'
    save_probe_data(data, ProbeData(clean.u, clean.y * y_scale, clean.ts, clean.segments, meta or {}))
    cfg = tmp / 'exp.yaml'
    cfg.write_text(yaml.safe_dump({'trainer': {'ros__parameters': {'order': 10, 'baselines': []}}}))
    return data, cfg


@pytest.mark.parametrize('case, field', [('aborted', 'meta.invalid'), ('braked', 'y')])
def test_ifir_train_refuses_an_aborted_or_unexcited_record(tmp_path, capsys, case, field):
    meta = {'invalid': 'communication_constraints_violation'} if case == 'aborted' else None
    data, cfg = _record(tmp_path, meta=meta, y_scale=1e-4 if case == 'braked' else 1.0)
    code, err = _main(data, cfg, tmp_path / 'out', capsys)
    assert code == 2 and err.startswith(f'ifir_train: error: {field}: ') and 'Traceback' not in err
    assert not (tmp_path / 'out' / 'ifir.yaml').exists()


def test_ifir_train_accepts_the_same_record_when_it_is_valid(tmp_path, capsys):
    data, cfg = _record(tmp_path)
    code, err = _main(data, cfg, tmp_path / 'out', capsys)
    assert code == 0, err
