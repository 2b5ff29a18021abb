"""Probe recording that survives the process being killed.

The bag directory holds one MCAP file per ``roll_period`` (1 s) of data. A chunk is written as a
complete, closed MCAP file in a hidden staging directory, moved into the bag directory, and only
then is ``metadata.yaml`` rewritten (temp file + ``os.replace``) to list it. So at every instant the
directory is a valid rosbag2 bag, missing at most the chunk in progress. The ``.npz`` of
docs/interfaces.md is rewritten atomically after every chunk too. One rosbags writer for the whole
bag would not do: killed with SIGKILL it leaves an MCAP without its summary and footer and no
``metadata.yaml``, which rosbags refuses to read (``bench/bag_kill.py`` measures both).

Topics and types are ``formats/probe_bag.py``'s. Header stamps are the sample times as the probe got them;
the bag's log times are wall time: the sample times themselves when they are wall time (a realtime
bridge stamps with its clock), else (simulated time from 0, lockstep) the wall time at the first
sample plus the sample time since it.
"""
import json
import os
from pathlib import Path
import shutil
import time

import numpy as np
import yaml

from ifir_ros.core.errors import InputError
from ifir_ros.core.robot.kinematics import JOINT_NAMES
from ifir_ros.formats.atomic import atomic_write
from ifir_ros.formats.probe_bag import FLOAT64_ARRAY, JOINT_STATE, TOPICS, offered_qos, stamp_ns, typestore

__all__ = ['ProbeRecorder']

_EPOCH_2001 = 978_307_200   # [s] sample times below this are simulated time, not wall time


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
        self.store = typestore()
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
                                else time.time_ns() - stamp_ns(sample[0]))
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
        conns = {topic: writer.add_connection(topic, JOINT_STATE if key == 'joint_states' else FLOAT64_ARRAY,
                                              typestore=self.store,
                                              offered_qos_profiles=offered_qos())
                 for key, topic in TOPICS.items()}
        count = 0
        for t, u, y, q, dq, tau, command in self._chunk:
            stamp = stamp_ns(t) + self._log_offset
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
        self._files.append({'path': name, 'start': stamp_ns(self._chunk[0][0]) + self._log_offset,
                            'end': stamp_ns(self._chunk[-1][0]) + self._log_offset, 'count': count})

    def _f64(self, values):
        msg = self.store.types[FLOAT64_ARRAY]
        layout = self.store.types['std_msgs/msg/MultiArrayLayout'](dim=[], data_offset=0)
        return self.store.serialize_cdr(msg(layout=layout, data=np.asarray(values, float)), FLOAT64_ARRAY)

    def _joint_state(self, t, q, dq, tau):
        types = self.store.types
        ns = stamp_ns(t)
        stamp = types['builtin_interfaces/msg/Time'](sec=ns // 10**9, nanosec=ns % 10**9)
        header = types['std_msgs/msg/Header'](stamp=stamp, frame_id='')
        msg = types[JOINT_STATE](header=header, name=list(JOINT_NAMES), position=q, velocity=dq,
                         effort=tau)
        return self.store.serialize_cdr(msg, JOINT_STATE)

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
        text = yaml.safe_dump({'rosbag2_bagfile_information': info}, sort_keys=False)
        atomic_write(self.path / 'metadata.yaml', lambda f: f.write(text.encode('utf8')))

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


