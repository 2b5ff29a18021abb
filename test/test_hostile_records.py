"""Every bad probe record, bag and trainer option gets a bounded, one-line answer.

Through ``ifir_train`` as a process: exit 2, exactly one stderr line naming the field, no traceback,
and an answer within a bounded time (a FIFO or a fast pole of 1e9 s once blocked it for good). A
refused bag or file is left exactly as it was.
"""
import contextlib
import hashlib
import io
import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest
import yaml

from ifir_ros.core.errors import InputError
from ifir_ros.core.probe_data import ProbeData
from ifir_ros.core.vrft.reference_model import FAST_POLE_FACTOR, ReferenceModel, _transient_length
from ifir_ros.core.training.limits import check_record
from ifir_ros.params.schema import check_sections, load_parameter_file
from ifir_ros.formats.probe_file import load_probe_data, save_probe_data
from ifir_ros.params.nodes import FILE_SECTIONS, load_trainer_config
from ifir_ros.formats.probe_bag import read_probe_bag
from ifir_ros.runtime.probe_recorder import ProbeRecorder
from ifir_ros.train_cli import main as train_main
from test_training import plant_data

F64 = 'std_msgs/msg/Float64MultiArray'
# [s] a refusal comes after the imports (3 to 5 s); a 2-core machine under a load of 10 took 100 s
ANSWER_S = 300
_SECONDS = 3.0     # the probe record: 3000 samples at 1 kHz, enough for an order-10 fit
TRAINER = {'order': 10, 'baselines': []}


def _cli(tmp, data, params=None, config=None, process=False):
    """``ifir_train``: (exit code, stderr lines, stderr).

    In this process by default (an exception escaping ``main`` fails the test as a traceback
    would); as a process with a timeout where a regression would block for good (a FIFO, a fast
    pole next to one) and where the whole route, imports and interpreter exit included, is checked.
    """
    if config is None:
        config = tmp / 'exp.yaml'
        config.write_text(yaml.safe_dump({'trainer': {'ros__parameters': params or TRAINER}}))
    argv = ['--data', str(data), '--config', str(config), '--out', str(tmp / 'out'), '--quiet']
    if process:
        run = subprocess.run([sys.executable, '-m', 'ifir_ros.train_cli', *argv],
                             capture_output=True, text=True, timeout=ANSWER_S)
        return run.returncode, run.stderr.strip().splitlines(), run.stderr
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = train_main(argv)
    return code, err.getvalue().strip().splitlines(), err.getvalue()


def _assert_refused(answer, field, tool='ifir_train'):
    code, lines, err = answer
    assert 'Traceback' not in err, err
    assert code == 2, err
    assert len(lines) == 1 and lines[0].startswith(f'{tool}: error: {field}: '), err


def _digest(path):
    """Content hash of a file or of every file under a directory (with names and file types)."""
    h = hashlib.sha256()
    paths = [path] if not path.is_dir() else sorted(path.rglob('*'))
    for p in paths:
        h.update(str(p.relative_to(path.parent)).encode())
        h.update(oct(os.lstat(p).st_mode).encode())
        if p.is_file() and not p.is_symlink():
            h.update(p.read_bytes())
    return h.hexdigest()


def _npz(tmp, name='probe.npz', **edit):
    data = plant_data(seconds=_SECONDS)
    arrays = {'u': data.u, 'y': data.y, 'ts': np.float64(data.ts), 'meta': np.array(json.dumps(data.meta))}
    arrays.update(edit)
    path = tmp / name
    np.savez(path, **arrays)
    return path


def _probe_bag(tmp, name='bag'):
    """A bag as the probe node writes it (ProbeRecorder), of the test plant's record."""
    data = plant_data(seconds=_SECONDS)
    rec = ProbeRecorder(tmp / name)
    rec.set_meta(data.meta)
    rec.start_segment()
    zeros = np.zeros(7)
    for k in range(data.n):
        rec.add(k * data.ts, data.u[k], data.y[k], zeros, zeros, zeros)
    rec.close()
    return tmp / name


def _edit_custom(bag, **values):
    path = bag / 'metadata.yaml'
    doc = yaml.safe_load(path.read_text())
    doc['rosbag2_bagfile_information']['custom_data'].update(values)
    path.write_text(yaml.safe_dump(doc))


def _raw_bag(tmp, u=None, y=None, types=(F64, F64), stamps=None):
    """A bag written with rosbags alone (no custom_data): ``u``/``y`` lists of value lists, each
    topic of the given message type (a std_msgs/String holds the values as text, a JointState as
    velocities)."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore
    store = get_typestore(Stores.ROS2_JAZZY)
    n = 50
    u = [[float(k % 7)] for k in range(n)] if u is None else u
    y = [[float(k % 5)] for k in range(n)] if y is None else y
    stamps = [k * 1_000_000 for k in range(len(u))] if stamps is None else stamps
    with Writer(tmp / 'rawbag', version=9, storage_plugin=StoragePlugin.MCAP) as w:
        for topic, values, msgtype in (('/probe/u', u, types[0]), ('/probe/y', y, types[1])):
            conn = w.add_connection(topic, msgtype, typestore=store)
            for stamp, v in zip(stamps, values):
                w.write(conn, stamp, store.serialize_cdr(_message(store, msgtype, v), msgtype))
    return tmp / 'rawbag'


def _message(store, msgtype, values):
    types = store.types
    if msgtype == F64:
        layout = types['std_msgs/msg/MultiArrayLayout'](dim=[], data_offset=0)
        return types[F64](layout=layout, data=np.asarray(values, float))
    if msgtype == 'std_msgs/msg/String':
        return types[msgtype](data=json.dumps(values))
    header = types['std_msgs/msg/Header'](stamp=types['builtin_interfaces/msg/Time'](sec=0, nanosec=0),
                                          frame_id='')
    return types[msgtype](header=header, name=['j'], position=np.zeros(len(values)),
                          velocity=np.asarray(values, float), effort=np.zeros(len(values)))


# -- hangs: a fast pole of 1e9 s, a FIFO without writer ----------------------------------------------
@pytest.mark.parametrize('tau_f, model', [
    (1e9, {}),                                            # outside the schema's range
    (1.0, {}),                                            # in range, but slower than M_r's 0.05 s pole
    (0.0, {'reference_model': {'kind': 'first_order', 'tau': 0.01}}),   # 0: ts = 0.005 > 0.01 / 3
], ids=['1e9', 'slower_than_Mr', 'default_ts_too_slow'])
def test_fast_pole_not_faster_than_the_model_is_refused_in_bounded_time(tmp_path, tau_f, model):
    data = tmp_path / 'probe.npz'
    save_probe_data(data, plant_data(seconds=_SECONDS))
    params = dict(TRAINER, vrft={'inverse': 'fast_poles', 'fast_pole_tau': tau_f}, **model)
    _assert_refused(_cli(tmp_path, data, params, process=True), 'vrft.fast_pole_tau')


@pytest.mark.parametrize('params, field', [
    ({'vrft': {'inverse': 'fast_poles', 'fast_pole_tau': 1e-300}}, 'vrft.fast_pole_tau'),
    ({'baselines': ['pid'], 'pid': {'fit_ts': 1e300}}, 'pid.fit_ts'),
    ({'baselines': ['pid'], 'pid': {'ts': 1e300}}, 'pid.ts'),
], ids=['fast_pole_1e-300', 'pid_fit_ts_1e300', 'pid_ts_1e300'])
def test_trainer_options_at_extremes_are_named(tmp_path, params, field):
    data = tmp_path / 'probe.npz'
    save_probe_data(data, plant_data(seconds=_SECONDS))
    _assert_refused(_cli(tmp_path, data, dict(TRAINER, **params)), field)


def test_fast_pole_bound_is_the_documented_factor_of_the_fastest_pole():
    # second order wn = 30, zeta = 0.7: |p| = wn, fastest time constant 1/30 s
    model = ReferenceModel.second_order(30.0, 0.7)
    limit = 1.0 / 30.0 / FAST_POLE_FACTOR
    assert model.check_fast_pole(0.999 * limit) == pytest.approx(0.999 * limit)
    with pytest.raises(InputError) as err:
        model.inverse(np.zeros(100), 0.001, method='fast_poles', fast_pole=1.001 * limit)
    assert err.value.field == 'fast_pole'
    # at the model's fastest corner a factor's error |1 - 1/(1 + j/k)| is 1/sqrt(1 + k^2)
    k = FAST_POLE_FACTOR
    assert abs(1 - 1 / (1 + 1j / k)) == pytest.approx(1 / math.sqrt(1 + k ** 2))


@pytest.mark.parametrize('n_poles', [1, 2, 3, 5])
def test_transient_length_is_the_first_sample_below_the_bound(n_poles):
    # against the term-by-term bound C(k + n - 1, n - 1) rho^k <= 1e-12, evaluated independently
    for rho in (0.0, 1e-30, 0.1, 0.5, 0.9, 0.99, 0.999):
        k = 0
        while math.comb(k + n_poles - 1, n_poles - 1) * rho ** k > 1e-12:
            k += 1
        assert _transient_length(np.full(n_poles, rho)) == (k + n_poles if rho else n_poles)


def test_transient_length_of_a_pole_next_to_one_is_its_closed_form():
    # rho = exp(-ts / 1e9 s) at ts 5 ms: the pole whose transient was once counted sample by
    # sample (~1e13 of them). n = 1: the first k with rho^k <= tol is ceil(ln tol / ln rho);
    # n = 2: (k + 1) rho^k <= tol at k, not a relative 1e-10 before it (ties count as above)
    rho = math.exp(-0.005 / 1e9)
    assert _transient_length([rho]) - 1 == pytest.approx(math.log(1e-12) / math.log(rho), rel=1e-10)
    k = _transient_length([rho, rho]) - 2
    before = math.floor(k * (1 - 1e-10))
    assert (k + 1) * rho ** k <= 1e-12 < (before + 1) * rho ** before


def test_fifo_probe_file_is_refused_unopened(tmp_path):
    fifo = tmp_path / 'fifo.npz'
    os.mkfifo(fifo)
    _assert_refused(_cli(tmp_path, fifo, process=True), 'data')
    with pytest.raises(InputError, match='not a regular file'):
        load_probe_data(fifo)


@pytest.mark.parametrize('member', ['mcap', 'metadata'])
def test_bag_with_a_fifo_member_is_refused_unopened(tmp_path, member):
    bag = _probe_bag(tmp_path)
    target = next(bag.glob('*.mcap')) if member == 'mcap' else bag / 'metadata.yaml'
    target.unlink()
    os.mkfifo(target)
    before = _digest(bag)
    code, lines, err = _cli(tmp_path, bag, process=True)
    _assert_refused((code, lines, err), 'path')
    assert 'not a regular file' in lines[0] and target.name in lines[0]
    assert _digest(bag) == before


# -- bags: tracebacks and multi-line errors ----------------------------------------------------------
@pytest.mark.parametrize('key, value, field', [
    ('ifir_meta', '{not json', 'custom_data.ifir_meta'),
    ('ifir_meta', '[1, 2]', 'custom_data.ifir_meta'),
    ('ifir_meta', '"text"', 'custom_data.ifir_meta'),
    ('ifir_ts', 'abc', 'custom_data.ifir_ts'),
    ('ifir_ts', '-0.001', 'custom_data.ifir_ts'),
    ('ifir_ts', 'nan', 'custom_data.ifir_ts'),
    ('ifir_segments', '"x"', 'custom_data.ifir_segments'),
    ('ifir_segments', '{}', 'custom_data.ifir_segments'),
    ('ifir_segments', '[0.5]', 'custom_data.ifir_segments'),
    ('ifir_segments', '[]', 'custom_data.ifir_segments'),
    ('ifir_segments', '[0, 99999999999999999999999]', 'custom_data.ifir_segments'),
])
def test_bag_with_bad_custom_data_is_one_line_and_untouched(tmp_path, key, value, field):
    bag = _probe_bag(tmp_path)
    _edit_custom(bag, **{key: value})
    before = _digest(bag)
    _assert_refused(_cli(tmp_path, bag), field)
    assert _digest(bag) == before


def test_bag_whose_metadata_is_not_yaml_is_one_line_naming_the_file(tmp_path):
    bag = _probe_bag(tmp_path)
    (bag / 'metadata.yaml').write_text('rosbag2_bagfile_information: [a\n  b: c: d\n')
    code, lines, err = _cli(tmp_path, bag)
    _assert_refused((code, lines, err), 'path')
    assert str(bag / 'metadata.yaml') in lines[0]


@pytest.mark.parametrize('text', ['- 1\n- 2\n', 'rosbag2_bagfile_information: 5\n',
                                  'rosbag2_bagfile_information: {relative_file_paths: 5}\n'])
def test_bag_metadata_of_the_wrong_shape_is_refused(tmp_path, text):
    bag = _probe_bag(tmp_path)
    (bag / 'metadata.yaml').write_text(text)
    with pytest.raises(InputError) as err:
        read_probe_bag(bag)
    assert err.value.field == 'path' and 'metadata.yaml' in str(err.value)


def _bag_case(tmp, case):
    n = 50
    if case == 'u_one_message_of_2_values':
        return _raw_bag(tmp, u=[[1.0]] * 20 + [[1.0, 2.0]] + [[1.0]] * (n - 21))
    if case == 'u_and_y_as_String':
        return _raw_bag(tmp, types=('std_msgs/msg/String', 'std_msgs/msg/String'))
    if case == 'y_as_JointState':
        return _raw_bag(tmp, types=(F64, 'sensor_msgs/msg/JointState'))
    if case == 'u_messages_empty':
        return _raw_bag(tmp, u=[[]] * n)
    if case == 'y_no_messages':
        return _raw_bag(tmp, y=[])
    if case == 'equal_log_times':
        return _raw_bag(tmp, stamps=[5_000_000] * n)
    raise KeyError(case)


@pytest.mark.parametrize('case, field', [
    ('u_one_message_of_2_values', 'probe/u'), ('u_and_y_as_String', 'probe/u'),
    ('y_as_JointState', 'probe/y'), ('u_messages_empty', 'probe/u'), ('y_no_messages', 'probe/y'),
    ('equal_log_times', 'probe/u'),
])
def test_bag_with_bad_messages_is_one_line(tmp_path, case, field):
    bag = _bag_case(tmp_path, case)
    before = _digest(bag)
    _assert_refused(_cli(tmp_path, bag), field)
    assert _digest(bag) == before


def test_bag_message_not_of_its_type_is_named(tmp_path):
    # a Float64MultiArray connection whose message bytes are a String's: decoding fails by name
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore
    store = get_typestore(Stores.ROS2_JAZZY)
    text = store.serialize_cdr(store.types['std_msgs/msg/String'](data='x' * 3), 'std_msgs/msg/String')
    with Writer(tmp_path / 'bag', version=9, storage_plugin=StoragePlugin.MCAP) as w:
        for topic in ('/probe/u', '/probe/y'):
            conn = w.add_connection(topic, F64, typestore=store)
            for k in range(3):
                w.write(conn, k * 1_000_000, text)
    with pytest.raises(InputError) as err:
        read_probe_bag(tmp_path / 'bag')
    assert err.value.field == 'probe/u'


def test_good_bag_still_reads_as_the_record(tmp_path):
    data = plant_data(seconds=_SECONDS)
    back = read_probe_bag(_probe_bag(tmp_path))
    np.testing.assert_array_equal(back.u, data.u)
    np.testing.assert_array_equal(back.y, data.y)
    assert back.ts == data.ts and back.meta == data.meta
    np.testing.assert_array_equal(back.segments, [0])


# -- probe files ---------------------------------------------------------------------------------------
@pytest.mark.parametrize('shape', [(1,), (1, 1)])
def test_one_element_ts_array_is_the_scalar_period(tmp_path, shape):
    # the decision: a (1,) or (1, 1) array of one value means that period (MATLAB / savemat write
    # every scalar as a (1, 1) matrix); the record trains as its scalar twin does
    path = _npz(tmp_path, ts=np.full(shape, 0.001))
    data = load_probe_data(path)
    assert isinstance(data.ts, float) and data.ts == 0.001
    code, lines, err = _cli(tmp_path, path)
    assert code == 0 and 'Traceback' not in err, err


@pytest.mark.parametrize('ts', [np.full((2,), 0.001), np.full((1, 1, 1), 0.001), np.zeros((0,)),
                                np.array([[np.nan]]), np.array(['0.001']), np.array([True])],
                         ids=['two', 'ndim3', 'empty', 'nan', 'text', 'bool'])
def test_ts_arrays_that_are_no_period_are_refused_in_one_line(tmp_path, ts):
    _assert_refused(_cli(tmp_path, _npz(tmp_path, ts=ts)), 'ts')


def test_object_array_member_is_named_not_called_corrupt(tmp_path):
    data = plant_data(seconds=_SECONDS)
    path = tmp_path / 'p.npz'
    np.savez(path, u=data.u.astype(object), y=data.y, ts=data.ts)   # np.savez pickles object arrays
    _assert_refused(_cli(tmp_path, path), 'u')


def test_archive_of_many_members_is_refused_before_reading_them(tmp_path):
    data = plant_data(seconds=_SECONDS)
    extra = {f'x{i}': np.zeros(1) for i in range(100)}
    path = tmp_path / 'p.npz'
    np.savez(path, u=data.u, y=data.y, ts=data.ts, **extra)
    with pytest.raises(InputError) as err:
        load_probe_data(path)
    assert err.value.field == 'data' and 'members' in str(err.value)


# -- silently accepted: an empty invalid mark, an unknown section ------------------------------------
@pytest.mark.parametrize('reason', ['', '   ', None, 0, False, [], {}])
def test_any_invalid_mark_refuses_the_record(reason):
    good = plant_data(seconds=_SECONDS)
    with pytest.raises(InputError) as err:
        check_record(ProbeData(good.u, good.y, good.ts, meta=dict(good.meta, invalid=reason)))
    assert err.value.field == 'meta.invalid'


def test_empty_invalid_mark_is_refused_by_the_cli(tmp_path):
    data = plant_data(seconds=_SECONDS)
    data.meta['invalid'] = ''
    save_probe_data(tmp_path / 'probe.npz', data)
    _assert_refused(_cli(tmp_path, tmp_path / 'probe.npz'), 'meta.invalid')
    assert not (tmp_path / 'out').exists()


def _document(**extra):
    doc = {'trainer': {'ros__parameters': dict(TRAINER)}}
    doc.update(extra)
    return doc


def test_unknown_section_is_refused_by_ifir_train(tmp_path):
    save_probe_data(tmp_path / 'probe.npz', plant_data(seconds=_SECONDS))
    config = tmp_path / 'exp.yaml'
    config.write_text(yaml.safe_dump(_document(ghost={'ros__parameters': {'x': 1}})))
    _assert_refused(_cli(tmp_path, tmp_path / 'probe.npz', config=config), 'config.ghost')


def test_unknown_section_is_refused_by_ifir_experiment(tmp_path):
    doc = yaml.safe_load(open(os.path.join(os.path.dirname(__file__), '..', 'config',
                                           'joint_nominal.yaml')))
    doc['ghost'] = {'ros__parameters': {'x': 1}}
    path = tmp_path / 'exp.yaml'
    path.write_text(yaml.safe_dump(doc))
    run = subprocess.run([sys.executable, '-m', 'ifir_ros.experiment_cli', str(path), '--out',
                          str(tmp_path / 'out'), '--quiet'], capture_output=True, text=True,
                         timeout=ANSWER_S)
    _assert_refused((run.returncode, run.stderr.strip().splitlines(), run.stderr), 'config.ghost',
                    tool='ifir_experiment')
    assert not (tmp_path / 'out').exists()


@pytest.mark.parametrize('section', ['/trainer', '/ns/trainer', '/**', '**', 'bridge', 'probe',
                                     'controller', 'experiment'])
def test_known_sections_are_accepted(tmp_path, section):
    doc = _document(**{section: {'ros__parameters': {}}})
    path = tmp_path / 'exp.yaml'
    path.write_text(yaml.safe_dump(doc))
    assert load_trainer_config(path)['order'] == 10


def test_shipped_configurations_hold_only_known_sections():
    root = os.path.join(os.path.dirname(__file__), '..', 'config')
    names = [n for n in os.listdir(root) if n.endswith('.yaml')]
    assert names
    for name in names:
        check_sections(load_parameter_file(os.path.join(root, name)), FILE_SECTIONS)


@pytest.mark.parametrize('excitation, field', [
    ([1, 2], 'meta.excitation'),
    ({'frequencies_rad_s': 'abc'}, 'meta.excitation.frequencies_rad_s'),
    ({'frequencies_rad_s': [1.0, -2.0]}, 'meta.excitation.frequencies_rad_s'),
    ({'frequencies_rad_s': [1.0] * 401}, 'meta.excitation.frequencies_rad_s'),
    ({'period_s': 'x'}, 'meta.excitation.period_s'),
    ({'period_s': -1.0}, 'meta.excitation.period_s'),
    ({'settle_s': -1.0}, 'meta.excitation.settle_s'),
    ({'taper_s': True}, 'meta.excitation.taper_s'),
])
def test_excitation_meta_the_trainer_reads_is_checked(excitation, field):
    good = plant_data(seconds=_SECONDS)
    with pytest.raises(InputError) as err:
        check_record(ProbeData(good.u, good.y, good.ts, meta={'excitation': excitation}))
    assert err.value.field == field


def test_excitation_that_is_no_mapping_is_one_line_from_the_cli(tmp_path):
    data = plant_data(seconds=_SECONDS)
    data.meta['excitation'] = [1, 2]
    save_probe_data(tmp_path / 'probe.npz', data)
    _assert_refused(_cli(tmp_path, tmp_path / 'probe.npz'), 'meta.excitation')


def test_fifo_parameter_file_is_refused_unopened(tmp_path):
    # A FIFO as --config once blocked the trainer's parameter reader for good.
    save_probe_data(tmp_path / 'probe.npz', plant_data(seconds=_SECONDS))
    config = tmp_path / 'exp.yaml'
    os.mkfifo(config)
    code, lines, err = _cli(tmp_path, tmp_path / 'probe.npz', config=config, process=True)
    _assert_refused((code, lines, err), 'config')
    assert 'a FIFO, not a regular file' in lines[0]
