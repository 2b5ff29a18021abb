"""Per-call cost of the controller runtime's two entry points (figures printed, nothing asserted).

Mean and p99 wall time [us] of ``on_state`` (every 1 kHz state) and ``tick`` (every 200 Hz period:
the law, the references, the faults and the diagnostics) of `VelocityControllerRuntime`, in joint
space with a SISO iFIR (m = 500) on joint 7 and in Cartesian space with a 3x3 iFIR (m = 200), over
20 s of simulated time with random states and a constant reference. The runtime's budget is the
1 ms state period.
Run: OPENBLAS_NUM_THREADS=1 .venv/bin/python bench/runtime_tick.py
"""
import os
import sys
import time

os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')
# Run from a checkout without installing the package.
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import numpy as np  # noqa: E402

from ifir_ros.core.controllers.spec import ControllerSpec  # noqa: E402
from ifir_ros.core.robot.kinematics import HOME  # noqa: E402
from ifir_ros.runtime.controller import VelocityControllerRuntime  # noqa: E402
from ifir_ros.runtime.controller_config import ControllerConfig  # noqa: E402

DT, EVERY, SECONDS = 0.001, 5, 20.0


def _ifir(m, nc, seed):
    """A small, certified-passive-looking iFIR: decaying diagonal taps and a positive Gamma."""
    rng = np.random.default_rng(seed)
    H = np.zeros((m, nc, nc))
    H[0] = 0.5 * np.eye(nc)
    H[1:] = 1e-3 * rng.standard_normal((m - 1, nc, nc)) * 0.99 ** np.arange(1, m)[:, None, None]
    return ControllerSpec(kind='ifir', ts=DT * EVERY, nc=nc, order=m, H=H, Gamma=2.0 * np.eye(nc))


def _run(runtime, reference):
    """(on_state times, tick times) [us] over SECONDS of simulated time."""
    rng = np.random.default_rng(1)
    n = int(SECONDS / DT)
    states, ticks = np.empty(n), np.empty(n // EVERY)
    for k in range(n):
        t = k * DT
        q, dq = HOME + 1e-3 * rng.standard_normal(7), 1e-2 * rng.standard_normal(7)
        t0 = time.perf_counter()
        runtime.on_state(t, q, dq)
        states[k] = time.perf_counter() - t0
        if k % EVERY == 0:
            reference(runtime, t)
            t0 = time.perf_counter()
            runtime.tick(t)
            ticks[k // EVERY] = time.perf_counter() - t0
    return states * 1e6, ticks * 1e6


def _row(name, us):
    return f'{name:34s} mean {np.mean(us):7.1f} us   p99 {np.percentile(us, 99):7.1f} us'


def main():
    cases = {
        'joint, SISO iFIR m=500': (dict(space='joint', joints=('fr3_joint7',)), _ifir(500, 1, 0),
                                   lambda rt, t: rt.on_joint_reference(t, ['fr3_joint7'], [0.2])),
        'cartesian, 3x3 iFIR m=200': (dict(space='cartesian'), _ifir(200, 3, 1),
                                      lambda rt, t: rt.on_twist_reference(t, np.array([0.02, 0.0, 0.0]))),
    }
    for name, (config, spec, reference) in cases.items():
        runtime = VelocityControllerRuntime(ControllerConfig(rate_hz=1.0 / (EVERY * DT),
                                                             state_timeout=1e9, stall_timeout=1e9,
                                                             **config))
        runtime.load(spec)
        states, ticks = _run(runtime, reference)
        print(_row(f'{name}: on_state', states))
        print(_row(f'{name}: tick', ticks))


if __name__ == '__main__':
    main()
