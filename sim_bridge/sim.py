"""``Fr3Sim``: the MuJoCo FR3 behind libfranka's 1 kHz torque interface.

One :meth:`Fr3Sim.step` is one libfranka tick (1 ms): the held command passes the pipeline
(optional delay, low-pass, optional rate limiter, discontinuity check), MuJoCo saturates it at the
torque limits, passes it through the joints' torque loop (when it has a finite bandwidth) and
integrates 1 ms, then the velocity and position limits are checked and the state is measured
(noise, differentiation, filter: :mod:`sim_bridge.measurement`). An elastic joint is a rotor and a
link joined by a tendon spring (:mod:`sim_bridge.mjcf`); Gaz's friction is applied here each tick.
Gravity of the arm (and of a declared load) is compensated by the plant, as libfranka does.
After an abort the arm is braked (the arm joints are frozen) until :meth:`Fr3Sim.recover`.
"""
import dataclasses
import math

import mujoco
import numpy as np

from ifir_ros.core.errors import InputError
from ifir_ros.core.validation import fixed_vector

from sim_bridge import fr3_data as fr3
from sim_bridge.flange import FlangeKinematics
from sim_bridge.mjcf import ModelOptions, fr3_mjcf
from sim_bridge.params import AbortParams, JointParams, LoadParams, NoiseParams, PipelineParams
from sim_bridge.measurement import JointSensor
from sim_bridge.pipeline import TorquePipeline
from sim_bridge.readout import BEYOND, DIVERGED, DQ, DQ_TRUE, NEED_NOISE, Q, Q_TRUE, TAU, TAU_CMD, TAU_J, make_readout
from sim_bridge.state import COMM_ABORT, DISCONTINUITY_ABORT, POSITION_ABORT, VELOCITY_ABORT, SimState, SimulationError, named_poses
from sim_bridge.strip import StripParams

DT = 1e-3
# Armature that makes a frozen joint immobile within the step itself, so the strip sees a clamp and
# not a root that recoils and is then reset.
_FROZEN_ARMATURE = 1e7
_STATE_SPEC = mujoco.mjtState.mjSTATE_INTEGRATION
# (q, dq) -> (q, dq) * scale - offset is within +-1 inside the position and velocity limits.
_LIMIT_SCALE = np.concatenate((2.0 / (fr3.Q_MAX - fr3.Q_MIN), 1.0 / fr3.DQ_MAX))
_LIMIT_OFFSET = np.concatenate(((fr3.Q_MAX + fr3.Q_MIN) / (fr3.Q_MAX - fr3.Q_MIN), np.zeros(7)))


class Fr3Sim(FlangeKinematics):
    """Simulated FR3 with the libfranka torque interface and a payload.

    Parameters
    ----------
    payload : {'strip', 'rigid', 'none'}
        What hangs on the flange.
    strip_length : float
        Strip length L [m] (1.00 nominal, 0.57 perturbed).
    seed : int
        Seed of the measurement-noise generator.
    strip : StripParams, optional
        Cross-section, material and discretisation of the strip; its length is set by ``strip_length``.
    load : LoadParams, optional
        The rigid payload, and whether the payload's weight is compensated (a declared load).
    pipeline : PipelineParams, optional
        The torque path: command delay, libfranka's low-pass and rate limiter, saturation, the
        joints' torque loop.
    noise : NoiseParams, optional
        Measurement noise, quantisation, differentiation and filtering of dq; default the true state.
    aborts : AbortParams, optional
        Which of libfranka's aborts are checked.
    joints : JointParams, optional
        The transmission: scales of the identified damping and friction, the friction model (Coulomb
        or Gaz's sigmoid on joint 7) and the elastic joints' stiffness and damping.
    integrator : str
        MuJoCo integrator; ``'discrete'`` (default) is stable at 1 ms for the strip chains used.
    locked_joints : sequence of int
        0-based arm joints held still (e.g. all but joint 7 for a single-joint experiment).
    pose : str
        Initial named pose.
    compiled : bool
        Run the per-tick arithmetic in the compiled kernels of ``sim_bridge._tick`` when they are
        built (the default; bit-identical to the reference, only faster); False runs the reference.
    """

    def __init__(self, payload='strip', strip_length=1.0, seed=0, *, strip=StripParams(),
                 load=LoadParams(), pipeline=PipelineParams(), noise=NoiseParams(), aborts=AbortParams(),
                 joints=JointParams(), integrator='discrete', locked_joints=(), pose='home', compiled=True):
        for name, value, kind in (('strip', strip, StripParams), ('load', load, LoadParams),
                                  ('pipeline', pipeline, PipelineParams), ('noise', noise, NoiseParams),
                                  ('aborts', aborts, AbortParams), ('joints', joints, JointParams)):
            if not isinstance(value, kind):
                raise InputError(name, f'must be a {kind.__name__}, got {type(value).__name__}')
        strip = dataclasses.replace(strip, length=strip_length)
        self.options = ModelOptions(payload, strip, load, joints, DT, integrator, bool(pipeline.saturate),
                                    float(pipeline.torque_bandwidth_hz))
        self.model = mujoco.MjModel.from_xml_string(fr3_mjcf(self.options))
        # A diverged state must surface as an error, not as MuJoCo's silent reset to qpos0.
        self.model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_AUTORESET
        self.data = mujoco.MjData(self.model)
        self.aborts, self.noise, self.pipeline = aborts, noise, pipeline
        self._abort_velocity, self._abort_position = bool(aborts.velocity), bool(aborts.position)
        self._abort_discontinuity = bool(aborts.discontinuity)
        self._check_comm, self._comm_timeout = bool(aborts.comm), int(aborts.comm_timeout_ticks)
        self.seed = seed
        self._sensor = JointSensor(noise, DT, seed)
        self._init_transmission(joints)
        self.named_poses = named_poses()
        self._armature0 = self.model.dof_armature.copy()
        self._site = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, 'flange')
        self._jac = np.zeros((6, self.model.nv))
        # Views onto the MuJoCo buffers, taken once: they stay valid for the life of ``data``.
        d = self.data
        self._qpos7, self._qvel7, self._ctrl = d.qpos[:7], d.qvel[:7], d.ctrl
        self._qvel_all = d.qvel
        self._force7, self._gravcomp7 = d.actuator_force[:7], d.qfrc_gravcomp[:7]
        self._cmd = np.zeros(7)
        self._pipe = TorquePipeline(DT, pipeline.lowpass, pipeline.cutoff_hz, pipeline.rate_limit,
                                    out=self._ctrl, delay_ticks=pipeline.delay_ticks, compiled=compiled)
        views = dict(qpos7=self._qpos7, qvel7=self._qvel7, qvel_all=d.qvel, force7=self._force7,
                     gravcomp7=self._gravcomp7, qfrc_spring=d.qfrc_spring, qfrc_damper=d.qfrc_damper,
                     cmd=self._cmd)
        self._readout = make_readout(views, _LIMIT_SCALE, _LIMIT_OFFSET, self._sensor, self._elastic,
                                     compiled=compiled)
        self._limits_q, self._limits_v = self._readout.limits[:7], self._readout.limits[7:]
        self._locked = self._check_joint_indices(locked_joints)
        self.reset(pose)

    # ---------------------------------------------------------------- state handling
    def reset(self, name='home'):
        """Put the arm at rest at a named pose; time 0, pipeline cleared, no error.

        Parameters
        ----------
        name : str
            A key of :attr:`named_poses`.
        """
        if name not in self.named_poses:
            raise InputError('pose', f'unknown pose {name!r}; known: {sorted(self.named_poses)}')
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:7] = self.named_poses[name]
        self._sync_rotors()
        self._pipe.reset()
        self._cmd[:] = 0.0
        self._fresh, self._missed, self.ticks = False, 0, 0
        self.error = None
        self._brake_q = None
        self._after_jump()

    def set_joint_state(self, q, dq=None):
        """Set the arm's position and velocity (the strip, if any, is put at rest, straight).

        Time, the command pipeline and an active abort are kept; locked joints are held at the new q.

        Parameters
        ----------
        q : (7,) array_like
            Joint positions [rad], inside the joint limits.
        dq : (7,) array_like, optional
            Joint velocities [rad/s], default zero.
        """
        q = fixed_vector('q', q, 7)
        if np.any(q < fr3.Q_MIN) or np.any(q > fr3.Q_MAX):
            raise InputError('q', 'outside the FR3 joint limits')
        dq = np.zeros(7) if dq is None else fixed_vector('dq', dq, 7)
        self.data.qpos[:] = 0.0
        self.data.qvel[:] = 0.0
        self._qpos7[:] = q
        self._qvel7[:] = dq
        self._sync_rotors()
        self._after_jump()

    def set_strip_state(self, angles, rates=None):
        """Set the strip's hinge angles [rad] and rates [rad/s], shape (N,) each (e.g. a deflection)."""
        n = self._n_strip
        if n == 0:
            raise InputError('payload', 'the model has no strip')
        angles = np.asarray(angles, dtype=float)
        rates = np.zeros(n) if rates is None else np.asarray(rates, dtype=float)
        for field, value in (('angles', angles), ('rates', rates)):
            if value.shape != (n,) or not np.all(np.isfinite(value)):
                raise InputError(field, f'must be {n} finite numbers')
        self.data.qpos[7:7 + n] = angles
        self.data.qvel[7:7 + n] = rates
        self._after_jump()

    def lock_joints(self, joints):
        """Hold the given 0-based arm joints still at their current positions (``()`` releases all).

        A held joint gets a huge armature, so within each step it does not recoil from the rest of the
        chain (the strip sees a true clamp), and its position is re-pinned after the step.
        """
        self._locked = self._check_joint_indices(joints)
        self._freeze_update()

    def _after_jump(self):
        """Bookkeeping after the state was set from outside."""
        self._kin_dirty = True
        self._freeze_update()
        self._sensor.restart(self._qpos7, self._qvel7)
        self._dq_meas = self._qvel7.copy()

    def _freeze_update(self):
        idx = set(self._locked)
        if self._brake_q is not None:
            idx = set(range(7))
        self._frozen = np.array(sorted(idx), dtype=int)
        self._any_frozen = bool(idx)
        self._frozen_q = self._qpos7[self._frozen].copy()
        if self._brake_q is not None:
            self._frozen_q = self._brake_q.copy()
        self._qvel7[self._frozen] = 0.0
        # The motor side of a frozen elastic joint is held too (the brakes act on the motor).
        frozen_rotors = [j for j in self._frozen if j in self._rotor_of]
        self._frozen_rotor_q = np.array([self._rotor_of[j][0] for j in frozen_rotors], dtype=int)
        self._frozen_rotor_v = np.array([self._rotor_of[j][1] for j in frozen_rotors], dtype=int)
        self._frozen_rotor_pos = self.data.qpos[self._frozen_rotor_q].copy()
        self.data.qvel[self._frozen_rotor_v] = 0.0
        arm = self._armature0.copy()
        arm[self._frozen] = _FROZEN_ARMATURE
        arm[self._frozen_rotor_v] = _FROZEN_ARMATURE
        self.model.dof_armature[:] = arm

    @staticmethod
    def _check_joint_indices(joints):
        joints = list(joints)
        out = tuple(sorted({int(j) for j in joints}))
        if any(j < 0 or j > 6 for j in out) or any(int(j) != j for j in joints):
            raise InputError('locked_joints', f'must be 0-based arm joint indices 0..6, got {joints!r}')
        return out

    def snapshot(self):
        """Everything needed to replay from here: MuJoCo state, pipeline, command, counters, noise RNG.

        Returns
        -------
        dict
            Opaque; pass it to :meth:`restore`.
        """
        size = mujoco.mj_stateSize(self.model, _STATE_SPEC)
        state = np.empty(size)
        mujoco.mj_getState(self.model, self.data, state, _STATE_SPEC)
        return {'mj': state, 'pipe': self._pipe.get_state(), 'cmd': self._cmd.copy(),
                'sensor': self._sensor.get_state(), 'dq_meas': self._dq_meas.copy(),
                'fresh': self._fresh, 'missed': self._missed, 'ticks': self.ticks, 'error': self.error,
                'brake_q': None if self._brake_q is None else self._brake_q.copy(),
                'locked': self._locked, 'frozen_q': self._frozen_q.copy(),
                'frozen_rotor_pos': self._frozen_rotor_pos.copy()}

    def restore(self, snap):
        """Return to a :meth:`snapshot` of this simulator."""
        mujoco.mj_setState(self.model, self.data, snap['mj'], _STATE_SPEC)
        self._pipe.set_state(snap['pipe'])
        self._cmd[:] = snap['cmd']
        self._fresh, self._missed, self.ticks = snap['fresh'], snap['missed'], snap['ticks']
        self.error = snap['error']
        self._brake_q = None if snap['brake_q'] is None else snap['brake_q'].copy()
        self._locked = snap['locked']
        self._freeze_update()
        self._frozen_q = snap['frozen_q'].copy()
        self._frozen_rotor_pos = snap['frozen_rotor_pos'].copy()
        self._sensor.set_state(snap['sensor'])
        self._dq_meas = snap['dq_meas'].copy()
        self._kin_dirty = True

    def recover(self):
        """libfranka's error recovery: clear the abort, release the brake, start from zero torque."""
        if self.error is None:
            return
        self.error = None
        self._brake_q = None
        self._pipe.reset()
        self._cmd[:] = 0.0
        self._missed, self._fresh = 0, False
        self._freeze_update()

    def engage_brakes(self):
        """Hold the arm at rest where it is, as the abort's brake does but without an error.

        A real FR3 keeps its brakes closed until a control loop starts; the bridge holds them until
        the first valid command. The payload (the strip) still moves on the braked flange.
        """
        if self._brake_q is None:
            self._brake_q = self._qpos7.copy()
            self._freeze_update()

    def release_brakes(self):
        """Open the brakes :meth:`engage_brakes` closed; an abort's brake stays until :meth:`recover`."""
        if self.error is None and self._brake_q is not None:
            self._brake_q = None
            self._freeze_update()

    # ---------------------------------------------------------------- the 1 kHz tick
    def hold(self, tau):
        """Register a new command: (7,) joint torque without gravity [Nm], held from the next tick on.

        The next :meth:`step` (with ``tau=None``) consumes it as a fresh command, so it does not count
        toward communication loss; later ``step(None)`` calls hold it and do count.
        """
        cmd = tau if type(tau) is np.ndarray and tau.shape == (7,) else self._vector_raw(tau)
        # The sum is not finite as soon as one entry is inf or nan (cheaper than np.isfinite().all()).
        if not math.isfinite(sum(cmd.tolist())):
            raise InputError('tau', 'must be finite')
        np.copyto(self._cmd, cmd)
        self._fresh = True
        self._missed = 0

    def step(self, tau=None):
        """Advance exactly 1 ms.

        Parameters
        ----------
        tau : (7,) array_like or None
            New joint torque command without gravity [Nm]; None = no new command this tick (the last one
            is held, and the tick counts toward communication loss unless :meth:`hold` gave a new one).

        Returns
        -------
        SimState
            The measurement at the end of the tick.
        """
        if tau is not None:
            self.hold(tau)
        elif not self._fresh:
            self._missed += 1
        self._fresh = False
        if self.error is None:
            if self._check_comm and self._missed >= self._comm_timeout:
                self._abort(COMM_ABORT)
            elif self._pipe.process(self._cmd) and self._abort_discontinuity:
                self._abort(DISCONTINUITY_ABORT)
        if self._gaz is not None:
            # Gaz et al.'s sigmoid at this tick's start velocity, applied as a resisting torque.
            p1, p2, p3 = self._gaz
            v = self._qvel_all.item(self._gaz_dof)
            self._qfrc_applied[self._gaz_dof] = self._gaz_rest - p1 / (1.0 + math.exp(-p2 * (v + p3)))
        mujoco.mj_step(self.model, self.data)
        self.ticks += 1
        self._kin_dirty = True
        if self._any_frozen:
            self._qpos7[self._frozen] = self._frozen_q
            self._qvel7[self._frozen] = 0.0
            if len(self._frozen_rotor_q):
                self.data.qpos[self._frozen_rotor_q] = self._frozen_rotor_pos
                self.data.qvel[self._frozen_rotor_v] = 0.0
        # With the arm frozen the payload can diverge alone, so then every dof is checked.
        scan = self._readout.run(self._any_frozen, self.error is not None)
        if scan == NEED_NOISE:
            # The kernel does not draw noise; the reference refills the block at the exact draw.
            scan = self._readout.reference.run(self._any_frozen, self.error is not None)
        if scan == DIVERGED:
            raise SimulationError('the simulation diverged (non-finite joint state); the integrator '
                                  'is unstable for this model at 1 ms, use integrator="discrete"')
        # One copy of the readout per tick, then views into it.
        raw = self._readout.out.copy()
        state = SimState(self.data.time, raw[Q], raw[DQ], raw[TAU], raw[TAU_CMD], raw[TAU_J],
                         raw[Q_TRUE], raw[DQ_TRUE], self.error)
        self._dq_meas = state.dq
        violation = self._limit_violation() if scan == BEYOND else None
        if violation is not None:
            # The measurement shows the violating state; the brake acts from here on.
            self._abort(violation)
            state.error = violation
        return state

    def _limit_violation(self):
        """Name of the velocity/position abort the readout's normalised limits call for, or None."""
        if self._abort_velocity and np.abs(self._limits_v).max() > 1.0:
            return VELOCITY_ABORT
        # Outside a position limit and still moving outward: after a recovery the arm may be driven back.
        q_norm, v_norm = self._limits_q, self._limits_v
        if self._abort_position and np.any((np.abs(q_norm) > 1.0) & (q_norm * v_norm > 0.0)):
            return POSITION_ABORT
        return None

    def abort(self, name):
        """Abort from outside (e.g. the bridge's communication-loss check): brake, set ``error``."""
        if not isinstance(name, str) or not name:
            raise InputError('name', 'an abort needs a non-empty reason')
        if self.error is None:
            self._abort(name)

    def _abort(self, name):
        """Refuse the command and brake: zero torque and all arm joints frozen until recover()."""
        self.error = name
        self._ctrl[:] = 0.0
        # The motors stop at once: the joint torque loop's state goes with the command, so the
        # applied torque is exactly zero from the next tick (what the bridge reports and the
        # ROS runner locates the abort by).
        self.data.act[:] = 0.0
        self._brake_q = self._qpos7.copy()
        self._freeze_update()

    def _init_transmission(self, joints):
        """Index the elastic joints' rotors, the strip's dofs and Gaz's friction (model built)."""
        m, d = self.model, self.data
        self._rotor_of = {}
        for j in joints.elastic_joints:
            jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f'fr3_rotor{j + 1}')
            self._rotor_of[j] = (int(m.jnt_qposadr[jid]), int(m.jnt_dofadr[jid]))
        self._elastic = list(joints.elastic_joints)
        self._n_strip = m.nq - 7 - len(self._rotor_of)
        self._qfrc_applied = d.qfrc_applied
        self._gaz = None
        if joints.friction == 'gaz':
            p1, p2, p3 = joints.gaz
            p1 *= joints.friction_scale
            self._gaz = (p1, p2, p3)
            self._gaz_rest = p1 / (1.0 + math.exp(-p2 * p3))
            # Friction sits where the motor turns: the rotor of an elastic joint 7.
            self._gaz_dof = self._rotor_of[6][1] if 6 in self._rotor_of else 6

    def _sync_rotors(self):
        """Put each rotor where its link is (transmission at rest) after a position was set."""
        for j, (qadr, dadr) in self._rotor_of.items():
            self.data.qpos[qadr] = self.data.qpos[j]
            self.data.qvel[dadr] = self.data.qvel[j]

    # ---------------------------------------------------------------- helpers
    @staticmethod
    def _vector_raw(value):
        arr = np.asarray(value, dtype=float)
        if arr.shape != (7,):
            raise InputError('tau', f'must have shape (7,), got {arr.shape}')
        return arr
