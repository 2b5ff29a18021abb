"""The experiment's evaluation: one controller on one test profile, in lockstep on the simulator.

Each run is set up as the evaluation phase says (payload, strip, pose) and compared with the
reference model's target on the same 1 kHz grid.
"""
from dataclasses import dataclass, field

import numpy as np

from ifir_ros.core.robot import kinematics
from ifir_ros.core.signals import profiles as signals
from ifir_ros.core.signals.metrics import dft_gain_phase, nrmse, torque_figures
from ifir_ros.params.nodes import controller_config
from ifir_ros.runtime.controller import VelocityControllerRuntime
from ifir_ros.runtime.lockstep import SIM_DT, run_closed_loop
from ifir_ros.experiment.setup_config import make_sim

__all__ = ['Run', 'profile_tests', 'evaluate', 'commanded_joints', 'bode_point']


@dataclass
class Run:
    """One closed-loop evaluation: 1 kHz reference, target, response and outcome."""

    controller: str
    profile: str
    t: np.ndarray
    r: np.ndarray
    target: np.ndarray
    y: np.ndarray
    error: str = None
    w: float = None
    extra: dict = field(default_factory=dict)

    @property
    def stable(self):
        return self.error is None

    @property
    def nrmse(self):
        return nrmse(self.y, self.target) if self.stable else None

    @property
    def torque(self):
        """(RMS about the mean [Nm], RMS rate [Nm/s]) of the commanded joints' torque over the
        whole run (`metrics.torque_figures`), or None when the run aborted."""
        if not self.stable or 'tau_cmd' not in self.extra:
            return None
        tau = self.extra['tau_cmd'][:, self.extra['commanded']]
        # A graph run holds no command before the controller's first: those samples are NaN.
        return torque_figures(tau[np.all(np.isfinite(tau), axis=1)], SIM_DT)


def profile_tests(setup):
    """(profile, w, duration, r(t)) for every evaluation test of the experiment."""
    exp, joint = setup.exp, setup.exp['space'] == 'joint'
    direction = np.asarray(exp['direction'], float)
    direction = np.ones(1) if joint else direction / np.linalg.norm(direction)
    tests = []
    for profile in exp['profiles']:
        if profile == 'step':
            amp, t0 = exp['step.amplitude'], exp['step.t0']
            tests.append(('step', None, exp['step.duration'],
                          lambda t, a=amp, t0=t0: np.outer(signals.step(t, a, t0), direction)))
        elif profile == 'trapezoid':
            tests.append(('trapezoid', None, exp['trapezoid.duration'],
                          lambda t: np.outer(signals.trapezoid(t, exp['trapezoid.v_max'], exp['trapezoid.t_ramp'],
                                                               exp['trapezoid.t_flat'], t0=0.2), direction)))
        elif profile == 'random':
            tests.append(('random', None, exp['random.duration'], lambda t: _random_profile(t, exp, direction)))
        elif profile == 'bode':
            for w in exp['bode.frequencies']:
                duration = exp['bode.settle'] + exp['bode.periods'] * 2 * np.pi / w + 0.05
                ones = np.ones_like(direction)
                tests.append(('bode', w, duration, lambda t, w=w, a=exp['bode.amplitude'], ones=ones:
                              np.outer(signals.sinusoid(t, a, w), ones)))
    return tests


def _random_profile(t, exp, direction):
    """Sum of cosines with random phases, independent per axis, zero at t = 0 by a smooth fade-in."""
    fade = np.clip(np.asarray(t) / 0.3, 0.0, 1.0)
    fade = fade * fade * (3 - 2 * fade)
    axes = [signals.sum_of_cosines(t, exp['random.amplitude'], exp['random.w_min'], exp['random.w_max'],
                                   exp['random.n'], seed=exp['seed'] + 17 * i) for i in range(len(direction))]
    return np.stack(axes, axis=1) * fade[:, None]


def evaluate(setup, name, spec, test):
    """Run one controller on one test in the evaluation setup; returns a Run.

    The profile is sampled once on a 1 kHz grid of run time tau (the sum of cosines is scaled to
    its peak over the whole test); the controller reads it at its ticks, and the target
    y* = M_r(r) is simulated on the same grid, so both are compared at the measured instants.
    """
    profile, w, duration, reference = test
    values = dict(setup.controller)
    values.update(mode=spec.kind, rate_hz=1.0 / spec.ts, allow_non_passive=(name == 'ifir_unconstrained'))
    runtime = VelocityControllerRuntime(controller_config(values))
    runtime.load(spec)
    sim = make_sim(setup, 'eval')
    n_grid = int(round(duration / SIM_DT)) + 2
    tau = np.arange(n_grid) * SIM_DT
    r_grid = reference(tau)
    target_grid = setup.model.simulate(r_grid, SIM_DT)
    t_begin = sim.time

    def r_at(t):
        return r_grid[min(int(round((t - t_begin) / SIM_DT)), n_grid - 1)]

    log = run_closed_loop(sim, runtime, r_at, duration)
    k = np.minimum(np.rint((log.t[:log.n] - t_begin) / SIM_DT).astype(int), n_grid - 1)
    y = _measured_output(setup, runtime, log)
    error = log.error
    speed_limit = setup.exp['stability.max_speed']
    if error is None and speed_limit and np.max(np.abs(y)) > speed_limit:
        error = 'speed_limit'
    return Run(name, profile, tau[k], r_grid[k], target_grid[k], y, error=error, w=w,
               extra={'energy': runtime.energy, 'faults': list(runtime.faults),
                      'tau_cmd': log.tau_cmd[:log.n].copy(), 'commanded': commanded_joints(setup)})


def commanded_joints(setup):
    """The joints whose torque the controller sets: its joints, or all seven in Cartesian space."""
    if setup.exp['space'] != 'joint':
        return list(range(7))
    return list(controller_config(setup.controller).joint_indices)


def _measured_output(setup, runtime, log):
    """The physical output at 1 kHz: joint velocity, or the flange linear velocity J_v(q) dq."""
    n = log.n
    if setup.exp['space'] == 'joint':
        return log.dq[:n][:, list(runtime.config.joint_indices)]
    return np.array([kinematics.jacobian(log.q[k])[:3] @ log.dq[k] for k in range(n)])


def bode_point(run, settle):
    """Closed-loop gain and phase per channel at the run's test frequency (None if unstable)."""
    if not run.stable:
        return None
    gain, phase = dft_gain_phase(run.r, run.y, SIM_DT, run.w, settle=settle)
    return np.atleast_1d(gain), np.atleast_1d(phase)
