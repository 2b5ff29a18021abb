# recording.py - kill-safe rosbag2 (MCAP) + .npz recording of probe data, and reading it back
"""Probe recording that survives the process being killed.

The bag directory holds one MCAP file per ``roll_period`` (1 s) of data. A chunk is written as a
complete, closed MCAP file in a hidden staging directory, moved into the bag directory, and only
then is ``metadata.yaml`` rewritten (temp file + ``os.replace``) to list it. So at every instant the
directory is a valid rosbag2 bag, missing at most the chunk in progress. The ``.npz`` of
docs/interfaces.md is rewritten atomically after every chunk too. One rosbags writer for the whole
bag would not do: killed with SIGKILL it leaves an MCAP without its summary and footer and no
``metadata.yaml``, which rosbags refuses to read (``bench/bag_kill.py`` measures both).

Topics (`TOPICS`): ``/probe/u`` and ``/probe/y`` (std_msgs/msg/Float64MultiArray), the robot
interface the probe drove, ``/franka/joint_states`` (sensor_msgs/msg/JointState: the measured q,
dq and effort it received) and ``/effort_controller/commands`` (Float64MultiArray: the torque it
sent), each with its offered QoS profile. Header stamps are the sample times as the probe got them;
the bag's log times are wall time: the sample times themselves when they are wall time (a realtime
bridge stamps with its clock), else (simulated time from 0, lockstep) the wall time at the first
sample plus the sample time since it.
"""
import json
import math
import os
from pathlib import Path, PurePath
import shutil
import struct
import time

import numpy as np
import yaml

from ifir_ros.core.errors import InputError
from ifir_ros.core.robot.kinematics import JOINT_NAMES
from ifir_ros.core.probe_data import MAX_VALUES
from ifir_ros.formats.regular_file import check_regular_file, read_regular_file

__all__ = ['ProbeRecorder', 'read_probe_bag', 'TOPICS']

TOPICS = {'u': '/probe/u', 'y': '/probe/y', 'joint_states': '/franka/joint_states',
          'commands': '/effort_controller/commands'}
_LEGACY = {'/probe/u': 'probe/u', '/probe/y': 'probe/y'}   # names in bags without the leading /
_F64 = 'std_msgs/msg/Float64MultiArray'
_JS = 'sensor_msgs/msg/JointState'
_EPOCH_2001 = 978_307_200   # [s] sample times below this are simulated time, not wall time


def _offered_qos():
    """The package's reliable, volatile, keep-last-10 profile (nodes/common.py's STATE_QOS and
    COMMAND_QOS), with rosbag2's infinite deadline, lifespan and lease."""
    from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness,
                                    QosReliability, QosTime)
    never = QosTime(9223372036, 854775807)
    return [Qos(QosHistory.KEEP_LAST, 10, QosReliability.RELIABLE, QosDurability.VOLATILE, never,
                never, QosLiveliness.AUTOMATIC, never, False)]


def _typestore():
    from rosbags.typesys import Stores, get_typestore
    return get_typestore(Stores.ROS2_JAZZY)


def _ns(t):
    return int(round(float(t) * 1e9))


def _atomic_text(path, text):
    tmp = path.with_name(path.name + '.tmp')
    with open(tmp, 'w', encoding='utf8') as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


class ProbeRecorder:
    """Stream probe samples into a kill-safe rosbag2 MCAP directory and a .npz.

    Parameters
    ----------
    out_dir : str or Path
        Bag directory to create (must not exist, or be empty).
    npz_path : str or Path, optional
        Default ``out_dir/probe.npz``.
    ts : float
        Sample period written to the .npz [s].
    roll_period : float
        [s] of sample time per MCAP file (what a kill can lose at most).
    """

    def __init__(self, out_dir, npz_path=None, ts=0.001, roll_period=1.0):
        self.path = Path(out_dir)
        if self.path.exists() and any(self.path.iterdir()):
            raise InputError('out_dir', f'{self.path} exists and is not empty')
        self.path.mkdir(parents=True, exist_ok=True)
        self.npz_path = Path(npz_path) if npz_path is not None else self.path / 'probe.npz'
        self.ts = float(ts)
        self.roll_period = float(roll_period)
        self.store = _typestore()
        self._chunk = []
        self._chunk_t0 = None
        self._files = []       # per closed file: dict(path, start, end, count)
        self._topic_meta = None
        self._counts = {topic: 0 for topic in TOPICS.values()}
        self._u, self._y = [], []
        # [q, dq, command] (21,) per flushed sample while every one had its command for 7 joints:
        # the .npz's joint record. Not kept once the meta names another space than Cartesian.
        self._joints = []
        self._segments = []
        self.meta = {}
        self.closed = False
        self._log_offset = None   # [ns] bag log time minus sample time

    def mark_invalid(self, reason):
        """Mark the record invalid (``meta['invalid'] = reason`` in the .npz and the bag's
        metadata, rewritten now): the trainer refuses such a record."""
        self.meta['invalid'] = str(reason)
        if self._files:
            self._write_metadata()
            self._write_npz()

    def set_meta(self, meta):
        """Metadata dict (JSON-serialisable) written with every flush (an invalid mark stays)."""
        invalid = self.meta.get('invalid')
        self.meta = dict(meta)
        if invalid is not None:
            self.meta['invalid'] = invalid

    def start_segment(self):
        """Mark the next sample as the start of a new segment."""
        self._segments.append(len(self._u) + len(self._chunk))

    def add(self, t, u, y, q, dq, tau, command=None):
        """Append one sample: t [s], u (nc,), y (nc,), q, dq, tau (7,) measured, and the torque
        ``command`` (7,) sent on this state (recorded on ``/effort_controller/commands``)."""
        if self.closed:
            raise InputError('recorder', 'already closed')
        sample = (float(t), np.array(u, float).reshape(-1), np.array(y, float).reshape(-1),
                  np.array(q, float).reshape(-1), np.array(dq, float).reshape(-1),
                  np.array(tau, float).reshape(-1),
                  None if command is None else np.array(command, float).reshape(-1))
        if self._log_offset is None:
            self._log_offset = (0 if sample[0] >= _EPOCH_2001
                                else time.time_ns() - _ns(sample[0]))
        if self._chunk_t0 is None:
            self._chunk_t0 = sample[0]
        elif sample[0] - self._chunk_t0 >= self.roll_period - 1e-9:
            self.flush()
            self._chunk_t0 = sample[0]
        self._chunk.append(sample)

    def flush(self):
        """Write the pending chunk as one closed MCAP file, then metadata.yaml and the .npz."""
        if not self._chunk:
            return
        name = f'{self.path.name}_{len(self._files)}.mcap'
        self._write_chunk(name)
        for _, u, y, q, dq, _tau, command in self._chunk:
            self._u.append(u)
            self._y.append(y)
            if command is None or not len(q) == len(dq) == len(command) == 7:
                self._joints = None      # a sample without its command or 7 joints: no joint record
            elif self._joints is not None and self.meta.get('space', 'cartesian') == 'cartesian':
                self._joints.append(np.concatenate([q, dq, command]))
        self._chunk = []
        self._chunk_t0 = None
        self._write_metadata()
        self._write_npz()

    def _write_chunk(self, name):
        from rosbags.rosbag2 import StoragePlugin, Writer
        stage = self.path / '.staging'
        shutil.rmtree(stage, ignore_errors=True)
        writer = Writer(stage, version=9, storage_plugin=StoragePlugin.MCAP)
        writer.open()
        conns = {topic: writer.add_connection(topic, _JS if key == 'joint_states' else _F64,
                                              typestore=self.store,
                                              offered_qos_profiles=_offered_qos())
                 for key, topic in TOPICS.items()}
        count = 0
        for t, u, y, q, dq, tau, command in self._chunk:
            stamp = _ns(t) + self._log_offset
            writer.write(conns[TOPICS['u']], stamp, self._f64(u))
            writer.write(conns[TOPICS['y']], stamp, self._f64(y))
            writer.write(conns[TOPICS['joint_states']], stamp, self._joint_state(t, q, dq, tau))
            count += 3
            if command is not None:
                writer.write(conns[TOPICS['commands']], stamp, self._f64(command))
                count += 1
        writer.close()
        info = yaml.safe_load((stage / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
        if self._topic_meta is None:
            self._topic_meta = [x['topic_metadata'] for x in info['topics_with_message_count']]
        os.replace(stage / f'{stage.name}.mcap', self.path / name)
        shutil.rmtree(stage, ignore_errors=True)
        for x in info['topics_with_message_count']:
            self._counts[x['topic_metadata']['name']] += x['message_count']
        self._files.append({'path': name, 'start': _ns(self._chunk[0][0]) + self._log_offset,
                            'end': _ns(self._chunk[-1][0]) + self._log_offset, 'count': count})

    def _f64(self, values):
        msg = self.store.types[_F64]
        layout = self.store.types['std_msgs/msg/MultiArrayLayout'](dim=[], data_offset=0)
        return self.store.serialize_cdr(msg(layout=layout, data=np.asarray(values, float)), _F64)

    def _joint_state(self, t, q, dq, tau):
        types = self.store.types
        ns = _ns(t)
        stamp = types['builtin_interfaces/msg/Time'](sec=ns // 10**9, nanosec=ns % 10**9)
        header = types['std_msgs/msg/Header'](stamp=stamp, frame_id='')
        msg = types[_JS](header=header, name=list(JOINT_NAMES), position=q, velocity=dq,
                         effort=tau)
        return self.store.serialize_cdr(msg, _JS)

    def _write_metadata(self):
        start = self._files[0]['start']
        end = self._files[-1]['end']
        info = {
            'version': 9,
            'storage_identifier': 'mcap',
            'relative_file_paths': [f['path'] for f in self._files],
            'duration': {'nanoseconds': end - start},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': sum(f['count'] for f in self._files),
            'topics_with_message_count': [
                {'topic_metadata': tm, 'message_count': self._counts[tm['name']]}
                for tm in self._topic_meta],
            'compression_format': '',
            'compression_mode': '',
            'files': [{'path': f['path'], 'starting_time': {'nanoseconds_since_epoch': f['start']},
                       'duration': {'nanoseconds': f['end'] - f['start']},
                       'message_count': f['count']} for f in self._files],
            'custom_data': {'ifir_meta': json.dumps(self.meta),
                            'ifir_segments': json.dumps(self._segments or [0]),
                            'ifir_ts': repr(self.ts)},
            'ros_distro': 'jazzy',
        }
        _atomic_text(self.path / 'metadata.yaml',
                     yaml.safe_dump({'rosbag2_bagfile_information': info}, sort_keys=False))

    def _write_npz(self):
        from ifir_ros.core.probe_data import ProbeData
        from ifir_ros.formats.probe_file import save_probe_data
        u, y = np.vstack(self._u), np.vstack(self._y)
        segments = np.array([s for s in (self._segments or [0]) if s < len(u)], dtype=np.int64)
        joints = {}
        if self._joints and len(self._joints) == len(u) and self.meta.get('space') == 'cartesian':
            q, dq, command = np.split(np.vstack(self._joints), 3, axis=1)
            joints = {'q': q, 'dq': dq, 'tau_cmd': command}
        save_probe_data(self.npz_path, ProbeData(u=u, y=y, ts=self.ts, segments=segments,
                                                 meta=self.meta, **joints))

    def close(self, meta=None, segments=None):
        """Flush the last chunk. ``meta`` / ``segments`` (start indices) replace the running ones."""
        if meta is not None:
            self.set_meta(meta)
        if segments is not None:
            self._segments = [int(s) for s in segments]
        self.flush()
        if self._files:
            self._write_metadata()
            self._write_npz()
        self.closed = True


def read_probe_bag(path):
    """Read a probe bag directory into ``ProbeData``.

    Every file is checked to be a regular file before it is opened (a FIFO would block the read
    forever), ``metadata.yaml`` is parsed once with a bounded size, and each custom-data entry and
    each message is checked before it is used, so a bad bag is one InputError, in bounded time.
    Nothing in the directory is modified.

    Raises
    ------
    InputError
        ``path`` when it is no readable bag (no directory, ``metadata.yaml`` or a listed storage
        file missing, not a regular file, too large or not YAML); ``custom_data.ifir_meta`` (not a
        JSON object), ``custom_data.ifir_ts`` (not a positive number) or ``custom_data.ifir_segments``
        (not a JSON list of integers); ``probe/u`` or ``probe/y`` when that topic is missing, empty,
        of another message type or holds messages of differing widths; ``probe/u`` when the two
        topics' lengths differ; ``franka/joint_states`` / ``effort_controller/commands`` of
        another type in a Cartesian record.
    """
    from ifir_ros.core.probe_data import ProbeData
    path = Path(path)
    info = _bag_info(path)
    custom = _custom_data(info)
    meta = _custom_meta(custom)
    data = _read_messages(path, joints=meta.get('space') == 'cartesian')
    u, y = data[TOPICS['u']], data[TOPICS['y']]
    if len(u) != len(y):
        raise InputError(_field(TOPICS['u']), f'{len(u)} messages on probe/u but {len(y)} on probe/y')
    segments = _custom_segments(custom)
    ts = _custom_ts(custom) if 'ifir_ts' in custom else _period(data['stamps'])
    return ProbeData(u=np.vstack(u), y=np.vstack(y), ts=ts,
                     segments=segments[segments < len(u)], meta=meta, **_joint_record(data, len(u)))


def _joint_record(data, n):
    """q, dq and tau_cmd from the bag's joint states and commands, as the .npz holds them: when
    every one of the n samples has its state and command for the 7 joints; else none."""
    states, commands = data[TOPICS['joint_states']], data[TOPICS['commands']]
    if not len(states) == len(commands) == n:
        return {}
    record = {'q': [s[0] for s in states], 'dq': [s[1] for s in states], 'tau_cmd': commands}
    if any(len(v) != 7 for values in record.values() for v in values):
        return {}
    return {key: np.vstack(values) for key, values in record.items()}


# metadata.yaml grows by 174 bytes per 1 s MCAP file (measured, ProbeRecorder): an hour's probe
# writes about 0.6 MiB. 16 MiB bounds the parse with a wide margin.
MAX_METADATA_BYTES = 16 << 20
_MESSAGE_CHARS = 300


def _one_line(exc):
    text = ' '.join(str(exc).split())
    return text if len(text) <= _MESSAGE_CHARS else text[:_MESSAGE_CHARS] + '...'


def _bag_info(path):
    """The ``rosbag2_bagfile_information`` mapping of the bag at ``path``, every storage file it
    lists checked to be a regular file inside the directory."""
    if not path.is_dir():
        raise InputError('path', f'{path} is not a rosbag2 directory')
    meta_path = path / 'metadata.yaml'
    if not os.path.lexists(meta_path):
        raise InputError('path', f'{path} is not a rosbag2 directory (no metadata.yaml)')
    raw = read_regular_file(meta_path, 'path', MAX_METADATA_BYTES)
    try:
        doc = yaml.safe_load(raw.decode('utf-8'))
    except UnicodeDecodeError as exc:
        raise InputError('path', f'{meta_path} is not UTF-8 text (byte {exc.start})') from None
    except yaml.YAMLError as exc:
        raise InputError('path', f'{meta_path} is not valid YAML: {_one_line(exc)}') from None
    except RecursionError:
        raise InputError('path', f'{meta_path} nests too deeply') from None
    info = doc.get('rosbag2_bagfile_information') if isinstance(doc, dict) else None
    if not isinstance(info, dict):
        raise InputError('path', f"{meta_path} has no 'rosbag2_bagfile_information' mapping")
    files = info.get('relative_file_paths')
    if not isinstance(files, list) or not all(isinstance(f, str) for f in files):
        raise InputError('path', f"{meta_path}: 'relative_file_paths' is not a list of file names")
    for name in files:
        # rosbags opens each listed file by its base name inside the bag directory
        check_regular_file(path / PurePath(name).name, 'path')
    return info


def _custom_data(info):
    """The bag's custom_data dict (the Reader does not expose it)."""
    custom = info.get('custom_data') or {}
    if not isinstance(custom, dict):
        raise InputError('custom_data', f'expected a mapping, got {type(custom).__name__}')
    return custom


def _custom_json(custom, key, default):
    text = custom.get(key, default)
    if not isinstance(text, str):
        raise InputError(f'custom_data.{key}', f'expected a JSON string, got {type(text).__name__}')
    if len(text) > MAX_METADATA_BYTES:
        raise InputError(f'custom_data.{key}', f'{len(text)} characters exceed {MAX_METADATA_BYTES}')
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f'custom_data.{key}', f'not JSON: {exc}') from None
    except RecursionError:
        raise InputError(f'custom_data.{key}', 'JSON nests too deeply') from None


def _custom_meta(custom):
    meta = _custom_json(custom, 'ifir_meta', '{}')
    if not isinstance(meta, dict):
        raise InputError('custom_data.ifir_meta', f'JSON is not an object (a {type(meta).__name__})')
    return meta


def _custom_segments(custom):
    segments = _custom_json(custom, 'ifir_segments', '[0]')
    if (not isinstance(segments, list) or not segments
            or not all(isinstance(s, int) and not isinstance(s, bool) for s in segments)):
        raise InputError('custom_data.ifir_segments',
                         f'expected a non-empty JSON list of sample indices, got {segments!r:.80}')
    try:
        return np.array(segments, dtype=np.int64)
    except OverflowError:
        raise InputError('custom_data.ifir_segments', 'an index exceeds 64 bits') from None


def _custom_ts(custom):
    """The sample period custom_data.ifir_ts: text of one finite number > 0 (the recorder writes
    ``repr(ts)``); its range is ProbeData's to check."""
    text = custom['ifir_ts']
    try:
        ts = float(text) if isinstance(text, (str, int, float)) and not isinstance(text, bool) else None
    except ValueError:
        ts = None
    if ts is None or not math.isfinite(ts) or ts <= 0.0:
        raise InputError('custom_data.ifir_ts', f'expected a sample period > 0 [s], got {text!r:.80}')
    return ts


def _read_messages(path, joints):
    """``_read_topics`` of the bag at ``path``, with rosbags' own failures as one InputError."""
    from rosbags.rosbag2 import Reader
    from rosbags.rosbag2.errors import ReaderError
    store = _typestore()
    try:
        with Reader(path) as reader:
            return _read_topics(reader, store, joints=joints)
    except InputError:
        raise
    except (ReaderError, OSError, KeyError, ValueError, TypeError, AttributeError, IndexError,
            EOFError, struct.error) as exc:
        raise InputError('path', f'{path} is not a readable rosbag2 directory: {_one_line(exc)}') from None


def _read_topics(reader, store, joints=False):
    """The bag's probe/u and probe/y, with their stamps, and with ``joints`` its joint states
    (position, velocity) and torque commands."""
    topics = {c.topic for c in reader.connections}
    for name in (TOPICS['u'], TOPICS['y']):
        if name not in topics and _LEGACY[name] not in topics:
            raise InputError(_field(name), f'topic missing from the bag (found {sorted(topics)})')
    out = {TOPICS['u']: [], TOPICS['y']: [], TOPICS['joint_states']: [], TOPICS['commands']: [],
           'stamps': []}
    wanted = {TOPICS['u']: TOPICS['u'], TOPICS['y']: TOPICS['y'],
              _LEGACY[TOPICS['u']]: TOPICS['u'], _LEGACY[TOPICS['y']]: TOPICS['y']}
    if joints:
        wanted.update({TOPICS[key]: TOPICS[key] for key in ('joint_states', 'commands')})
    conns = [c for c in reader.connections if c.topic in wanted]
    for conn in conns:
        expected = _JS if wanted[conn.topic] == TOPICS['joint_states'] else _F64
        if conn.msgtype != expected:
            raise InputError(_field(wanted[conn.topic]), f'recorded as {conn.msgtype}, expected {expected}')
    # values read per topic, bounded as ProbeData bounds each array (a joint state holds two)
    values = {name: 0 for name in out}
    for conn, stamp, raw in reader.messages(connections=conns):
        name = wanted[conn.topic]
        sample = _decode(store, raw, conn.msgtype, name, len(out[name]))
        values[name] += sum(len(v) for v in sample) if isinstance(sample, tuple) else len(sample)
        limit = MAX_VALUES * (2 if name == TOPICS['joint_states'] else 1)
        if values[name] > limit:
            raise InputError(_field(name), f'more than {limit} values on the topic, above the '
                                           'limit of a probe record')
        out[name].append(sample)
        if name == TOPICS['u']:
            out['stamps'].append(stamp)
    for name in (TOPICS['u'], TOPICS['y']):
        _check_widths(name, out[name])
    return out


def _decode(store, raw, msgtype, name, index):
    """One message's values: ``data`` of a Float64MultiArray, (position, velocity) of a
    JointState."""
    from rosbags.serde import SerdeError
    try:
        msg = store.deserialize_cdr(raw, msgtype)
    except (SerdeError, ValueError, TypeError, IndexError, KeyError, UnicodeDecodeError,
            struct.error) as exc:
        raise InputError(_field(name), f'message {index} is no {msgtype}: {_one_line(exc)}') from None
    if name == TOPICS['joint_states']:
        return np.asarray(msg.position, float), np.asarray(msg.velocity, float)
    return np.asarray(msg.data, float)


def _check_widths(name, messages):
    """Every message of a signal topic holds the same, non-zero number of values."""
    if not messages:
        raise InputError(_field(name), 'topic has no messages')
    width = len(messages[0])
    if width == 0:
        raise InputError(_field(name), 'message 0 holds no values')
    for i, values in enumerate(messages):
        if len(values) != width:
            raise InputError(_field(name), f'message {i} holds {len(values)} values, message 0 '
                                           f'holds {width}')


def _field(topic):
    """The InputError field of a topic: its name without the leading / (as in ``probe/u``)."""
    return topic.lstrip('/')


def _period(stamps):
    """Median sample period [s] from ns stamps, rounded to 1 us (a bag without custom_data)."""
    if len(stamps) < 2:
        return 0.001
    period = round(float(np.median(np.diff(stamps))) * 1e-9, 6)
    if period <= 0.0:
        raise InputError(_field(TOPICS['u']), 'the log times do not advance: no sample period '
                                              '(and no custom_data.ifir_ts)')
    return period
