"""Per-step cost of the streaming controllers (figures printed, nothing asserted).

Mean and p99 wall time of one ``step`` over 20000 calls with random inputs: the iFIR SISO (m=500)
and MIMO 3x3 (m=200) controllers at 200 Hz, two PIDs at 1 kHz (SISO with derivative filter and
clamp, 7x7), and the FR3 Jacobian. Targets printed beside them: iFIR SISO <= 20 us, MIMO <= 40 us,
Jacobian <= 50 us per call.
Run: OPENBLAS_NUM_THREADS=1 .venv/bin/python bench/controller_step.py
"""
import os
import sys
import time

os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')
# Run from a checkout without installing the package.
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import numpy as np  # noqa: E402

from ifir_ros.core.controllers.ifir import IFIRController  # noqa: E402
from ifir_ros.core.robot.kinematics import HOME, jacobian  # noqa: E402
from ifir_ros.core.controllers.pid import PIDController  # noqa: E402

N_STEPS = 20000


def _time_calls(fn, inputs):
    """Per-call wall times [us] of fn(x) for x in inputs, after a short warm-up."""
    for x in inputs[:200]:
        fn(x)
    out = np.empty(len(inputs))
    clock = time.perf_counter_ns
    for i, x in enumerate(inputs):
        t0 = clock()
        fn(x)
        out[i] = clock() - t0
    return out / 1e3


def _report(name, us, target=None):
    tail = f'  (target <= {target} us)' if target else ''
    print(f'{name:28s} mean {us.mean():7.2f} us   p99 {np.percentile(us, 99):7.2f} us{tail}')


def main():
    rng = np.random.default_rng(0)
    siso = IFIRController(rng.normal(size=500) / 500, 1.0, 0.005)
    _report('iFIR SISO m=500', _time_calls(siso.step, rng.normal(size=(N_STEPS, 1))), 20)
    A = rng.normal(size=(3, 3))
    mimo = IFIRController(rng.normal(size=(200, 3, 3)) / 200, A @ A.T, 0.005)
    _report('iFIR MIMO 3x3 m=200', _time_calls(mimo.step, rng.normal(size=(N_STEPS, 3))), 40)
    pid1 = PIDController(2.0, 5.0, 0.1, 0.001, derivative_filter_tau=0.005, u_clamp=[-10, 10])
    _report('PID SISO (filter, clamp)', _time_calls(pid1.step, rng.normal(size=(N_STEPS, 1))))
    pid7 = PIDController(np.eye(7), np.eye(7), 0.1 * np.eye(7), 0.001)
    _report('PID 7x7', _time_calls(pid7.step, rng.normal(size=(N_STEPS, 7))))
    q = HOME + 0.1 * rng.normal(size=(5000, 7))
    _report('FR3 jacobian', _time_calls(jacobian, q), 50)


if __name__ == '__main__':
    main()
