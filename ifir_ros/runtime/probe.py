"""Probe runtime: generates the training data (u, y) of the paper's probing experiments.

Joint space: q_ref = q_c + A * sum_i a_i sin(w_i t + phi_i) on the probed joint(s), the others held
by PD; the lines (w_i, a_i, phi_i) are the paper's ten equal ones or the broadband design's
(``ProbeConfig.design``). Cartesian space: six evenly spread directions d_i (the six axes of an
icosahedron), one segment each, p_ref = p_c + d_i * A * sum_k a_k sin(w_k t + phi_k) with
|offset| <= radius, F = Kp (p_ref - p)
+ Kd (v_ref - v), tau = J_v^T F + the controller's orientation / null-space task; the arm settles
back to p_c between segments without recording. Every offset is tapered in and out (smoothstep) so
no segment starts with a reference jump.

Recorded per tick (data convention of DESIGN.md): y[k] is the state handed to ``tick`` k, u[k] the
PD output computed from it: probed joint torques [Nm] or Cartesian force F [N].
"""
from dataclasses import dataclass, field
import json

import numpy as np

from ifir_ros.core.errors import InputError
from ifir_ros.core.signals.excitation import MultisineDesign, icosahedron_axes, multisine_shape
from ifir_ros.core.robot.pose_task import TASK_GAIN_DEFAULTS, TaskGains, pose_task_torque
from ifir_ros.core.validation import broadcast_vector, positive
from ifir_ros.runtime.controller_config import load_kinematics

__all__ = ['ProbeConfig', 'ProbeRuntime']

TS_PROBE = 0.001
# Recorded time [s] when ProbeConfig.duration is not set, as the paper's probing experiments.
DEFAULT_DURATION = {'joint': 180.0, 'cartesian': 60.0}


def _taper(t, T, width):
    """Smoothstep fade-in/out window over [0, T] and its derivative (both (N,))."""
    width = min(width, T / 2.0)
    x = np.clip(np.minimum(t, T - t) / width, 0.0, 1.0)
    g = x * x * (3.0 - 2.0 * x)
    dg = 6.0 * x * (1.0 - x) / width * np.where(t < T / 2.0, 1.0, -1.0)
    return g, dg


@dataclass(frozen=True)
class ProbeConfig:
    """Validated probe configuration.

    The defaults below are the probe node's parameter defaults too: ``PROBE_SCHEMA``
    (``ifir_ros.params.nodes``) reads them from these fields, with 0 for "not set".

    Attributes
    ----------
    space : {'joint', 'cartesian'}
    joints : tuple of str
        Probed joints (joint space); the others are held by PD.
    duration : float, optional
        Recorded time [s] (sum over segments); default `DEFAULT_DURATION` of the space.
    design, n_sines, w_min, w_max, broadband_lines, broadband_w_min, broadband_w_max
        The multisine: the paper's equal lines or the broadband design
        (`ifir_ros.core.signals.excitation.MultisineDesign`, which ``multisine`` holds). The
        default broadband band reaches 5 times the 20 rad/s bandwidth of the paper's first-order
        reference model 1/(0.05 s + 1), where its step still has content, and starts at the
        paper's lowest line.
    amplitude : float, optional
        Amplitude of a weight-1 line [rad] or [m] (every line in the paper design, the lowest in
        the broadband one); default: the largest that keeps the limits below.
    limit_margin : float
        [rad] keep q this far inside Q_MIN / Q_MAX.
    velocity_fraction : float
        Joint reference speed stays below this fraction of DQ_MAX.
    radius, cartesian_speed_max : float
        Cartesian offset bound [m] (0.05: a 0.1 m diameter) and reference speed bound [m/s].
    tracking_margin : float
        Fraction of ``radius`` left for the PD's tracking error: the reference offset peaks at
        (1 - tracking_margin) * radius so the measured flange stays inside the sphere too.
    kp, kd : (7,) array_like
        Joint PD gains [Nm/rad], [Nm s/rad] (probed joints track, the others hold).
    cartesian_kp, cartesian_kd : (3,) array_like
        Cartesian PD gains [N/m], [N s/m].
    orientation_kp, orientation_kd, nullspace_kp, nullspace_kd : array_like
        The shared orientation / null-space task (see `pose_task_torque`).
    settle_time, taper_time : float
        [s] unrecorded settling before each Cartesian segment; fade in/out of each offset.
    payload : str
        Written to the metadata.
    """

    space: str = 'joint'
    joints: tuple = ('fr3_joint7',)
    duration: float = None
    # The multisine's fields, with MultisineDesign's defaults (the one place they are written).
    design: str = MultisineDesign.design
    n_sines: int = MultisineDesign.n_sines
    w_min: float = MultisineDesign.w_min
    w_max: float = MultisineDesign.w_max
    broadband_lines: int = MultisineDesign.broadband_lines
    broadband_w_min: float = MultisineDesign.broadband_w_min
    broadband_w_max: float = MultisineDesign.broadband_w_max
    amplitude: float = None
    limit_margin: float = 0.3
    velocity_fraction: float = 0.4
    radius: float = 0.05
    tracking_margin: float = 0.15
    cartesian_speed_max: float = 0.3
    kp: tuple = (600.0, 600.0, 600.0, 600.0, 250.0, 150.0, 40.0)
    kd: tuple = (50.0, 50.0, 50.0, 50.0, 30.0, 25.0, 4.0)
    cartesian_kp: tuple = (1500.0, 1500.0, 1500.0)
    cartesian_kd: tuple = (80.0, 80.0, 80.0)
    orientation_kp: tuple = TASK_GAIN_DEFAULTS['orientation_kp']
    orientation_kd: tuple = TASK_GAIN_DEFAULTS['orientation_kd']
    nullspace_kp: tuple = TASK_GAIN_DEFAULTS['nullspace_kp']
    nullspace_kd: tuple = TASK_GAIN_DEFAULTS['nullspace_kd']
    settle_time: float = 1.0
    taper_time: float = 0.5
    payload: str = 'unknown'
    kinematics: object = field(default=None, repr=False, compare=False)
    multisine: MultisineDesign = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        kin = load_kinematics(self.kinematics)
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731 (frozen dataclass)
        set_('kinematics', kin)
        if self.space not in ('joint', 'cartesian'):
            raise InputError('space', f"expected 'joint' or 'cartesian', got {self.space!r}")
        joints = (self.joints,) if isinstance(self.joints, str) else tuple(self.joints)
        names = list(kin.JOINT_NAMES)
        if not joints or len(set(joints)) != len(joints) or any(j not in names for j in joints):
            raise InputError('joints', f'expected distinct names among {names}, got {joints!r}')
        set_('joints', joints)
        if self.duration is None:
            set_('duration', DEFAULT_DURATION[self.space])
        for key in ('duration', 'limit_margin', 'velocity_fraction', 'radius',
                    'cartesian_speed_max', 'taper_time'):
            set_(key, positive(key, getattr(self, key)))
        if not 0.0 <= float(self.tracking_margin) < 1.0:
            raise InputError('tracking_margin', 'must be in [0, 1)')
        multisine = MultisineDesign(self.design, self.n_sines, self.w_min, self.w_max,
                                    self.broadband_lines, self.broadband_w_min, self.broadband_w_max)
        for key in ('w_min', 'w_max', 'broadband_w_min', 'broadband_w_max'):
            set_(key, getattr(multisine, key))
        set_('multisine', multisine)
        if self.amplitude is not None:
            set_('amplitude', positive('amplitude', self.amplitude))
        set_('settle_time', float(self.settle_time))
        if not np.isfinite(self.settle_time) or self.settle_time < 0:
            raise InputError('settle_time', 'must be >= 0')
        for key, n in (('kp', 7), ('kd', 7), ('cartesian_kp', 3), ('cartesian_kd', 3),
                       ('orientation_kp', 3), ('orientation_kd', 3), ('nullspace_kp', 7),
                       ('nullspace_kd', 7)):
            set_(key, broadcast_vector(key, getattr(self, key), n))

class ProbeRuntime:
    """The probe at 1 kHz: ``tick(t, q, dq, tau_measured) -> tau (7,)`` until ``done``.

    The centre (q_c, or p_c and the orientation to hold) is the state at the first tick; the
    amplitude is fixed then (limits need the centre), so `amplitudes` is None before.
    """

    def __init__(self, config):
        if not isinstance(config, ProbeConfig):
            raise InputError('config', 'expected a ProbeConfig')
        self.config = config
        self.kin = config.kinematics
        self._idx = np.array([list(self.kin.JOINT_NAMES).index(j) for j in config.joints])
        self.nc = len(self._idx) if config.space == 'joint' else 3
        self.n_segments = 1 if config.space == 'joint' else 6
        self.segment_ticks = int(round(config.duration / self.n_segments / TS_PROBE))
        self.settle_ticks = 0 if config.space == 'joint' else int(round(config.settle_time / TS_PROBE))
        self.total = self.segment_ticks * self.n_segments
        self.directions = icosahedron_axes() if config.space == 'cartesian' else None
        self._shape, self._dshape = self._unit_profiles()
        self.amplitudes = None
        self.k = 0
        self.n = 0
        self.segments = np.arange(self.n_segments, dtype=np.int64) * self.segment_ticks
        self.u = np.zeros((self.total, self.nc))
        self.y = np.zeros((self.total, self.nc))
        self.q = np.zeros((self.total, 7))
        self.dq = np.zeros((self.total, 7))
        self.tau = np.zeros((self.total, 7))
        self.tau_cmd = np.zeros((self.total, 7))
        self.t = np.zeros(self.total)

    def _unit_profiles(self):
        """Tapered unit multisine per channel over one segment, shapes (segment_ticks, n_ch)."""
        cfg = self.config
        t = np.arange(self.segment_ticks) * TS_PROBE
        g, dg = _taper(t, self.segment_ticks * TS_PROBE, cfg.taper_time)
        channels = len(self._idx) if cfg.space == 'joint' else 1
        s = np.zeros((t.size, channels))
        ds = np.zeros((t.size, channels))
        w, weights = cfg.multisine.frequencies, cfg.multisine.line_weights
        for c in range(channels):
            s0, ds0 = multisine_shape(t, w, cfg.multisine.channel_phases(c, channels), weights)
            s[:, c], ds[:, c] = g * s0, g * ds0 + dg * s0
        return s, ds

    def _choose_amplitudes(self, q):
        """Per-channel amplitude of a weight-1 line from the limits at the centre q (InputError)."""
        cfg, kin = self.config, self.kin
        peak = np.abs(self._shape).max(axis=0)
        dpeak = np.abs(self._dshape).max(axis=0)
        if cfg.space == 'joint':
            qc = q[self._idx]
            room = np.minimum(qc - (np.asarray(kin.Q_MIN)[self._idx] + cfg.limit_margin),
                              (np.asarray(kin.Q_MAX)[self._idx] - cfg.limit_margin) - qc)
            if np.any(room <= 0):
                raise InputError('pose', f'probed joints {cfg.joints} are within limit_margin '
                                 f'{cfg.limit_margin} rad of a joint limit')
            vmax = cfg.velocity_fraction * np.asarray(kin.DQ_MAX)[self._idx]
        else:
            room = np.array([cfg.radius * (1.0 - cfg.tracking_margin)])
            vmax = np.array([cfg.cartesian_speed_max])
        limit = np.minimum(room / peak, vmax / dpeak)
        if cfg.amplitude is None:
            return limit
        if np.any(cfg.amplitude > limit * (1 + 1e-12)):
            raise InputError('amplitude', f'{cfg.amplitude} exceeds the limit-safe amplitude '
                             f'{limit.min():.4g}')
        return np.full_like(limit, cfg.amplitude)

    # ----------------------------------------------------------------- schedule
    @property
    def done(self):
        """True once every segment has been recorded."""
        return self.n >= self.total

    @property
    def progress(self):
        """Recorded fraction in [0, 1]."""
        return self.n / self.total

    def _phase(self):
        """(segment, index in segment or -1 while settling) of the current tick."""
        period = self.settle_ticks + self.segment_ticks
        seg, within = divmod(self.k, period)
        if seg >= self.n_segments:
            return None, -1
        return seg, within - self.settle_ticks

    def reference(self, k_seg, seg):
        """Reference offset and its rate at segment sample k_seg: joint (nc,) or Cartesian (3,)."""
        if k_seg < 0:
            return np.zeros(self.nc), np.zeros(self.nc)
        s, ds = self._shape[k_seg] * self.amplitudes, self._dshape[k_seg] * self.amplitudes
        if self.config.space == 'joint':
            return s, ds
        d = self.directions[seg]
        return d * s[0], d * ds[0]

    # ----------------------------------------------------------------- the 1 kHz tick
    def tick(self, t, q, dq, tau_measured=None):
        """One 1 ms probe step; returns the joint torque command tau (7,) [Nm] (TAU_MAX-saturated).

        Parameters
        ----------
        t : float [s]
        q, dq : (7,) array_like
            Measured joint state [rad], [rad/s].
        tau_measured : (7,) array_like, optional
            Measured joint torque [Nm], recorded as ``tau`` (the command is recorded when absent).
            The command itself is recorded as ``tau_cmd``.
        """
        q = np.asarray(q, dtype=float).reshape(7)
        dq = np.asarray(dq, dtype=float).reshape(7)
        if self.amplitudes is None:
            self.q_c = q.copy()
            T = np.asarray(self.kin.forward_kinematics(q))
            self.p_c, self.R_c = T[:3, 3].copy(), T[:3, :3].copy()
            self.amplitudes = self._choose_amplitudes(q)
        seg, k_seg = self._phase()
        off, doff = self.reference(k_seg, seg)
        if self.config.space == 'joint':
            tau, u, y = self._joint_law(q, dq, off, doff)
        else:
            tau, u, y = self._cartesian_law(q, dq, off, doff)
        tau = np.clip(tau, -np.asarray(self.kin.TAU_MAX), np.asarray(self.kin.TAU_MAX))
        if seg is not None and k_seg >= 0 and not self.done:
            self._record(t, q, dq, tau if tau_measured is None else tau_measured, tau, u, y)
        self.k += 1
        return tau

    def _joint_law(self, q, dq, off, doff):
        cfg = self.config
        q_ref = self.q_c.copy()
        dq_ref = np.zeros(7)
        q_ref[self._idx] += off
        dq_ref[self._idx] = doff
        tau = cfg.kp * (q_ref - q) + cfg.kd * (dq_ref - dq)
        return tau, tau[self._idx].copy(), dq[self._idx].copy()

    def _cartesian_law(self, q, dq, off, doff):
        cfg = self.config
        T = np.asarray(self.kin.forward_kinematics(q))
        J = np.asarray(self.kin.jacobian(q))
        v = J[:3] @ dq
        F = cfg.cartesian_kp * (self.p_c + off - T[:3, 3]) + cfg.cartesian_kd * (doff - v)
        gains = TaskGains(cfg.orientation_kp, cfg.orientation_kd, cfg.nullspace_kp, cfg.nullspace_kd)
        tau = J[:3].T @ F + pose_task_torque(J, T[:3, :3], dq, q, self.R_c, self.q_c, gains)
        return tau, F, v

    def _record(self, t, q, dq, tau, tau_cmd, u, y):
        n = self.n
        self.t[n], self.q[n], self.dq[n], self.tau[n], self.u[n], self.y[n] = t, q, dq, tau, u, y
        self.tau_cmd[n] = tau_cmd
        self.n += 1

    # ----------------------------------------------------------------- output
    def meta(self):
        """Metadata dict (joints, payload, excitation parameters), JSON-serialisable."""
        cfg = self.config
        band = ((cfg.broadband_w_min, cfg.broadband_w_max) if cfg.design == 'broadband'
                else (cfg.w_min, cfg.w_max))
        return {
            'robot': 'fr3', 'space': cfg.space, 'payload': cfg.payload,
            'joints': list(cfg.joints) if cfg.space == 'joint' else list(self.kin.JOINT_NAMES),
            'excitation': {
                'type': 'multisine_position_pd', 'design': cfg.design,
                'n_sines': int(cfg.multisine.frequencies.size),
                'frequencies_rad_s': cfg.multisine.frequencies.tolist(), 'phases_rad': cfg.multisine.phases.tolist(),
                'line_weights': cfg.multisine.line_weights.tolist(),
                'period_s': cfg.multisine.period, 'w_min': band[0], 'w_max': band[1],
                'amplitude_per_sine': None if self.amplitudes is None else self.amplitudes.tolist(),
                'duration_s': cfg.duration, 'taper_s': cfg.taper_time,
                'directions': None if self.directions is None else self.directions.tolist(),
                'settle_s': cfg.settle_time if cfg.space == 'cartesian' else 0.0,
                'center': None if self.amplitudes is None else (
                    self.q_c.tolist() if cfg.space == 'joint' else self.p_c.tolist()),
            },
            'samples': int(self.n),
        }

    def to_probe_data(self):
        """The recorded samples as ``ifir_ros.core.probe_data.ProbeData`` (ts = 0.001 s).

        A Cartesian record carries its joint record (q, dq, tau_cmd), the arm its force went
        through; a joint record's u and y are the joints' own already.
        """
        from ifir_ros.core.probe_data import ProbeData
        n = self.n
        segments = self.segments[self.segments < max(n, 1)]
        joints = {}
        if self.config.space == 'cartesian':
            joints = {'q': self.q[:n].copy(), 'dq': self.dq[:n].copy(), 'tau_cmd': self.tau_cmd[:n].copy()}
        return ProbeData(u=self.u[:n].copy(), y=self.y[:n].copy(), ts=TS_PROBE,
                         segments=segments.astype(np.int64), meta=self.meta(), **joints)

    def meta_json(self):
        """`meta` as the JSON string of the .npz."""
        return json.dumps(self.meta())
