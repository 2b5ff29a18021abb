"""Bad input, table-driven: every case raises InputError naming the exact field.

One table per kind of input: probe data, parameters, controller files, messages. The same bad
inputs given to ``ifir_train`` exit 2 with one stderr line naming the field, no traceback, and leave
the output directory as it was (nothing already recorded is lost).
"""
import subprocess
import sys

import numpy as np
import pytest
import yaml

from ifir_ros import train_cli
from ifir_ros.core.errors import InputError, NotPassiveError
from ifir_ros.core.controllers.spec import ControllerSpec
from ifir_ros.core.probe_data import ProbeData
from ifir_ros.formats.controller_file import load_controller, save_controller
from ifir_ros.formats.probe_file import load_probe_data, save_probe_data
from ifir_ros.core.robot.kinematics import JOINT_NAMES
from ifir_ros.params.nodes import training_options
from ifir_ros.core.training.pipeline import train
from ifir_ros.runtime.bridge import BridgeCore
from ifir_ros.nodes.joint_state import joint_state_by_name
from ifir_ros.runtime.controller import VelocityControllerRuntime
from ifir_ros.runtime.controller_config import ControllerConfig
from ifir_ros.params.nodes import CONTROLLER_SCHEMA
from test_training import plant_data

N = 2000


def _probe(u=None, y=None, ts=0.001, segments=None):
    rng = np.random.default_rng(0)
    u = rng.normal(size=(N, 1)) if u is None else u
    y = rng.normal(size=(N, 1)) if y is None else y
    return ProbeData(u, y, ts, segments)


def _with(arr_shape, index, value):
    a = np.random.default_rng(1).normal(size=arr_shape)
    a[index] = value
    return a


def _npz_missing_y(tmp):
    path = tmp / 'p.npz'
    np.savez(path, u=np.zeros((N, 1)), ts=0.001)
    return load_probe_data(path)


def _npz_truncated(tmp):
    path = tmp / 'p.npz'
    save_probe_data(path, _probe())
    raw = path.read_bytes()
    path.write_bytes(raw[:len(raw) // 2])
    return load_probe_data(path)


def _npz_corrupt(tmp):
    path = tmp / 'p.npz'
    path.write_bytes(np.random.default_rng(2).bytes(4096))
    return load_probe_data(path)


def _bag_missing_topic(tmp):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore
    from ifir_ros.formats.probe_bag import read_probe_bag
    store = get_typestore(Stores.ROS2_JAZZY)
    f64 = 'std_msgs/msg/Float64MultiArray'
    with Writer(tmp / 'bag', version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c = w.add_connection('probe/y', f64, typestore=store)
        layout = store.types['std_msgs/msg/MultiArrayLayout'](dim=[], data_offset=0)
        w.write(c, 0, store.serialize_cdr(store.types[f64](layout=layout, data=np.zeros(1)), f64))
    return read_probe_bag(tmp / 'bag')


def _config(**values):
    base = {'ts': 0.005, 'order': 10, 'baselines': []}
    base.update(values)
    return training_options(base)


def _npz(tmp, **arrays):
    path = tmp / 'p.npz'
    base = {'u': np.zeros((N, 1)), 'y': np.zeros((N, 1)), 'ts': 0.001}
    base.update(arrays)
    np.savez(path, **base)
    return load_probe_data(path)


def _npz_huge_header(tmp):
    """A u member whose .npy header claims shape (1e9, 1) (8 GB) over a few bytes of data."""
    import io
    import zipfile
    member = io.BytesIO()
    np.lib.format.write_array_header_1_0(member, {'descr': '<f8', 'fortran_order': False,
                                                  'shape': (10 ** 9, 1)})
    member.write(b'\0' * 64)
    path = tmp / 'p.npz'
    with zipfile.ZipFile(path, 'w') as z:
        z.writestr('u.npy', member.getvalue())
        buf = io.BytesIO()
        np.save(buf, np.zeros((N, 1)))
        z.writestr('y.npy', buf.getvalue())
    return load_probe_data(path)


def _deep_meta(tmp):
    return _npz(tmp, meta=np.array('[' * 100000 + ']' * 100000))


def _last_segment_short(tmp, config):
    p = plant_data(seconds=3.0)
    return train(ProbeData(p.u, p.y, p.ts, segments=np.array([0, len(p.u) - 2])), config)


def _yaml_file(tmp, text):
    from ifir_ros.params.nodes import load_trainer_config
    path = tmp / 'exp.yaml'
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    return load_trainer_config(path)


_LAUGHS = 'a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]\n' + ''.join(
    f'{c}: &{c} [*{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}]\n'
    for p, c in zip('abcdefgh', 'bcdefghi')) + 'trainer: {ros__parameters: {order: *i}}\n'

PROBE_CASES = [
    ('u_nan', lambda tmp: _probe(u=_with((N, 1), (17, 0), np.nan)), 'u[17, 0]'),
    ('y_inf', lambda tmp: _probe(y=_with((N, 1), (1234, 0), np.inf)), 'y[1234, 0]'),
    ('y_neg_inf_mimo', lambda tmp: _probe(u=np.zeros((N, 2)), y=_with((N, 2), (5, 1), -np.inf)),
     'y[5, 1]'),
    ('length_mismatch', lambda tmp: _probe(y=np.zeros((N - 1, 1))), 'y'),
    ('wrong_nc', lambda tmp: _probe(u=np.zeros((N, 2))), 'y'),
    ('ts_zero', lambda tmp: _probe(ts=0.0), 'ts'),
    ('ts_negative', lambda tmp: _probe(ts=-0.001), 'ts'),
    ('segments_out_of_range', lambda tmp: _probe(segments=np.array([0, N])), 'segments'),
    ('segments_not_increasing', lambda tmp: _probe(segments=np.array([0, 500, 500])), 'segments'),
    ('segments_float', lambda tmp: _probe(segments=np.array([0.0, 10.0])), 'segments'),
    ('npz_missing_key', _npz_missing_y, 'y'),
    ('npz_truncated', _npz_truncated, 'data'),
    ('npz_corrupt', _npz_corrupt, 'data'),
    ('bag_missing_topic', _bag_missing_topic, 'probe/u'),
    ('u_string', lambda tmp: _npz(tmp, u=np.full((N, 1), 'abc')), 'u'),
    ('u_structured', lambda tmp: _npz(tmp, u=np.zeros((N, 1), dtype=[('a', 'f8'), ('b', 'f8')])), 'u'),
    ('u_complex', lambda tmp: _npz(tmp, u=np.zeros((N, 1)) + 1j), 'u'),
    ('u_datetime64', lambda tmp: _npz(tmp, u=np.arange(N).astype('datetime64[ms]').reshape(N, 1)),
     'u'),
    ('y_bool', lambda tmp: _probe(y=np.zeros((N, 1), bool)), 'y'),
    ('one_sample', lambda tmp: _npz(tmp, u=np.zeros((1, 1)), y=np.zeros((1, 1))), 'u'),
    ('four_samples', lambda tmp: train(ProbeData(np.ones((4, 1)), np.ones((4, 1)), 0.001),
                                       _config()), 'data'),
    ('last_segment_shorter_than_decimation', lambda tmp: _last_segment_short(tmp, _config()),
     'segments'),
    ('ts_1e_minus_300', lambda tmp: _probe(ts=1e-300), 'ts'),
    ('ts_complex', lambda tmp: _npz(tmp, ts=np.complex128(0.001)), 'ts'),
    ('meta_nested_100000_deep', _deep_meta, 'meta'),
    ('npz_header_shape_1e9', _npz_huge_header, 'u'),
    ('too_short_for_order', lambda tmp: train(plant_data(seconds=0.5), _config(order=200)), 'data'),
    ('constant_input', lambda tmp: train(ProbeData(np.ones((20000, 1)), 0.1 * np.ones((20000, 1)),
                                                   0.001), _config()), 'data'),
]

PARAM_CASES = [
    ('unknown_name', lambda tmp: _config(ordr=10), 'ordr'),
    ('unknown_nested', lambda tmp: _config(passivity={'epsilon': 1e-3}), 'passivity.epsilon'),
    ('order_wrong_type', lambda tmp: _config(order='ten'), 'order'),
    ('order_float', lambda tmp: _config(order=2.5), 'order'),
    ('order_zero', lambda tmp: _config(order=0), 'order'),
    ('order_negative', lambda tmp: _config(order=-3), 'order'),
    ('rho_one', lambda tmp: _config(passivity={'rho': 1.0}), 'passivity.rho'),
    ('rho_zero', lambda tmp: _config(passivity={'rho': 0.0}), 'passivity.rho'),
    ('eps_negative', lambda tmp: _config(passivity={'eps': -1e-6}), 'passivity.eps'),
    ('grid_M_one', lambda tmp: _config(passivity={'grid_M': 1}), 'passivity.grid_M'),
    ('enforce_not_bool', lambda tmp: _config(passivity={'enforce': 'yes'}), 'passivity.enforce'),
    ('ts_nonpositive', lambda tmp: _config(ts=0.0), 'ts'),
    ('unknown_baseline', lambda tmp: _config(baselines=['lqr']), 'baselines'),
    ('reference_kind', lambda tmp: _config(reference_model={'kind': 'third_order'}),
     'reference_model.kind'),
    ('reference_unstable', lambda tmp: train(plant_data(seconds=2.0), _config(
        reference_model={'kind': 'tf', 'num': [1.0], 'den': [1.0, -1.0]})), 'reference_model.den'),
    ('reference_improper', lambda tmp: train(plant_data(seconds=2.0), _config(
        reference_model={'kind': 'tf', 'num': [1.0, 0.0, 1.0], 'den': [1.0, 1.0]})),
     'reference_model.num'),
    ('reference_biproper', lambda tmp: train(plant_data(seconds=2.0), _config(
        reference_model={'kind': 'tf', 'num': [1.0, 1.0], 'den': [1.0, 2.0]})), 'reference_model.num'),
    ('no_trainer_section', lambda tmp: _yaml_file(tmp, 'trainr:\n  ros__parameters: {order: 9}\n'),
     'config'),
    ('integer_node_key', lambda tmp: _yaml_file(tmp, '1: {ros__parameters: {order: 9}}\n'), 'config'),
    ('null_node_key', lambda tmp: _yaml_file(tmp, '~: {ros__parameters: {order: 9}}\n'), 'config'),
    ('integer_parameter_key', lambda tmp: _yaml_file(tmp, 'trainer: {ros__parameters: {1: 9}}\n'),
     'config.trainer.ros__parameters'),
    ('null_parameter_key', lambda tmp: _yaml_file(
        tmp, 'trainer: {ros__parameters: {passivity: {~: 9}}}\n'),
     'config.trainer.ros__parameters.passivity'),
    ('binary_config', lambda tmp: _yaml_file(tmp, bytes(range(256)) * 4), 'config'),
    ('recursive_alias', lambda tmp: _yaml_file(tmp, 'trainer: &t {ros__parameters: {x: *t}}\n'),
     'config'),
    ('billion_laughs', lambda tmp: _yaml_file(tmp, _LAUGHS), 'config'),
    ('invalid_yaml', lambda tmp: _yaml_file(tmp, 'trainer:\n  ros__parameters: {order: [1, 2\n'),
     'config'),
    ('tf_30_poles', lambda tmp: train(plant_data(seconds=2.0), _config(
        reference_model={'kind': 'tf', 'num': [1.0], 'den': list(np.poly(-np.arange(1.0, 31.0)))})),
     'reference_model.den'),
    ('tau_1e300', lambda tmp: train(plant_data(seconds=2.0), _config(
        reference_model={'kind': 'first_order', 'tau': 1e300})), 'reference_model.tau'),
    ('tau_1e_minus_300', lambda tmp: train(plant_data(seconds=2.0), _config(
        reference_model={'kind': 'first_order', 'tau': 1e-300})), 'reference_model.tau'),
    ('tau_below_nyquist', lambda tmp: train(plant_data(seconds=2.0), _config(
        reference_model={'kind': 'first_order', 'tau': 1e-4})), 'reference_model.tau'),
    ('wn_1e300', lambda tmp: train(plant_data(seconds=2.0), _config(
        reference_model={'kind': 'second_order', 'wn': 1e300, 'zeta': 0.7})), 'reference_model.wn'),
    ('certificate_grid_2_32', lambda tmp: _config(passivity={'certificate_grid': 2 ** 32}),
     'passivity.certificate_grid'),
    ('grid_M_1e9', lambda tmp: _config(passivity={'grid_M': 10 ** 9}), 'passivity.grid_M'),
    ('max_rounds_huge', lambda tmp: _config(passivity={'max_rounds': 10 ** 9}), 'passivity.max_rounds'),
    ('order_20000_on_420_s', lambda tmp: train(ProbeData(
        np.random.default_rng(0).normal(size=(420 * 200, 1)),
        np.random.default_rng(1).normal(size=(420 * 200, 1)), 0.005), _config(order=20000)), 'order'),
    ('order_1500_on_7_channels', lambda tmp: train(ProbeData(
        np.zeros((7000, 7)), np.zeros((7000, 7)), 0.005), _config(order=1500)), 'order'),
    ('pid_ts_not_a_multiple', lambda tmp: train(plant_data(seconds=2.0), _config(
        baselines=['pid'], pid={'ts': 0.0015})), 'pid.ts'),
    ('pid_fit_ts_not_a_multiple', lambda tmp: train(plant_data(seconds=2.0), _config(
        baselines=['pid'], pid={'fit_ts': 0.0025})), 'pid.fit_ts'),
    ('controller_rate_zero', lambda tmp: CONTROLLER_SCHEMA.validate({'rate_hz': 0.0}), 'rate_hz'),
    ('controller_rate_type', lambda tmp: CONTROLLER_SCHEMA.validate({'rate_hz': 'fast'}), 'rate_hz'),
    ('controller_unknown', lambda tmp: CONTROLLER_SCHEMA.validate({'rate': 200.0}), 'rate'),
    ('controller_energy_zero', lambda tmp: CONTROLLER_SCHEMA.validate({'energy_bound': 0.0}),
     'energy_bound'),
    ('unknown_joint', lambda tmp: ControllerConfig(joints=('fr3_joint8',)), 'joints'),
    ('repeated_joint', lambda tmp: ControllerConfig(joints=('fr3_joint7', 'fr3_joint7')), 'joints'),
    # The probe (and so the trainer) saw one joint, the controller node is set up for two.
    ('joint_lists_differ', lambda tmp: VelocityControllerRuntime(ControllerConfig(
        joints=('fr3_joint6', 'fr3_joint7'))).load(_pi_spec(nc=1)), 'nc'),
    ('controller_ts_differs_from_rate', lambda tmp: VelocityControllerRuntime(ControllerConfig(
        rate_hz=1000.0)).load(_pi_spec()), 'ts'),
]


def _pi_spec(nc=1, kp=0.5, ki=5.0):
    return ControllerSpec(kind='ifir', ts=0.005, nc=nc, order=1, H=kp * np.eye(nc)[None],
                          Gamma=ki * np.eye(nc), passivity={'certified': True})


def _controller_doc():
    return {'kind': 'ifir', 'ts': 0.005, 'nc': 1, 'order': 3, 'H': [[[0.5]], [[0.1]], [[0.05]]],
            'Gamma': [[2.0]], 'passivity': {'certified': True}}


def _load_doc(tmp, edit, int_key=False):
    doc = _controller_doc()
    edit(doc)
    path = tmp / 'c.yaml'
    text = yaml.safe_dump(doc)
    # safe_dump quotes the key '1'; the file under test has the integer key 1.
    path.write_text(text.replace("'1': 2", '1: 2') if int_key else text)
    return load_controller(path)


def _mimo_gamma(gamma):
    def edit(doc):
        doc.update(nc=2, order=1, H=[[[1.0, 0.0], [0.0, 1.0]]], Gamma=gamma)
    return edit


FILE_CASES = [
    ('missing_kind', lambda tmp: _load_doc(tmp, lambda d: d.pop('kind')), 'kind'),
    ('missing_order', lambda tmp: _load_doc(tmp, lambda d: d.pop('order')), 'order'),
    ('missing_gamma', lambda tmp: _load_doc(tmp, lambda d: d.pop('Gamma')), 'Gamma'),
    ('H_count', lambda tmp: _load_doc(tmp, lambda d: d['H'].pop()), 'H'),
    ('H_shape', lambda tmp: _load_doc(tmp, lambda d: d['H'].__setitem__(1, [[0.1, 0.2]])), 'H[1]'),
    ('H_text', lambda tmp: _load_doc(tmp, lambda d: d['H'].__setitem__(2, 'abc')), 'H[2]'),
    ('gamma_not_symmetric', lambda tmp: _load_doc(tmp, _mimo_gamma([[1.0, 0.5], [0.0, 1.0]])),
     'Gamma'),
    ('gamma_indefinite', lambda tmp: _load_doc(tmp, _mimo_gamma([[1.0, 2.0], [2.0, 1.0]])), 'Gamma'),
    ('ts_string', lambda tmp: _load_doc(tmp, lambda d: d.__setitem__('ts', '5ms')), 'ts'),
    ('nc_bool', lambda tmp: _load_doc(tmp, lambda d: d.__setitem__('nc', True)), 'nc'),
    ('passivity_not_mapping', lambda tmp: _load_doc(tmp, lambda d: d.__setitem__('passivity', [1])),
     'passivity'),
    ('not_a_mapping', lambda tmp: (tmp / 'c.yaml').write_text('- 1\n- 2\n')
     and load_controller(tmp / 'c.yaml'), 'controller'),
    ('passivity_grid_text', lambda tmp: _load_doc(tmp, _passivity(grid='fine')), 'passivity.grid'),
    ('passivity_grid_negative', lambda tmp: _load_doc(tmp, _passivity(grid=-4)), 'passivity.grid'),
    ('passivity_grid_2_40', lambda tmp: _load_doc(tmp, _passivity(grid=2 ** 40)), 'passivity.grid'),
    ('passivity_grid_float', lambda tmp: _load_doc(tmp, _passivity(grid=65536.5)), 'passivity.grid'),
    ('passivity_grid_list', lambda tmp: _load_doc(tmp, _passivity(grid=[1, 2])), 'passivity.grid'),
    ('passivity_certified_text', lambda tmp: _load_doc(tmp, _passivity(certified='yes')),
     'passivity.certified'),
    ('passivity_bound_text', lambda tmp: _load_doc(tmp, _passivity(bound='big')), 'passivity.bound'),
    ('passivity_integer_key', lambda tmp: _load_doc(tmp, _passivity(**{'1': 2}), int_key=True),
     'passivity'),
    ('order_above_limit', lambda tmp: _load_doc(tmp, lambda d: d.__setitem__('order', 10 ** 6)),
     'order'),
    ('nc_above_limit', lambda tmp: _load_doc(tmp, lambda d: d.__setitem__('nc', 10 ** 6)), 'nc'),
    ('reference_model_kind', lambda tmp: _load_doc(tmp, lambda d: d.__setitem__(
        'reference_model', {'kind': 'third_order'})), 'reference_model.kind'),
    ('reference_model_tau_negative', lambda tmp: _load_doc(tmp, lambda d: d.__setitem__(
        'reference_model', {'kind': 'first_order', 'tau': -0.05})), 'reference_model.tau'),
    ('reference_model_den_text', lambda tmp: _load_doc(tmp, lambda d: d.__setitem__(
        'reference_model', {'kind': 'tf', 'num': [1.0], 'den': ['s', 1.0]})), 'reference_model.den'),
    ('reference_model_not_mapping', lambda tmp: _load_doc(tmp, lambda d: d.__setitem__(
        'reference_model', 'first_order')), 'reference_model'),
    ('training_not_mapping', lambda tmp: _load_doc(tmp, lambda d: d.__setitem__('training', [1])),
     'training'),
]


def _passivity(**fields):
    def edit(doc):
        doc['passivity'].update(fields)
    return edit


def _runtime(**kw):
    rt = VelocityControllerRuntime(ControllerConfig(**kw))
    rt.load(_pi_spec())
    return rt


MESSAGE_CASES = [
    ('state_six_joints', lambda tmp: _runtime().on_state(0.0, np.zeros(6), np.zeros(6)), 'state'),
    ('state_nan', lambda tmp: _runtime().on_state(0.0, np.zeros(7), np.r_[np.zeros(6), np.nan]),
     'state'),
    ('state_missing_joint', lambda tmp: joint_state_by_name(
        JOINT_NAMES[:6] + ('panda_joint7',), np.zeros(7), np.zeros(7), JOINT_NAMES), 'name'),
    ('state_repeated_joint', lambda tmp: joint_state_by_name(
        JOINT_NAMES[:6] + ('fr3_joint1',), np.zeros(7), np.zeros(7), JOINT_NAMES), 'name'),
    ('state_short_velocity', lambda tmp: joint_state_by_name(
        JOINT_NAMES, np.zeros(7), np.zeros(3), JOINT_NAMES), 'velocity'),
    ('state_out_of_order_stamp', lambda tmp: _stale_state(), 'stamp'),
    ('reference_out_of_order_stamp', lambda tmp: _stale_reference(), 'stamp'),
    ('reference_nan', lambda tmp: _runtime().on_joint_reference(0.0, ['fr3_joint7'], [np.nan]),
     'velocity'),
    ('reference_unknown_joint', lambda tmp: _runtime().on_joint_reference(
        0.0, ['elbow'], [0.1]), 'name'),
    ('reference_names_values_differ', lambda tmp: _runtime().on_joint_reference(
        0.0, ['fr3_joint7'], [0.1, 0.2]), 'velocity'),
    ('reference_array_wrong_length', lambda tmp: _runtime().on_joint_reference(
        0.0, None, [0.1, 0.2]), 'velocity'),
    ('twist_inf', lambda tmp: VelocityControllerRuntime(ControllerConfig(
        space='cartesian')).on_twist_reference(0.0, [0.0, np.inf, 0.0]), 'twist'),
    ('twist_to_joint_controller', lambda tmp: _runtime().on_twist_reference(0.0, [0.0, 0.0, 0.1]),
     'reference'),
]


def _stale_state():
    rt = _runtime()
    rt.on_state(1.0, np.zeros(7), np.zeros(7))
    rt.on_state(0.999, np.zeros(7), np.zeros(7))


def _stale_reference():
    rt = _runtime()
    rt.on_joint_reference(1.0, ['fr3_joint7'], [0.1])
    rt.on_joint_reference(0.5, ['fr3_joint7'], [0.3])


ALL_CASES = PROBE_CASES + PARAM_CASES + FILE_CASES + MESSAGE_CASES


def test_the_table_has_at_least_thirty_cases():
    assert len(ALL_CASES) >= 30
    assert len({c[0] for c in ALL_CASES}) == len(ALL_CASES)


@pytest.mark.parametrize('make, field', [c[1:] for c in ALL_CASES], ids=[c[0] for c in ALL_CASES])
def test_bad_input_names_the_field(tmp_path, make, field):
    with pytest.raises(InputError) as exc:
        make(tmp_path)
    assert exc.value.field == field, str(exc.value)
    # The message is one line: what a CLI prints.
    assert '\n' not in str(exc.value) and str(exc.value).startswith(f'{field}: ')


def test_forged_certificate_on_a_non_passive_controller_is_caught(tmp_path):
    """The file says certified: true, but H_0 < 0: the runtime's own check refuses it."""
    forged = _controller_doc()
    forged['H'] = [[[-0.5]], [[0.1]], [[0.05]]]
    forged['passivity'] = {'certified': True, 'min_eig_F': 1.0, 'bound': 1.0, 'grid': 65536}
    path = tmp_path / 'forged.yaml'
    path.write_text(yaml.safe_dump(forged))
    rt = VelocityControllerRuntime(ControllerConfig())
    with pytest.raises(NotPassiveError, match='passivity certificate fails'):
        rt.load(load_controller(path))
    assert rt.controller is None and rt.counts['rejected_loads'] == 1


@pytest.mark.parametrize('values, reason', [
    ([0.0] * 6, 'wrong_length'), ([0.0] * 8, 'wrong_length'), ([0.0] * 6 + [np.nan], 'non_finite'),
    ([np.inf] + [0.0] * 6, 'non_finite'), (['a'] * 7, 'wrong_length'),
    ([1e308, 1e308] + [0.0] * 5, 'over_limit'), ([0.0] * 6 + [12.5], 'over_limit'),
    ([-1e300] + [0.0] * 6, 'over_limit'),
], ids=['six', 'eight', 'nan', 'inf', 'text', 'huge_finite', 'joint7_above_12_nm', 'minus_1e300'])
def test_bad_effort_command_dropped_and_last_valid_held(values, reason):
    class Sim:
        error = None

        def step(self, tau):
            self.tau = np.array(tau)
            return tau

    core = BridgeCore(Sim())
    good = np.arange(7.0)
    assert core.on_command(good)
    assert not core.on_command(values)
    assert core.last_drop_reason == reason and core.dropped[reason] == 1
    np.testing.assert_array_equal(core.tick(), good)


def test_reordered_joint_state_is_put_in_joint_order():
    perm = [6, 0, 5, 1, 4, 2, 3]
    q, dq = np.arange(7.0), -np.arange(7.0)
    names = [JOINT_NAMES[i] for i in perm] + ['fr3_finger_joint1']
    q2, dq2 = joint_state_by_name(names, np.r_[q[perm], 9.0], np.r_[dq[perm], 9.0], JOINT_NAMES)
    np.testing.assert_array_equal(q2, q)
    np.testing.assert_array_equal(dq2, dq)


def test_reference_beyond_the_reference_limit_is_refused_and_counted():
    rt = _runtime()
    lim = rt.config.reference_limit[6]
    rt.on_joint_reference(0.0, ['fr3_joint7'], [0.5 * lim])
    with pytest.raises(InputError) as err:
        rt.on_joint_reference(0.1, ['fr3_joint7'], [-5 * lim])
    assert err.value.field == 'velocity' and 'reference_limit' in err.value.message
    assert rt.reference(0.1)[0] == 0.5 * lim   # the last valid reference holds
    assert rt.counts['reference_refused'] == 1 and rt.counts['references'] == 1


# -- the CLI: exit 2, one line naming the field, the output directory untouched ---------------------
def _cli_inputs(tmp, case):
    data, cfg = tmp / 'probe.npz', tmp / 'exp.yaml'
    params = {'order': 10, 'baselines': []}
    if case == 'nan':
        p = plant_data(seconds=3.0)
        p.y[2321, 0] = np.nan
        np.savez(data, u=p.u, y=p.y, ts=p.ts)
    else:
        save_probe_data(data, plant_data(seconds=3.0))
    if case == 'truncated':
        data.write_bytes(data.read_bytes()[:1000])
    if case == 'rho':
        params['passivity'] = {'rho': 1.5}
    if case == 'unknown':
        params['grid'] = 10
    if case == 'short':
        params['order'] = 400
    cfg.write_text(yaml.safe_dump({'trainer': {'ros__parameters': params}}))
    return data, cfg


@pytest.mark.parametrize('case, field', [
    ('nan', 'y[2321, 0]'), ('truncated', 'data'), ('rho', 'passivity.rho'), ('unknown', 'grid'),
    ('short', 'data'),
])
def test_cli_bad_input_exits_2_in_one_line_and_keeps_the_old_output(tmp_path, capsys, case, field):
    data, cfg = _cli_inputs(tmp_path, case)
    out = tmp_path / 'out'
    out.mkdir()
    save_controller(out / 'ifir.yaml', _pi_spec())
    before = (out / 'ifir.yaml').read_bytes()
    code = train_cli.main(['--data', str(data), '--config', str(cfg), '--out', str(out), '--quiet'])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count('\n') == 1 and err.startswith(f'ifir_train: error: {field}: ')
    assert (out / 'ifir.yaml').read_bytes() == before and sorted(p.name for p in out.iterdir()) == [
        'ifir.yaml']


def test_cli_process_exit_code_and_no_traceback(tmp_path):
    data, cfg = _cli_inputs(tmp_path, 'nan')
    run = subprocess.run([sys.executable, '-m', 'ifir_ros.train_cli', '--data', str(data), '--config',
                          str(cfg), '--out', str(tmp_path / 'out')], capture_output=True, text=True,
                         timeout=60)
    assert run.returncode == 2
    assert run.stderr.strip().splitlines() == ['ifir_train: error: y[2321, 0]: not finite']
    assert not (tmp_path / 'out').exists()
