"""Probe .npz and controller .yaml round trips and each validation error."""
import os

import numpy as np
import pytest
import yaml

from ifir_ros.core.errors import InputError
from ifir_ros.core.controllers.spec import ControllerSpec, make_controller
from ifir_ros.core.probe_data import ProbeData
from ifir_ros.formats.controller_file import controller_from_file, load_controller, save_controller
from ifir_ros.formats.probe_file import load_probe_data, save_probe_data
from ifir_ros.core.controllers.ifir import IFIRController, ifir_filter
from ifir_ros.core.controllers.pid import PIDController


def _probe(n=100, nc=2, seed=0):
    rng = np.random.default_rng(seed)
    return ProbeData(rng.normal(size=(n, nc)), rng.normal(size=(n, nc)), 0.001,
                     np.array([0, 40], dtype=np.int64), {'robot': 'fr3', 'payload': 'strip'})


def test_probe_round_trip(tmp_path):
    p = tmp_path / 'probe.npz'
    d = _probe()
    save_probe_data(p, d)
    assert os.listdir(tmp_path) == ['probe.npz']        # no temp file left behind
    back = load_probe_data(p)
    np.testing.assert_array_equal(back.u, d.u)
    np.testing.assert_array_equal(back.y, d.y)
    assert back.ts == 0.001 and back.meta == d.meta
    assert back.segments.dtype == np.int64 and list(back.segments) == [0, 40]
    with np.load(p) as z:                               # the contract's raw keys and types
        assert z['u'].shape == (100, 2) and z['ts'].shape == () and z['meta'].dtype.kind == 'U'


def test_probe_1d_accepted(tmp_path):
    p = tmp_path / 'a.npz'
    np.savez(p, u=np.ones(10), y=np.zeros(10), ts=0.005)
    d = load_probe_data(p)
    assert d.u.shape == (10, 1) and d.segments is None and d.meta == {}


def test_probe_joint_record_round_trip(tmp_path):
    rng = np.random.default_rng(4)
    q, dq, tau = (rng.normal(size=(100, 7)) for _ in range(3))
    d = ProbeData(rng.normal(size=(100, 3)), rng.normal(size=(100, 3)), 0.001, q=q, dq=dq, tau_cmd=tau)
    save_probe_data(tmp_path / 'p.npz', d)
    back = load_probe_data(tmp_path / 'p.npz')
    assert back.has_joint_record
    for key, value in (('q', q), ('dq', dq), ('tau_cmd', tau)):
        np.testing.assert_array_equal(getattr(back, key), value)
    save_probe_data(tmp_path / 'bare.npz', _probe())
    with np.load(tmp_path / 'bare.npz') as z:                # without one, no keys for it
        assert not {'q', 'dq', 'tau_cmd'} & set(z.files)
    assert not load_probe_data(tmp_path / 'bare.npz').has_joint_record


def _write(path, **arrays):
    base = dict(u=np.ones((10, 2)), y=np.zeros((10, 2)), ts=np.float64(0.001))
    base.update(arrays)
    np.savez(path, **{k: v for k, v in base.items() if v is not None})


@pytest.mark.parametrize('arrays,field', [
    (dict(u=None), 'u'),
    (dict(ts=None), 'ts'),
    (dict(y=np.zeros((9, 2))), 'y'),
    (dict(y=np.zeros((10, 3))), 'y'),
    (dict(u=np.ones((10, 2, 1))), 'u'),
    (dict(ts=np.float64(0.0)), 'ts'),
    (dict(ts=np.float64(np.nan)), 'ts'),
    (dict(segments=np.array([0, 5, 5])), 'segments'),
    (dict(segments=np.array([0, 10])), 'segments'),
    (dict(segments=np.array([0.0, 5.0])), 'segments'),
    (dict(meta=np.array('{not json')), 'meta'),
    (dict(q=np.zeros((10, 7)), dq=np.zeros((10, 7))), 'tau_cmd'),
    (dict(dq=np.zeros((10, 7))), 'q'),
    (dict(q=np.zeros((10, 7)), dq=np.zeros((10, 6)), tau_cmd=np.zeros((10, 7))), 'dq'),
    (dict(q=np.zeros((9, 7)), dq=np.zeros((9, 7)), tau_cmd=np.zeros((9, 7))), 'q'),
    (dict(q=np.zeros((10, 7)), dq=np.zeros((10, 7)), tau_cmd=np.full((10, 7), 'a')), 'tau_cmd'),
], ids=['no_u', 'no_ts', 'len', 'nc', 'ndim', 'ts0', 'ts_nan', 'seg_order', 'seg_range',
        'seg_float', 'meta', 'joints_no_tau', 'joints_no_q', 'joints_width', 'joints_len',
        'joints_text'])
def test_probe_validation(tmp_path, arrays, field):
    p = tmp_path / 'bad.npz'
    _write(p, **arrays)
    with pytest.raises(InputError) as exc:
        load_probe_data(p)
    assert exc.value.field == field


def test_probe_first_nonfinite_index(tmp_path):
    y = np.zeros((2000, 2))
    y[1234, 0] = np.nan
    y[1500, 1] = np.inf
    p = tmp_path / 'nan.npz'
    _write(p, u=np.ones((2000, 2)), y=y)
    with pytest.raises(InputError) as exc:
        load_probe_data(p)
    assert exc.value.field == 'y[1234, 0]'
    dq = np.zeros((2000, 7))
    dq[77, 3] = np.inf
    _write(p, u=np.ones((2000, 2)), y=np.zeros((2000, 2)), q=np.zeros((2000, 7)), dq=dq,
           tau_cmd=np.zeros((2000, 7)))
    with pytest.raises(InputError) as exc:
        load_probe_data(p)
    assert exc.value.field == 'dq[77, 3]'


def test_probe_truncated_and_missing(tmp_path):
    p = tmp_path / 'probe.npz'
    save_probe_data(p, _probe(n=5000))
    raw = p.read_bytes()
    p.write_bytes(raw[:len(raw) // 2])
    with pytest.raises(InputError) as exc:
        load_probe_data(p)
    assert exc.value.field == 'data'
    p.write_bytes(b'garbage')
    with pytest.raises(InputError, match='data'):
        load_probe_data(p)
    with pytest.raises(InputError, match='data'):
        load_probe_data(tmp_path / 'nope.npz')


def _ifir_spec(m=6, nc=2, seed=1):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(nc, nc))
    return ControllerSpec(kind='ifir', ts=0.005, nc=nc, order=m, H=rng.normal(size=(m, nc, nc)),
                          Gamma=A @ A.T, reference_model={'kind': 'first_order', 'tau': 0.05},
                          passivity={'certified': True, 'min_eig_F': np.float64(1.2e-3)},
                          training={'samples': 36000})


def test_ifir_controller_round_trip(tmp_path):
    p = tmp_path / 'ifir.yaml'
    spec = _ifir_spec()
    save_controller(p, spec)
    raw = yaml.safe_load(p.read_text())
    assert raw['kind'] == 'ifir' and raw['order'] == 6 and raw['nc'] == 2
    assert raw['H'][3][1][0] == spec.H[3, 1, 0]           # H[k][i][j], exact float round trip
    assert raw['passivity']['min_eig_F'] == 1.2e-3
    back = load_controller(p)
    np.testing.assert_array_equal(back.H, spec.H)
    np.testing.assert_array_equal(back.Gamma, spec.Gamma)
    assert back.reference_model == spec.reference_model and back.passivity['certified'] is True
    ctrl = controller_from_file(p)
    assert isinstance(ctrl, IFIRController)
    e = np.random.default_rng(0).normal(size=(30, 2))
    np.testing.assert_allclose([ctrl.step(x) for x in e], ifir_filter(spec.H, spec.Gamma, 0.005, e),
                               atol=1e-12)


def test_pid_controller_round_trip(tmp_path):
    p = tmp_path / 'pid.yaml'
    spec = ControllerSpec(kind='pid', ts=0.001, nc=1, kp=np.array([[2.0]]), ki=np.array([[5.0]]),
                          kd=np.array([[0.1]]), derivative_filter_tau=0.01, u_clamp=[-3.0, 3.0])
    save_controller(p, spec)
    back = load_controller(p)
    assert back.u_clamp == [-3.0, 3.0] and back.derivative_filter_tau == 0.01
    ctrl = make_controller(back)
    assert isinstance(ctrl, PIDController)
    assert ctrl.step(10.0)[0] == 3.0                        # clamp carried over


def _doc():
    return {'kind': 'ifir', 'ts': 0.005, 'nc': 1, 'order': 4,
            'H': [[[0.5]], [[0.2]], [[0.1]], [[0.05]]], 'Gamma': [[2.0]],
            'reference_model': {'kind': 'first_order', 'tau': 0.05}, 'passivity': {}}


def _mutate(doc, key, value):
    if value is KeyError:
        del doc[key]
    elif key == 'H3':
        doc['H'][3] = value
    else:
        doc[key] = value
    return doc


@pytest.mark.parametrize('key,value,field,msg', [
    ('H', KeyError, 'H', 'missing'),
    ('Gamma', KeyError, 'Gamma', 'missing'),
    ('H3', [[1.0, 2.0]], 'H[3]', 'expected 1x1'),
    ('H3', [[float('nan')]], 'H[3][0, 0]', 'not finite'),
    ('order', 5, 'H', 'expected 5'),
    ('kind', 'lqr', 'kind', 'unknown'),
    ('ts', 0.0, 'ts', '> 0'),
    ('ts', -0.005, 'ts', '> 0'),
    ('nc', 2, 'H[0]', 'expected 2x2'),
    ('Gamma', [[-1.0]], 'Gamma', 'semidefinite'),
], ids=['no_H', 'no_Gamma', 'H_shape', 'H_nan', 'order', 'kind', 'ts0', 'ts_neg', 'nc', 'indefinite'])
def test_controller_validation(tmp_path, key, value, field, msg):
    p = tmp_path / 'c.yaml'
    p.write_text(yaml.safe_dump(_mutate(_doc(), key, value)))
    with pytest.raises(InputError, match=msg) as exc:
        load_controller(p)
    assert exc.value.field == field


def test_gamma_symmetry_and_psd_mimo(tmp_path):
    p = tmp_path / 'c.yaml'
    doc = _doc()
    doc.update(nc=2, H=[np.eye(2).tolist()] * 4, Gamma=[[1.0, 0.5], [0.4, 1.0]])
    p.write_text(yaml.safe_dump(doc))
    with pytest.raises(InputError, match='not symmetric'):
        load_controller(p)
    doc['Gamma'] = [[1.0, 2.0], [2.0, 1.0]]              # eigenvalues 3, -1
    p.write_text(yaml.safe_dump(doc))
    with pytest.raises(InputError, match='semidefinite'):
        load_controller(p)
    doc['Gamma'] = [[1.0, 1.0], [1.0, 1.0]]              # PSD, singular: accepted
    p.write_text(yaml.safe_dump(doc))
    assert load_controller(p).Gamma.shape == (2, 2)
    # An explicitly non-passive file (unconstrained baseline) keeps its general Gamma.
    doc.update(Gamma=[[1.0, 0.5], [0.4, -1.0]], passivity={'certified': False})
    p.write_text(yaml.safe_dump(doc))
    np.testing.assert_array_equal(load_controller(p).Gamma, doc['Gamma'])


def test_corrupt_yaml_and_missing_file(tmp_path):
    p = tmp_path / 'c.yaml'
    p.write_text('kind: [ifir\n')
    with pytest.raises(InputError, match='controller'):
        load_controller(p)
    p.write_text('- just a list\n')
    with pytest.raises(InputError, match='controller'):
        load_controller(p)
    with pytest.raises(InputError, match='controller'):
        load_controller(tmp_path / 'none.yaml')


def test_pid_validation(tmp_path):
    p = tmp_path / 'pid.yaml'
    doc = {'kind': 'pid', 'ts': 0.001, 'nc': 1, 'kp': [[1.0]], 'ki': [[1.0]], 'kd': [[0.0]],
           'u_clamp': [2.0, 1.0]}
    p.write_text(yaml.safe_dump(doc))
    with pytest.raises(InputError, match='u_clamp'):
        load_controller(p)
    del doc['u_clamp']
    del doc['kd']
    p.write_text(yaml.safe_dump(doc))
    with pytest.raises(InputError, match='kd'):
        load_controller(p)


# -- controller files are read only from regular files, and only up to the size bound ----------
def _returns_within(seconds, fn, *args):
    """What ``fn(*args)`` returns or raises, or an AssertionError when it is still blocked after
    ``seconds`` (a reader waiting on a FIFO)."""
    import threading
    out = {}

    def run():
        try:
            out['value'] = fn(*args)
        except BaseException as exc:  # noqa: BLE001 - handed to the test
            out['error'] = exc
    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    thread.join(seconds)
    return thread, out


@pytest.mark.parametrize('kind', ['fifo', 'dev_zero', 'directory'])
def test_controller_reader_refuses_non_regular_files_at_once(tmp_path, kind):
    from ifir_ros.formats.controller_file import check_controller_path
    path = {'fifo': tmp_path / 'c.yaml', 'dev_zero': '/dev/zero', 'directory': tmp_path}[kind]
    if kind == 'fifo':
        os.mkfifo(path)
    thread, out = _returns_within(5.0, load_controller, path)
    if thread.is_alive():   # blocked on a FIFO without writer: release it before failing
        os.close(os.open(path, os.O_WRONLY | os.O_NONBLOCK))
        thread.join(5.0)
        pytest.fail(f'load_controller({path}) still blocked after 5 s')
    error = out.get('error')
    assert isinstance(error, InputError) and error.field == 'controller', out
    assert 'not a regular file' in error.message and str(path) in error.message, error
    # The same verdict without opening it (what the controller node asks at a parameter set).
    with pytest.raises(InputError, match='not a regular file') as exc:
        check_controller_path(path, 'controller_file')
    assert exc.value.field == 'controller_file'


def test_controller_reader_bounds_what_it_reads(tmp_path, monkeypatch):
    from ifir_ros.formats import controller_file
    p = tmp_path / 'c.yaml'
    p.write_text(yaml.safe_dump(_doc()))
    size = p.stat().st_size
    monkeypatch.setattr(controller_file, 'MAX_FILE_BYTES', size)
    assert load_controller(p).order == 4                  # at the bound: read
    monkeypatch.setattr(controller_file, 'MAX_FILE_BYTES', size - 1)
    for check in (load_controller, controller_file.check_controller_path):
        with pytest.raises(InputError, match=f'{size} bytes') as exc:
            check(p)
        assert exc.value.field == 'controller'
    # A regular file whose reported size is 0 but which holds more (a /proc file): the read
    # itself stops at the bound instead of trusting the size.
    status = '/proc/self/status'
    assert os.path.getsize(status) == 0 and len(open(status, 'rb').read()) > 64
    monkeypatch.setattr(controller_file, 'MAX_FILE_BYTES', 64)
    with pytest.raises(InputError, match='more than 64 bytes') as exc:
        load_controller(status)
    assert exc.value.field == 'controller'


def test_update_message_decoding_matches_rclpy_and_is_bounded(monkeypatch):
    serialization = pytest.importorskip('rclpy.serialization')
    from std_msgs.msg import String
    from ifir_ros.formats import controller_file
    text = yaml.safe_dump(_doc())
    for t in (text, '', 'ä€𝄞 kind: ifir'):   # rclpy's own serializer is the reference
        assert controller_file.update_text(serialization.serialize_message(String(data=t))) == t
    data = serialization.serialize_message(String(data=text))
    assert controller_file.load_controller_message(data).order == 4
    for bad in (data[:6], data[:-2], b'\x07' + data[1:]):  # truncated, no NUL, not a CDR header
        with pytest.raises(InputError, match='std_msgs/String') as exc:
            controller_file.update_text(bad)
        assert exc.value.field == 'controller/update'
    monkeypatch.setattr(controller_file, 'MAX_UPDATE_BYTES', len(data) - 1)
    with pytest.raises(InputError, match=f'{len(data)} bytes refused') as exc:
        controller_file.load_controller_message(data)
    assert exc.value.field == 'controller/update'
    assert controller_file.MAX_UPDATE_BYTES < 8 << 20      # the 8 MiB message of the battery


def test_update_size_bound_is_above_the_largest_trainable_controller(tmp_path):
    """The bound against the largest file the trainer can write: the most taps x channels its Gram
    memory limit allows, here 7 joints, written with full-precision taps."""
    from ifir_ros.core.training.limits import MAX_GRAM_BYTES, gram_bytes
    from ifir_ros.formats.controller_file import MAX_UPDATE_BYTES
    nc = 7
    order = max(m for m in range(1, 3000) if gram_bytes(m, nc) <= MAX_GRAM_BYTES)
    rng = np.random.default_rng(1)
    H = -1e-3 * np.abs(rng.standard_normal((order, nc, nc))) / 3   # 16-17 significant digits
    H[0] = np.eye(nc)
    spec = ControllerSpec(kind='ifir', ts=0.005, nc=nc, order=order, H=H, Gamma=np.eye(nc),
                          passivity={'certified': True, 'grid': 1 << 20})
    save_controller(tmp_path / 'big.yaml', spec)
    size = (tmp_path / 'big.yaml').stat().st_size
    print(f'order {order} x {nc} joints: {size} bytes; bound {MAX_UPDATE_BYTES}')
    assert 2 * size < MAX_UPDATE_BYTES
