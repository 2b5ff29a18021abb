"""ProbeRecorder: kill-safe rosbag2 MCAP + .npz; read_probe_bag round trip and missing topics."""
import shutil

import numpy as np
import pytest

from ifir_ros.core.errors import InputError
from ifir_ros.formats.probe_file import load_probe_data
from ifir_ros.formats.probe_bag import read_probe_bag
from ifir_ros.runtime.probe_recorder import ProbeRecorder

N = 2600


def samples(n=N):
    rng = np.random.default_rng(3)
    u, y = rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
    q, dq, tau = rng.normal(size=(n, 7)), rng.normal(size=(n, 7)), rng.normal(size=(n, 7))
    return np.arange(n) * 0.001, u, y, q, dq, tau


def test_killed_recording_stays_readable_and_round_trip(tmp_path):
    t, u, y, q, dq, tau = samples()
    rec = ProbeRecorder(tmp_path / 'bag')
    rec.set_meta({'joints': ['fr3_joint7'], 'payload': 'strip'})
    for k in range(N):
        if k in (0, 1300):
            rec.start_segment()
        rec.add(t[k], u[k], y[k], q[k], dq[k], tau[k])
    # "Kill": the directory as it is now, without close().
    shutil.copytree(tmp_path / 'bag', tmp_path / 'killed')
    data = read_probe_bag(tmp_path / 'killed')
    n = len(data.u)
    assert N - 1000 <= n < N                                 # at most one second lost
    np.testing.assert_array_equal(data.u, u[:n])
    np.testing.assert_array_equal(data.y, y[:n])
    assert data.ts == 0.001 and data.meta['payload'] == 'strip'
    np.testing.assert_array_equal(data.segments, [0, 1300])
    npz = load_probe_data(tmp_path / 'killed' / 'probe.npz')
    assert len(npz.u) >= N - 1000
    np.testing.assert_array_equal(npz.u, u[:len(npz.u)])
    rec.close()
    full = read_probe_bag(tmp_path / 'bag')
    np.testing.assert_array_equal(full.u, u)
    np.testing.assert_array_equal(full.y, y)
    np.testing.assert_array_equal(load_probe_data(tmp_path / 'bag' / 'probe.npz').y, y)


def test_cartesian_record_carries_its_joint_record_in_bag_and_npz(tmp_path):
    t, u, y, q, dq, tau = samples(1500)
    command = tau + 1.0
    for space in ('cartesian', 'joint'):
        rec = ProbeRecorder(tmp_path / space)
        rec.set_meta({'space': space})
        for k in range(1500):
            rec.add(t[k], u[k], y[k], q[k], dq[k], tau[k], command=command[k])
        rec.close()
        for data in (read_probe_bag(tmp_path / space), load_probe_data(tmp_path / space / 'probe.npz')):
            assert data.has_joint_record == (space == 'cartesian')
            if space == 'cartesian':
                np.testing.assert_array_equal(data.q, q)
                np.testing.assert_array_equal(data.dq, dq)
                np.testing.assert_array_equal(data.tau_cmd, command)   # the command, not the measured tau
    rec = ProbeRecorder(tmp_path / 'uncommanded')             # samples without their command
    rec.set_meta({'space': 'cartesian'})
    for k in range(1500):
        rec.add(t[k], u[k], y[k], q[k], dq[k], tau[k], command=command[k] if k < 700 else None)
    rec.close()
    assert not read_probe_bag(tmp_path / 'uncommanded').has_joint_record
    assert not load_probe_data(tmp_path / 'uncommanded' / 'probe.npz').has_joint_record
    rec = ProbeRecorder(tmp_path / 'gripper')                 # states with two finger joints more
    rec.set_meta({'space': 'cartesian'})
    for k in range(1500):
        rec.add(t[k], u[k], y[k], np.r_[q[k], 0.0, 0.0], np.r_[dq[k], 0.0, 0.0], np.r_[tau[k], 0, 0],
                command=command[k])
    rec.close()
    for data in (read_probe_bag(tmp_path / 'gripper'), load_probe_data(tmp_path / 'gripper' / 'probe.npz')):
        assert not data.has_joint_record and len(data.u) == 1500    # still read, without it


def test_bag_names_qos_and_real_times_read_back_by_rosbags(tmp_path):
    import time
    from rosbags.interfaces import QosDurability, QosReliability
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore
    t, u, y, q, dq, tau = samples(1300)
    command = tau + 1.0
    before = time.time_ns()
    rec = ProbeRecorder(tmp_path / 'bag')
    for k in range(1300):
        rec.add(t[k], u[k], y[k], q[k], dq[k], tau[k], command=command[k])
    rec.close()
    after = time.time_ns()
    store = get_typestore(Stores.ROS2_JAZZY)
    with Reader(tmp_path / 'bag') as reader:
        names = sorted(c.topic for c in reader.connections)
        assert names == ['/effort_controller/commands', '/franka/joint_states', '/probe/u',
                         '/probe/y']
        for conn in reader.connections:
            (qos,) = conn.ext.offered_qos_profiles
            assert qos.reliability == QosReliability.RELIABLE, conn.topic
            assert qos.durability == QosDurability.VOLATILE and qos.depth == 10, conn.topic
        # Simulated sample times from 0: the log times start at the wall time of the first sample.
        assert before <= reader.start_time <= after
        start = reader.start_time
        assert reader.duration == 1_299_000_001   # rosbags: last log time - first + 1 ns
        by_topic = {}
        for c, stamp, raw in reader.messages():
            by_topic.setdefault(c.topic, []).append((stamp, store.deserialize_cdr(raw, c.msgtype)))
    assert {k: len(v) for k, v in by_topic.items()} == dict.fromkeys(names, 1300)
    stamp, msg = by_topic['/franka/joint_states'][123]
    assert stamp == start + 123_000_000
    assert msg.header.stamp.sec == 0 and msg.header.stamp.nanosec == 123_000_000
    np.testing.assert_array_equal(msg.position, q[123])
    np.testing.assert_array_equal(msg.effort, tau[123])
    assert list(msg.name) == [f'fr3_joint{i}' for i in range(1, 8)]
    np.testing.assert_array_equal(by_topic['/effort_controller/commands'][7][1].data, command[7])


def test_wall_time_samples_are_the_log_times(tmp_path):
    from rosbags.rosbag2 import Reader
    t, u, y, q, dq, tau = samples(20)
    t0 = 1.7e9
    rec = ProbeRecorder(tmp_path / 'bag')
    for k in range(20):
        rec.add(t0 + t[k], u[k], y[k], q[k], dq[k], tau[k])
    rec.close()
    with Reader(tmp_path / 'bag') as reader:
        assert reader.start_time == 1_700_000_000_000_000_000
        topics = {c.topic: c.msgcount for c in reader.connections}
    assert topics['/effort_controller/commands'] == 0   # no command given: none recorded
    assert read_probe_bag(tmp_path / 'bag').u.shape == (20, 3)


def test_bag_with_unslashed_topic_names_still_reads(tmp_path):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore
    store = get_typestore(Stores.ROS2_JAZZY)
    F64 = 'std_msgs/msg/Float64MultiArray'
    layout = store.types['std_msgs/msg/MultiArrayLayout'](dim=[], data_offset=0)
    with Writer(tmp_path / 'bag', version=9, storage_plugin=StoragePlugin.MCAP) as w:
        cu = w.add_connection('probe/u', F64, typestore=store)
        cy = w.add_connection('probe/y', F64, typestore=store)
        for k in range(3):
            msg = store.serialize_cdr(store.types[F64](layout=layout, data=np.full(1, k, float)), F64)
            w.write(cu, k * 1_000_000, msg)
            w.write(cy, k * 1_000_000, msg)
    data = read_probe_bag(tmp_path / 'bag')
    np.testing.assert_array_equal(data.u[:, 0], [0, 1, 2])


def test_missing_topic_is_a_clear_error(tmp_path):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore
    store = get_typestore(Stores.ROS2_JAZZY)
    F64 = 'std_msgs/msg/Float64MultiArray'
    with Writer(tmp_path / 'bag', version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c = w.add_connection('probe/u', F64, typestore=store)
        msg = store.types[F64](layout=store.types['std_msgs/msg/MultiArrayLayout'](dim=[],
                               data_offset=0), data=np.zeros(1))
        w.write(c, 0, store.serialize_cdr(msg, F64))
    with pytest.raises(InputError) as err:
        read_probe_bag(tmp_path / 'bag')
    assert err.value.field == 'probe/y'
    with pytest.raises(InputError) as err:
        read_probe_bag(tmp_path / 'nothing')
    assert err.value.field == 'path'
