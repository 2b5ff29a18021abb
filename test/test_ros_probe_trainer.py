"""Bridge + probe + trainer processes: the probe records a short multisine experiment into a bag
and .npz, announces it, the trainer trains on it and publishes a certified controller."""
import numpy as np
import pytest

pytest.importorskip('rclpy')

from std_msgs.msg import String  # noqa: E402

from ros_support import Graph, Recorder, write_params
from ifir_ros.formats.probe_file import load_probe_data
from ifir_ros.nodes.common import LATCHED_QOS
from ifir_ros.nodes.controller import spec_from_text
from ifir_ros.formats.probe_bag import read_probe_bag

DURATION = 2.0


def test_probe_records_announces_and_trainer_publishes_certified_controller(tmp_path):
    params = write_params(tmp_path / 'p.yaml', {
        'bridge': {'time_mode': 'lockstep', 'lockstep_period_ticks': 1, 'pose': 'joint_space'},
        'probe': {'space': 'joint', 'joints': ['fr3_joint7'], 'duration': DURATION,
                  'out_dir': str(tmp_path / 'probe')},
        'trainer': {'order': 20, 'ts': 0.005, 'out_dir': str(tmp_path / 'controllers')}})
    graph = Graph(tmp_path, params)
    got = {}
    try:
        rec = Recorder(graph, commands=False)
        graph.node.create_subscription(String, 'probe/done', lambda m: got.setdefault('done', m.data),
                                       LATCHED_QOS)
        graph.node.create_subscription(String, 'controller/update',
                                       lambda m: got.setdefault('update', m.data), LATCHED_QOS)
        graph.start('trainer')
        graph.start('bridge')
        # Matched before the probe starts: the lockstep bridge then waits for the probe, so the
        # recorder sees the run from its first tick (a late match saw 9 of 2000 states once).
        assert graph.spin_until(lambda: rec.state_sub.get_publisher_count() > 0, 30)
        graph.start('probe')
        # Both are latched (transient local); the trainer's update can reach us before probe/done.
        assert graph.spin_until(lambda: 'update' in got and 'done' in got, 60), \
            graph.log('trainer') + graph.log('probe')
    finally:
        graph.close()
    n = int(DURATION * 1000)
    data = load_probe_data(got['done'])
    assert data.u.shape == (n, 1) and data.ts == 0.001
    bag = read_probe_bag(tmp_path / 'probe')
    assert np.array_equal(bag.u, data.u) and np.array_equal(bag.y, data.y)
    # y is joint 7's measured velocity of the bridge's ticks 0 .. n-1 (the probe starts at once).
    # The test's own subscriber may drop states when the machine is loaded (keep-last history);
    # what matters is that every state it did receive is exactly what the probe recorded.
    dq7 = np.array([rec.states[k][1][6] for k in range(n) if k in rec.states])
    assert dq7.size > 0.1 * n
    idx = [k for k in range(n) if k in rec.states]
    assert np.array_equal(data.y[idx, 0], dq7)
    assert np.max(np.abs(data.y)) > 0.05  # the multisine moved the joint
    # The bag also holds the robot interface the probe drove, with real (wall) log times.
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore
    store = get_typestore(Stores.ROS2_JAZZY)
    with Reader(tmp_path / 'probe') as reader:
        assert {c.topic: c.msgcount for c in reader.connections} == {
            '/probe/u': n, '/probe/y': n, '/franka/joint_states': n,
            '/effort_controller/commands': n}
        assert reader.start_time > 1_600_000_000 * 10 ** 9
        conns = [c for c in reader.connections if c.topic == '/franka/joint_states']
        states = [store.deserialize_cdr(raw, c.msgtype) for c, _, raw in reader.messages(conns)]
    for k in idx[:50]:
        assert states[k].header.stamp.nanosec == k * 1_000_000   # simulated time in lockstep
        assert np.array_equal(states[k].effort, rec.states[k][2])  # tau_J as the bridge sent it
    spec = spec_from_text(got['update'])
    assert spec.kind == 'ifir' and spec.order == 20 and spec.passivity['certified'] is True
    assert (tmp_path / 'controllers' / 'ifir.yaml').is_file()
    assert 'probe done' in graph.log('probe') and 'probe 50 %' in graph.log('probe')


def test_failed_training_keeps_the_old_controller_and_says_why(tmp_path):
    from std_srvs.srv import Trigger
    params = write_params(tmp_path / 'p.yaml', {'trainer': {
        'data': str(tmp_path / 'missing.npz'), 'out_dir': str(tmp_path / 'controllers')}})
    graph = Graph(tmp_path, params)
    updates = []
    try:
        graph.node.create_subscription(String, 'controller/update', lambda m: updates.append(m.data),
                                       LATCHED_QOS)
        client = graph.node.create_client(Trigger, 'trainer/train')
        graph.start('trainer')
        assert graph.spin_until(client.service_is_ready, 30)
        future = client.call_async(Trigger.Request())
        assert graph.spin_until(future.done, 20)
        graph.spin_for(0.5)
    finally:
        graph.close()
    answer = future.result()
    assert not answer.success
    assert 'missing.npz' in answer.message and 'keeping the current controller' in answer.message
    assert updates == [] and not (tmp_path / 'controllers').exists()
