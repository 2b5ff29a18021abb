"""The probe's rosbag2 (MCAP) directory: its topics and types, and reading it back into ``ProbeData``.

Topics (`TOPICS`): ``/probe/u`` and ``/probe/y`` (std_msgs/msg/Float64MultiArray), the robot
interface the probe drove, ``/franka/joint_states`` (sensor_msgs/msg/JointState: the measured q,
dq and effort it received) and ``/effort_controller/commands`` (Float64MultiArray: the torque it
sent), each with its offered QoS profile. The bag's ``custom_data`` holds ``ifir_meta`` (a JSON
object), ``ifir_ts`` (the sample period) and ``ifir_segments`` (a JSON list of segment starts).
``runtime/probe_recorder.py`` writes it; ``read_record`` reads it, or a probe ``.npz``.
"""
import json
import math
import os
from pathlib import Path, PurePath
import struct

import numpy as np
import yaml

from ifir_ros.core.errors import InputError
from ifir_ros.core.probe_data import MAX_VALUES, ProbeData
from ifir_ros.formats.probe_file import load_probe_data
from ifir_ros.formats.regular_file import check_regular_file, read_regular_file

__all__ = ['TOPICS', 'read_probe_bag', 'read_record']

TOPICS = {'u': '/probe/u', 'y': '/probe/y', 'joint_states': '/franka/joint_states',
          'commands': '/effort_controller/commands'}
_LEGACY = {'/probe/u': 'probe/u', '/probe/y': 'probe/y'}   # names in bags without the leading /
FLOAT64_ARRAY = 'std_msgs/msg/Float64MultiArray'
JOINT_STATE = 'sensor_msgs/msg/JointState'


def offered_qos():
    """The package's reliable, volatile, keep-last-10 profile (nodes/common.py's STATE_QOS and
    COMMAND_QOS), with rosbag2's infinite deadline, lifespan and lease."""
    from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness,
                                    QosReliability, QosTime)
    never = QosTime(9223372036, 854775807)
    return [Qos(QosHistory.KEEP_LAST, 10, QosReliability.RELIABLE, QosDurability.VOLATILE, never,
                never, QosLiveliness.AUTOMATIC, never, False)]


def typestore():
    """The Jazzy message types the bag is written and read with."""
    from rosbags.typesys import Stores, get_typestore
    return get_typestore(Stores.ROS2_JAZZY)


def stamp_ns(t):
    """A time [s] as integer nanoseconds, the unit of a bag's stamps."""
    return int(round(float(t) * 1e9))


def read_record(path):
    """A probe record: a ``.npz`` file or a rosbag2 directory written by the probe node."""
    if os.path.isdir(path):
        return read_probe_bag(path)
    if not os.path.exists(path):
        raise InputError('data', f'{path} does not exist')
    return load_probe_data(path)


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
    store = typestore()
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
        expected = JOINT_STATE if wanted[conn.topic] == TOPICS['joint_states'] else FLOAT64_ARRAY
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
