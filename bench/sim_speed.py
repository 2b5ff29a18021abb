"""Real-time factor of the simulated FR3 alone at 1 ms, with the strip and without.

Usage: ``python bench/sim_speed.py [--seconds 10] [--segments 10]``. Prints one line per case:
the cost of ``Fr3Sim.step`` and of the bare ``mj_step``, in microseconds, and the real-time factor.
The ``ideal`` plant is the bridge parameter ``plant``'s default; ``effects`` switches on every
plant effect (command delay, torque loop, filtered noisy dq, Gaz friction, elastic joint 7) with
the rate limiter on.
``effects, reference`` is the same plant with the per-tick arithmetic in its Python reference
instead of the compiled kernels (``sim_bridge/_tick.c``): the baseline of the kernels' speed-up,
measured in the same run. Target: at least 50x real time for FR3 + strip on one core, with every
effect.
"""
import argparse
import json
import os
import sys
import time

os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..'))

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from sim_bridge import (Fr3Sim, JointParams, NoiseParams, PipelineParams,  # noqa: E402
                        StripParams)

EFFECTS = dict(pipeline=PipelineParams(rate_limit=True, delay_ticks=1, torque_bandwidth_hz=200.0),
               noise=NoiseParams(dq_noise_std=5e-4, dq_filter_hz=200.0),
               joints=JointParams(friction='gaz', stiffness=(0.0,) * 6 + (5000.0,)))


def time_steps(step, n):
    """Best-of-3 wall time per call of ``step()`` over n calls [s]."""
    best = np.inf
    for _ in range(3):
        start = time.perf_counter()
        for _ in range(n):
            step()
        best = min(best, (time.perf_counter() - start) / n)
    return best


def bench_case(payload, seconds, segments, zoh, plant):
    sim = Fr3Sim(payload=payload, strip=StripParams(segments=segments), compiled=not plant.endswith('reference'),
                 **(EFFECTS if plant.startswith('effects') else {}))
    sim.reset('joint_space')
    n = int(seconds * 1000)
    tau = np.full(7, 0.05)
    if zoh:
        # A 200 Hz controller: one new command every 5 ticks, held in between.
        counter = iter(range(10 ** 12))
        per_step = time_steps(lambda: sim.step(tau if next(counter) % 5 == 0 else None), n)
    else:
        per_step = time_steps(lambda: sim.step(tau), n)
    assert sim.error is None, sim.error
    bare = time_steps(lambda: mujoco.mj_step(sim.model, sim.data), n)
    return {'plant': plant, 'payload': payload, 'segments': segments if payload == 'strip' else 0,
            'command': '200 Hz + hold' if zoh else '1 kHz',
            'step_us': round(per_step * 1e6, 2), 'mj_step_us': round(bare * 1e6, 2),
            'python_overhead_us': round((per_step - bare) * 1e6, 2),
            'real_time_factor': round(1e-3 / per_step, 1)}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=5.0, help='simulated seconds per timing')
    parser.add_argument('--segments', type=int, default=10, help='strip segments')
    args = parser.parse_args(argv)
    for plant in ('ideal', 'effects', 'effects, reference'):
        for payload, zoh in (('strip', False), ('strip', True), ('none', False)):
            print(json.dumps(bench_case(payload, args.seconds, args.segments, zoh, plant)))


if __name__ == '__main__':
    main()
