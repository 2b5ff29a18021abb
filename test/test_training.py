"""Training pipeline and the ifir_train CLI (docs/interfaces.md) on data from a known plant."""
import json
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml

from ifir_ros.core.errors import InputError
from ifir_ros.core.probe_data import ProbeData
from ifir_ros.formats.controller_file import load_controller
from ifir_ros.formats.probe_file import save_probe_data
from ifir_ros.params.nodes import training_options
from ifir_ros.core.training.pipeline import train
from ifir_ros.formats.output_set import write_outputs
from ifir_ros.core.passivity.controller_certificate import certify_controller

PERIOD = 6.28  # s, a whole number of samples at 1 kHz and 200 Hz


def plant_data(seconds=40.0, noise=1e-4, seed=0, harmonics=tuple(range(1, 11)), J=0.1, b=0.2):
    """Closed-loop P-probe of a rigid inertia J (0.1) with viscous damping b (0.2) at 1 kHz.

    The reference is a position multisine periodic in PERIOD (lines at ``harmonics`` of it, 0.05 rad
    each up to the tenth, falling as 1/k above); u = kp (q_ref - q) - kd dq.
    """
    ts = 0.001
    n = int(seconds / ts)
    t = np.arange(n) * ts
    harm = np.asarray(harmonics, float)
    w = 2 * np.pi / PERIOD * harm
    amp = 0.05 * np.minimum(1.0, 10.0 / harm)
    q_ref = (amp * np.sin(np.outer(t, w) + np.linspace(0, np.pi, harm.size))).sum(axis=1)
    rng = np.random.default_rng(seed)
    kp, kd = 20.0, 2.0
    q = dq = 0.0
    u = np.zeros(n)
    y = np.zeros(n)
    for k in range(n):
        y[k] = dq + noise * rng.normal()
        u[k] = kp * (q_ref[k] - q) - kd * y[k]
        ddq = (u[k] - b * dq) / J
        dq += ts * ddq      # semi-implicit Euler: exact enough for a test plant
        q += ts * dq
    meta = {'excitation': {'period_s': PERIOD, 'frequencies_rad_s': w.tolist(), 'w_min': float(w.min()),
                           'w_max': float(w.max()), 'n_sines': int(harm.size)}}
    return ProbeData(u=u[:, None], y=y[:, None], ts=ts, meta=meta)


def config(**values):
    """Trainer options for the test plants. The fits are unpriced (``vrft.hf_gain_rule: fixed``,
    weight 0) unless a test sets the rule: the tests built on them are about the fit itself
    (test/test_smoothness.py tests the price)."""
    base = {'ts': 0.005, 'order': 20, 'baselines': ['pid', 'ifir_unconstrained'], 'pid': {'ts': 0.001},
            'passivity': {'eps': 1e-4}}
    vrft = {'hf_gain_rule': 'fixed', **values.pop('vrft', {})}
    base.update(values, vrft=vrft)
    return training_options(base)


def test_rigid_plant_gives_the_ideal_pi_and_certified_files(tmp_path):
    """For P = 1/(J s + b) and M_r = 1/(tau s + 1) the ideal controller is the PI J/tau + b/(tau s).

    Both the passive iFIR (m = 20) and the PID must find kp ~ J/tau = 2 and ki ~ b/tau = 4.
    """
    started = time.perf_counter()
    result = train(plant_data(), config())
    wall = time.perf_counter() - started
    pid = result.specs['pid']
    assert pid.kp[0][0] == pytest.approx(2.0, rel=0.05)
    assert pid.ki[0][0] == pytest.approx(4.0, rel=0.1)
    ifir = result.specs['ifir']
    assert ifir.passivity['certified'] is True
    assert certify_controller(ifir).certified
    # The iFIR's static gain of the FIR part and its integral gain match the same PI.
    assert np.sum(np.asarray(ifir.H)) == pytest.approx(2.0, rel=0.1)
    assert np.asarray(ifir.Gamma)[0, 0] == pytest.approx(4.0, rel=0.15)
    paths = write_outputs(result, tmp_path)
    for name in ('ifir', 'pid', 'ifir_unconstrained'):
        spec = load_controller(paths[name])
        assert spec.kind == ('pid' if name == 'pid' else 'ifir')
    report = json.loads((tmp_path / 'training.json').read_text())
    assert set(report['controllers']) == {'ifir', 'pid', 'ifir_unconstrained'}
    stages = {'ifir': TRAINING_STAGES + SYNTHESIS_STAGES, 'ifir_unconstrained': TRAINING_STAGES + ('solve',),
              'pid': PID_STAGES}
    for name, expected in stages.items():
        check_timing_breakdown(report['controllers'][name], expected, wall)
    # What a user waits for: the whole run, the iFIR's share of it up to its file.
    assert report['controllers']['ifir']['seconds'] <= report['seconds'] <= wall


# Stages every iFIR's training.json timings name: the shared data preparation and Gram, then its own
# synthesis (the passive one cuts and certifies; the unconstrained one is a single solve).
TRAINING_STAGES = ('resample', 'virtual_error', 'gram')
SYNTHESIS_STAGES = ('solve', 'cuts', 'certificate')
PID_STAGES = ('resample', 'virtual_error', 'solve')


def check_timing_breakdown(training, expected, wall):
    """``timings`` is a breakdown of the controller's own synthesis (``synthesis_seconds`` for the
    passive iFIR, whose ``seconds`` count the whole training up to it; ``seconds`` for the others):
    each expected stage measured, summing to it."""
    timings = training['timings']
    assert set(expected) <= set(timings)
    for stage in expected:
        assert timings[stage] > 0, stage
    assert all(v >= 0 for v in timings.values())
    own = training.get('synthesis_seconds', training['seconds'])
    # Stages are rounded to 1e-5 s and the totals to 1e-4 s in the file.
    assert sum(timings.values()) == pytest.approx(own, abs=1e-4 + 1e-5 * len(timings))
    assert own <= training['seconds'] + 1e-4 <= wall + 1e-4


def test_period_iv_removes_the_noise_bias_of_least_squares():
    """With noisy dq, least squares shrinks kp (errors in variables); the period IV does not.

    Order 1 (a PI) is exactly identifiable from ten sines; the noise-free fit is the reference.
    """
    clean = train(plant_data(seconds=60.0, noise=1e-4, seed=1), config(order=1, baselines=[]))
    noisy = plant_data(seconds=60.0, noise=0.05, seed=1)
    ls = train(noisy, config(order=1, baselines=[]))
    iv = train(noisy, config(order=1, baselines=[], vrft={'iv': 'period'}))
    kp = lambda r: float(np.asarray(r.specs['ifir'].H)[0, 0, 0])  # noqa: E731
    assert kp(ls) < 0.5 * kp(clean)                     # biased low by the noise
    assert kp(iv) == pytest.approx(kp(clean), rel=0.1)  # the bias is gone
    assert iv.specs['ifir'].passivity['certified']


def test_iv_needs_a_periodic_excitation():
    data = plant_data(seconds=20.0)
    data = ProbeData(u=data.u, y=data.y, ts=data.ts, meta={})
    with pytest.raises(InputError) as info:
        train(data, config(vrft={'iv': 'period'}))
    assert info.value.field == 'vrft.iv'


def test_too_short_and_non_exciting_data_are_refused():
    with pytest.raises(InputError, match='too few'):
        train(plant_data(seconds=0.3), config(order=200))
    flat = ProbeData(u=np.ones((20000, 1)), y=np.ones((20000, 1)) * 0.1, ts=0.001)
    with pytest.raises(InputError, match='does not excite'):
        train(flat, config(baselines=[]))


def _cli(*args):
    return subprocess.run([sys.executable, '-m', 'ifir_ros.train_cli', *args], capture_output=True, text=True)


def test_cli_writes_files_and_reports_bad_input_in_one_line(tmp_path):
    data = tmp_path / 'probe.npz'
    save_probe_data(data, plant_data(seconds=20.0))
    cfg = tmp_path / 'exp.yaml'
    cfg.write_text(yaml.safe_dump({'trainer': {'ros__parameters': {'order': 10, 'baselines': ['pid']}}}))
    out = tmp_path / 'out'
    ok = _cli('--data', str(data), '--config', str(cfg), '--out', str(out))
    assert ok.returncode == 0, ok.stderr
    assert (out / 'ifir.yaml').exists() and (out / 'pid.yaml').exists() and (out / 'training.json').exists()
    assert not (out / 'ifir_unconstrained.yaml').exists()
    cfg.write_text(yaml.safe_dump({'trainer': {'ros__parameters': {'order': -3}}}))
    bad = _cli('--data', str(data), '--config', str(cfg), '--out', str(out))
    assert bad.returncode == 2
    assert bad.stderr.strip().count('\n') == 0 and 'order' in bad.stderr and 'Traceback' not in bad.stderr
    cfg.write_text(yaml.safe_dump({'trainer': {'ros__parameters': {'order': 10}}}))
    missing = _cli('--data', str(tmp_path / 'nope.npz'), '--config', str(cfg), '--out', str(out))
    assert missing.returncode == 2 and 'data' in missing.stderr


def test_pid_fitted_at_200_hz_runs_at_1_khz_with_the_same_gains():
    """pid.fit_ts: the gains fitted on decimated data are written for the run rate pid.ts."""
    data = plant_data(seconds=30.0, noise=0.01, seed=2)
    at_200 = train(data, config(baselines=['pid'], pid={'ts': 0.005}))
    moved = train(data, config(baselines=['pid'], pid={'ts': 0.001, 'fit_ts': 0.005}))
    a, b = at_200.specs['pid'], moved.specs['pid']
    assert b.ts == 0.001 and a.ts == 0.005
    np.testing.assert_allclose([b.kp, b.ki, b.kd], [a.kp, a.ki, a.kd], rtol=1e-12)
    assert b.training['fit_ts'] == 0.005 and b.passivity['certified']


def test_training_runs_blas_on_one_thread(monkeypatch):
    """Small dense kernels run ~3x faster on one OpenBLAS thread: train() pins it during the solve."""
    from threadpoolctl import threadpool_info, threadpool_limits
    import ifir_ros.core.training.pipeline as training
    seen = []
    real = training.synthesize_ifir

    def spy(gram, options, margin=None):
        seen.append([p['num_threads'] for p in threadpool_info() if p['user_api'] == 'blas'])
        return real(gram, options, margin=margin)

    monkeypatch.setattr(training, 'synthesize_ifir', spy)
    # Two threads around the call (make test exports OPENBLAS_NUM_THREADS=1), so only train()'s
    # own pin can make the spy see one.
    with threadpool_limits(limits=2, user_api='blas'):
        assert all(p['num_threads'] == 2 for p in threadpool_info() if p['user_api'] == 'blas')
        train(plant_data(seconds=20.0), config(baselines=[]))
    assert seen and all(n == 1 for threads in seen for n in threads)
