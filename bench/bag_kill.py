"""What a SIGKILL leaves of a probe bag: one rosbags writer for the whole bag against ProbeRecorder's
closed file per second (figures printed, nothing asserted).

Each writer runs in a child process that records SAMPLES samples of 1 ms (u, y, joint state,
command: 4 messages each), says so, and waits to be killed with SIGKILL; then this process reads
what is on disk.
Run: OPENBLAS_NUM_THREADS=1 .venv/bin/python bench/bag_kill.py
"""
import os
import subprocess
import sys
import tempfile
import textwrap

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

SAMPLES = 2500   # 2.5 s of probe data

ONE_WRITER = textwrap.dedent('''
    import sys, time, numpy as np
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore
    store = get_typestore(Stores.ROS2_JAZZY)
    F64 = 'std_msgs/msg/Float64MultiArray'
    layout = store.types['std_msgs/msg/MultiArrayLayout'](dim=[], data_offset=0)
    w = Writer(sys.argv[1], version=9, storage_plugin=StoragePlugin.MCAP)
    w.open()
    conns = [w.add_connection(t, F64, typestore=store)
             for t in ('/probe/u', '/probe/y', '/franka/joint_states', '/effort_controller/commands')]
    for k in range(int(sys.argv[2])):
        raw = store.serialize_cdr(store.types[F64](layout=layout, data=np.full(7, k, float)), F64)
        for c in conns:
            w.write(c, k * 1_000_000, raw)
    print('written', flush=True)
    time.sleep(60)
''')

ROLLED = textwrap.dedent('''
    import sys, time, numpy as np
    from ifir_ros.runtime.probe_recorder import ProbeRecorder
    rec = ProbeRecorder(sys.argv[1])
    z = np.zeros(7)
    for k in range(int(sys.argv[2])):
        rec.add(k * 1e-3, [k], [k], z, z, z, command=z)
    print('written', flush=True)
    time.sleep(60)
''')


def killed_after_writing(script, bag):
    env = dict(os.environ, PYTHONPATH=ROOT)
    proc = subprocess.Popen([sys.executable, '-c', script, bag, str(SAMPLES)], env=env,
                            stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == 'written'
    proc.kill()
    proc.wait()


def describe(bag):
    from ifir_ros.core.errors import InputError
    from ifir_ros.formats.probe_bag import read_probe_bag
    files = sorted(os.listdir(bag)) if os.path.isdir(bag) else []
    sizes = {f: os.path.getsize(os.path.join(bag, f)) for f in files}
    try:
        n = read_probe_bag(bag).u.shape[0]
        readable = f'{n} of {SAMPLES} samples readable'
    except InputError as exc:
        readable = f'unreadable ({exc})'
    return f'files {sizes}; {readable}'


def main():
    with tempfile.TemporaryDirectory() as tmp:
        for name, script in (('one rosbags writer', ONE_WRITER), ('ProbeRecorder', ROLLED)):
            bag = os.path.join(tmp, name.replace(' ', '_'))
            killed_after_writing(script, bag)
            print(f'{name}, SIGKILL after {SAMPLES} samples: {describe(bag)}')


if __name__ == '__main__':
    main()
