"""Lockstep closed loop without ROS: every 1 ms the simulator steps and the runtime gets the state;
on the state that completes a control period the runtime ticks (the controller node's
`LockstepClock` decides which) and its torque is held (zero-order hold) until the next tick.

This is the timing of the ROS graph in the bridge's ``lockstep`` mode, with this runner as the
reference driver (the reference of each tick is given stamped at the tick's time), so experiments
and tests run the controller and probe objects faster than real time and deterministically.
"""
from dataclasses import dataclass

import numpy as np

from ifir_ros.core.errors import InputError
from ifir_ros.runtime.clocks import SIM_DT, LockstepClock, period_ticks

__all__ = ['SIM_DT', 'ClosedLoopLog', 'ProbeRunResult', 'run_closed_loop', 'run_probe',
           'initial_state']


@dataclass
class ClosedLoopLog:
    """Arrays of one closed-loop run (rows beyond ``n`` are unused if the run stopped early).

    Attributes
    ----------
    t : (N,) ndarray
        Time of each 1 ms sample [s] (the state after the step).
    q, dq, tau : (N, 7) ndarray
        Measured joint state [rad], [rad/s] and measured torque [Nm].
    tau_cmd : (N, 7) ndarray
        Command held during the step [Nm].
    tick_t : (M,) ndarray
        Controller tick times [s]; ``r``, ``y``, ``u``, ``e`` are per tick, (M, nc): the reference,
        the averaged measured output the controller used, its output and its error.
    n, n_ticks : int
        Valid 1 ms samples and controller ticks.
    error : str or None
        Abort name when the simulator aborted (the run stops there).
    """

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    tau: np.ndarray
    tau_cmd: np.ndarray
    tick_t: np.ndarray
    r: np.ndarray
    y: np.ndarray
    u: np.ndarray
    e: np.ndarray
    n: int = 0
    n_ticks: int = 0
    error: str = None

    def trimmed(self):
        """A copy with only the valid rows."""
        k, m = self.n, self.n_ticks
        return ClosedLoopLog(self.t[:k].copy(), self.q[:k].copy(), self.dq[:k].copy(),
                             self.tau[:k].copy(), self.tau_cmd[:k].copy(), self.tick_t[:m].copy(),
                             self.r[:m].copy(), self.y[:m].copy(), self.u[:m].copy(),
                             self.e[:m].copy(), k, m, self.error)


def initial_state(sim):
    """The simulator's current state (``sim.state`` when offered, else one zero-torque step)."""
    state = getattr(sim, 'state', None)
    if callable(state):
        state = state()
    if state is None:
        state = sim.step(np.zeros(7))
    return state


def _reference_source(reference, n_ticks, nc):
    """Turn a callable t -> (nc,) or an array (n_ticks, nc) / (n_ticks,) into a function of (k, t)."""
    if callable(reference):
        return lambda k, t: np.asarray(reference(t), dtype=float).reshape(nc)
    arr = np.asarray(reference, dtype=float)
    arr = arr.reshape(-1, 1) if arr.ndim == 1 else arr
    if arr.shape[1] != nc or arr.shape[0] < n_ticks:
        raise InputError('reference', f'expected ({n_ticks}, {nc}) samples at the controller rate, '
                         f'got {arr.shape}')
    return lambda k, t: arr[k]


def _allocate(n, m, nc):
    z7 = lambda: np.zeros((n, 7))  # noqa: E731
    zc = lambda: np.zeros((m, nc))  # noqa: E731
    return ClosedLoopLog(np.zeros(n), z7(), z7(), z7(), z7(), np.zeros(m), zc(), zc(), zc(), zc())


def run_closed_loop(sim, runtime, reference, duration, log=True):
    """Run `VelocityControllerRuntime` against the simulator in lockstep.

    Parameters
    ----------
    sim : Fr3Sim-like
        ``step(tau) -> state(.q, .dq, .tau, .t)``, ``error``; ``step(None)`` holds the command.
    runtime : VelocityControllerRuntime
    reference : callable or array_like
        ``r(t) -> (nc,)`` [rad/s or m/s], or samples (n_ticks, nc) at the controller rate.
    duration : float
        [s] run length.
    log : bool
        Keep the 1 ms arrays (the per-tick arrays are always kept).

    Returns
    -------
    ClosedLoopLog
        Stops early, with ``error`` set, when the simulator aborts.
    """
    if not np.isfinite(duration) or duration <= 0:
        raise InputError('duration', f'must be > 0, got {duration}')
    decim = period_ticks(runtime.config.ts)
    n = int(round(duration / SIM_DT))
    m = -(-n // decim)
    out = _allocate(n if log else 0, m, runtime.nc)
    ref = _reference_source(reference, m, runtime.nc)
    joint = runtime.config.space == 'joint'
    state = initial_state(sim)
    clock = LockstepClock(decim, reference_gated=True, origin=state.t)
    _give_state(runtime, clock, state)
    for k in range(n):
        tau_cmd = None
        if clock.pending is not None:
            tau_cmd = _controller_tick(runtime, clock, ref, out, out.n_ticks, joint)
        state = sim.step(tau_cmd)
        if log:
            _log_sample(out, k, state, runtime.last_tau)
            out.n = k + 1
        if getattr(sim, 'error', None):
            out.error = sim.error
            break
        _give_state(runtime, clock, state)
    return out


def _give_state(runtime, clock, state):
    if clock.admit_state(state.t):
        runtime.on_state(state.t, state.q, state.dq)
        clock.state_used(state.t)


def _controller_tick(runtime, clock, ref, out, j, joint):
    """The driver's reference for the waiting boundary, stamped at its time, then the tick."""
    t = clock.pending
    r = ref(j, t)
    if joint:
        runtime.on_joint_reference(t, None, r)
    else:
        runtime.on_twist_reference(t, r)
    clock.reference_accepted(t)
    t = clock.take_tick()
    tau = runtime.tick(t)
    out.tick_t[j] = t
    out.r[j], out.y[j], out.u[j], out.e[j] = r, runtime.last_y, runtime.last_u, runtime.last_e
    out.n_ticks = j + 1
    return tau


def _log_sample(out, k, state, tau_cmd):
    out.t[k] = state.t
    out.q[k], out.dq[k], out.tau[k], out.tau_cmd[k] = state.q, state.dq, state.tau, tau_cmd


@dataclass
class ProbeRunResult:
    """Outcome of `run_probe`: the probe (holding the data), ticks run and the abort, if any."""

    probe: object
    ticks: int
    error: str = None

    def to_probe_data(self):
        """The probe's recorded data as ProbeData."""
        return self.probe.to_probe_data()


def run_probe(sim, probe_runtime, recorder=None, max_duration=None):
    """Run `ProbeRuntime` at 1 kHz until it is done (or the simulator aborts).

    Parameters
    ----------
    sim : Fr3Sim-like
    probe_runtime : ProbeRuntime
    recorder : ProbeRecorder, optional
        Receives every recorded sample (``add``) and is closed at the end.
    max_duration : float, optional
        [s] safety stop; default the probe's own schedule plus 1 s.
    """
    schedule = (probe_runtime.settle_ticks + probe_runtime.segment_ticks) * probe_runtime.n_segments
    limit = schedule + 1000 if max_duration is None else int(round(max_duration / SIM_DT))
    state = initial_state(sim)
    ticks, error = 0, None
    while not probe_runtime.done and ticks < limit:
        before = probe_runtime.n
        tau = probe_runtime.tick(state.t, state.q, state.dq, getattr(state, 'tau_J', state.tau))
        if recorder is not None and probe_runtime.n > before:
            i = before
            recorder.add(probe_runtime.t[i], probe_runtime.u[i], probe_runtime.y[i],
                         probe_runtime.q[i], probe_runtime.dq[i], probe_runtime.tau[i], command=tau)
        state = sim.step(tau)
        ticks += 1
        if getattr(sim, 'error', None):
            error = sim.error
            break
    if recorder is not None:
        recorder.close(probe_runtime.meta(), probe_runtime.segments[probe_runtime.segments
                                                                    < max(probe_runtime.n, 1)])
    return ProbeRunResult(probe_runtime, ticks, error)
