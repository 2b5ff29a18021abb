"""Training speed benchmark: synthetic flexible plant -> VRFT -> Gram -> passive iFIR -> certificate.

Run:  .venv/bin/python bench/train_speed.py [--skip-osqp] [--osqp-limit SECONDS] [--compare-exchange]

Uses the real pipeline: ``vrft.resample`` (mean), ``vrft.virtual_error`` with
``ReferenceModel.first_order(0.05)``, ``gram.ifir_gram``, ``synthesis.synthesize_ifir``.
Plant (own LTI model, torque -> velocity, collocated so passive): rigid inertia J with viscous
damping plus two lightly damped modes, simulated at 1 kHz under a multisine torque with a weak
velocity feedback (keeps the drift bounded, like the PD probe), with velocity noise.
The BLAS thread comparison re-runs the SISO synthesis in subprocesses with
OPENBLAS_NUM_THREADS = 1 and 2. Figures are printed, nothing asserted.
"""
import argparse
import os
import subprocess
import sys
import time

os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

import numpy as np                                          # noqa: E402
import scipy.signal as sig                                  # noqa: E402

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..'))
from ifir_ros.core.vrft import gram as gram_mod
from ifir_ros.core.vrft import virtual_error as vrft
from ifir_ros.core.vrft.reference_model import ReferenceModel          # noqa: E402
from ifir_ros.core.synthesis.passive_ifir import SynthesisOptions, synthesize_ifir   # noqa: E402

FS = 1000.0
TS = 0.005
TAU = 0.05


def plant_ss(J=0.08, c=0.05, modes=((2.0, 0.02, 4.0), (12.0, 0.01, 2.0))):
    """Continuous state space (A, B, C) of the velocity plant; modes (f [Hz], zeta, r [1/(kg m^2)])."""
    den = [J, c]
    num = [1.0]
    for f, z, r in modes:
        w = 2 * np.pi * f
        d2 = [1.0, 2 * z * w, w * w]
        num = np.polyadd(np.polymul(num, d2), np.polymul([r, 0.0], den))
        den = np.polymul(den, d2)
    A, B, C, D = sig.tf2ss(num, den)
    return A, B, C


def simulate(nc, seconds, seed=0, noise=1e-3, kv=0.5):
    """1 kHz data (u, y) of shape (N, nc); channels are independent plants with weak coupling."""
    rng = np.random.default_rng(seed)
    A, B, C = plant_ss()
    Ad, Bd, Cd, _, _ = sig.cont2discrete((A, B, C, np.zeros((1, 1))), 1 / FS, method='zoh')
    t = np.arange(int(seconds * FS)) / FS
    u_all, y_all = [], []
    for _ in range(nc):
        w = np.zeros_like(t)
        for f in np.geomspace(0.2, 30.0, 40):
            w += np.cos(2 * np.pi * f * t + rng.uniform(0, 2 * np.pi))
        w *= 0.5 / np.sqrt(40)
        # Closed loop u = w - kv y (y strictly proper: D = 0), simulated as one LTI system.
        sysd = (Ad - kv * Bd @ Cd, Bd, np.vstack([Cd, -kv * Cd]), np.array([[0.0], [1.0]]), 1 / FS)
        _, out, _ = sig.dlsim(sysd, w)
        u_all.append(out[:, 1])
        y_all.append(out[:, 0] + noise * rng.standard_normal(len(t)))
    u, y = np.array(u_all).T, np.array(y_all).T
    if nc > 1:                                       # light cross coupling between channels
        y = y @ (np.eye(nc) + 0.05 * (np.ones((nc, nc)) - np.eye(nc)))
    return u, y


def prepare(nc, seconds, m, seed=0):
    """Resample, virtual error, Gram by the package's own functions; (stage seconds, data)."""
    u, y = simulate(nc, seconds, seed)
    model = ReferenceModel.first_order(TAU, nc=nc)
    t = {}
    t0 = time.perf_counter()
    us, ys = vrft.resample(u, y, int(round(TS * FS)), method='mean')
    t['resample'] = time.perf_counter() - t0
    t0 = time.perf_counter()
    e, valid = vrft.virtual_error(ys, model, TS)
    t['virtual_error'] = time.perf_counter() - t0
    t0 = time.perf_counter()
    g = gram_mod.ifir_gram(e, us, m, TS, valid=valid)
    t['gram'] = time.perf_counter() - t0
    return t, dict(e=e, u=us, y=ys, valid=valid, gram=g, model=model)


def run(label, t_prep, g, options):
    res = synthesize_ifir(g, options)
    t = dict(t_prep)
    t['solve'] = res.timings['solve'] + res.timings['cuts']
    t['certificate'] = res.timings['certificate']
    t['total'] = sum(t.values())
    c = res.certificate
    print(f'{label}: total {t["total"]:.3f} s | ' + ', '.join(f'{k} {v:.4f}' for k, v in t.items() if k != 'total'))
    print(f'    status {res.status}, rounds {res.rounds}, rows {res.n_constraints}, cost {res.objective:.8g}, '
          f'min_eig_F {c.min_eig_F:.3g}, bound {c.bound:.3g} (grid {c.grid}), solver {res.solver}, '
          f'N {g.n}')
    return t, res


def dense_lstsq_seconds(ex, m):
    t0 = time.perf_counter()
    phi, rows = gram_mod.regressor_rows(ex['e'], m, TS, valid=ex['valid'])
    np.linalg.lstsq(phi, ex['u'][rows], rcond=None)
    return time.perf_counter() - t0


def pyvrft_seconds(ex, m, n):
    """pyvrft 1.2 vrft.design on the same unconstrained SISO iFIR basis, first n samples."""
    try:
        import vrft as pyvrft
    except ImportError:
        return None, 'pyvrft not installed'
    bm, am = ex['model'].discretize(TS)
    td = sig.dlti(np.trim_zeros(bm, 'f'), am, dt=TS)
    basis = [[sig.dlti([1.0], [1.0] + [0.0] * k, dt=TS)] for k in range(m)]
    basis.append([sig.dlti([TS, 0.0], [1.0, -1.0], dt=TS)])
    ident = sig.dlti([1.0], [1.0], dt=TS)
    u, y = ex['u'][:n], ex['y'][:n]
    t0 = time.perf_counter()
    pyvrft.design(u, y, y, td, basis, ident)
    return time.perf_counter() - t0, ''


def osqp_line(g, ref, limit, label):
    r2 = synthesize_ifir(g, SynthesisOptions(solver='osqp', method='primal', tol=1e-6, time_limit=limit,
                                             max_rounds=8))
    s2 = r2.timings['solve'] + r2.timings['cuts']
    print(f'  (c) {label} osqp/primal eps 1e-6 (time_limit {limit:g} s per QP, 8 rounds): solve {s2:.2f} s '
          f'= {s2 / max(ref.timings["solve"] + ref.timings["cuts"], 1e-9):.1f}x ours, status {r2.status}, '
          f'cost rel diff {(r2.objective - ref.objective) / ref.objective:+.2e}, '
          f'min_eig_F {r2.certificate.min_eig_F:.3g}')


def thread_child():
    """Subprocess body: SISO synthesis seconds under the given BLAS thread count."""
    _, ex = prepare(1, 180.0, 500)
    times = []
    for _ in range(2):
        r = synthesize_ifir(ex['gram'])
        times.append(r.timings['solve'] + r.timings['cuts'])
    print(f'{min(times):.4f}')


def threads_compare():
    out = {}
    for n in (1, 2):
        env = dict(os.environ, OPENBLAS_NUM_THREADS=str(n), OMP_NUM_THREADS=str(n))
        p = subprocess.run([sys.executable, os.path.abspath(__file__), '--thread-child'], env=env,
                           capture_output=True, text=True, timeout=600)
        out[n] = p.stdout.strip().splitlines()[-1] if p.returncode == 0 else f'failed: {p.stderr[-200:]}'
    print(f'  BLAS threads (SISO solve, best of 2): 1 thread {out[1]} s, 2 threads {out[2]} s')


def whole_training(nc, seconds, m):
    """What ``ifir_train`` waits for on the synthetic record: `train` with the trainer's defaults
    (the VRFT PID, the band-gain price, the eps selection by prediction; no unconstrained
    baseline), all of it, and the parts that repeat a synthesis."""
    from ifir_ros.core.probe_data import ProbeData
    from ifir_ros.core.training.pipeline import train
    from ifir_ros.params.nodes import training_options
    u, y = simulate(nc, seconds)
    options = training_options({'order': m, 'ts': TS, 'baselines': ['pid']})
    t0 = time.perf_counter()
    res = train(ProbeData(u=u, y=y, ts=1 / FS), options)
    wall = time.perf_counter() - t0
    report, ifir = res.report, res.specs['ifir'].training
    eps, price = report['eps'], report.get('smoothness', {})
    print(f'  whole training (train(): PID, price rule, eps selection): {report["seconds"]:.3f} s '
          f'(wall {wall:.3f} s) | the iFIR file after {ifir["seconds"]:.3f} s, its last synthesis '
          f'{ifir["synthesis_seconds"]:.3f} s; price rule {price.get("seconds", 0.0):.3f} s '
          f'({len(price.get("candidates", []))} weights, took {price.get("hf_gain_weight")}); eps '
          f'{eps["rule"]}: {eps.get("seconds", 0.0):.3f} s ({len(eps.get("candidates", []))} candidates'
          + (f', fallback: {eps["fallback"]}' if 'fallback' in eps else '') + ')')


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument('--skip-osqp', action='store_true')
    ap.add_argument('--osqp-limit', type=float, default=5.0)
    ap.add_argument('--compare-exchange', action='store_true',
                    help='also train the simulated Cartesian cases with the exchange method alone (slow)')
    ap.add_argument('--thread-child', action='store_true', help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.thread_child:
        thread_child()
        return
    print('== SISO m=500, N=36000 at 200 Hz (180 s of 1 kHz data)')
    tp, ex = prepare(1, 180.0, 500)
    g = ex['gram']
    t, res = run('passive (default: exchange through the dual, daqp)', tp, g, SynthesisOptions())
    rp = synthesize_ifir(g, SynthesisOptions(method='primal'))
    sp_ = rp.timings['solve'] + rp.timings['cuts']
    print(f'  daqp/primal: solve {sp_:.3f} s, status {rp.status}, cost rel diff '
          f'{(rp.objective - res.objective) / res.objective:+.2e}')
    ru = synthesize_ifir(g, SynthesisOptions(enforce_passivity=False))
    ours = t['gram'] + ru.timings['solve']
    print(f'  unconstrained: gram + solve {ours:.4f} s, cost {ru.objective:.8g}, certified '
          f'{ru.certificate.certified} (min_eig_F {ru.certificate.min_eig_F:.3g})')
    td = dense_lstsq_seconds(ex, 500)
    print(f'  (a) dense-regressor lstsq m=500: {td:.3f} s = {td / ours:.1f}x our gram + solve')
    n_py, m_py = 6000, 100
    tpy, why = pyvrft_seconds(ex, m_py, n_py)
    if tpy is None:
        print(f'  (b) pyvrft: {why}')
    else:
        t0 = time.perf_counter()
        gs = gram_mod.ifir_gram(ex['e'][:n_py], ex['u'][:n_py], m_py, TS, valid=ex['valid'][:n_py])
        synthesize_ifir(gs, SynthesisOptions(enforce_passivity=False))
        ts_ = time.perf_counter() - t0
        print(f'  (b) pyvrft 1.2 vrft.design, smaller m={m_py}, N={n_py} (m=500, N=36000 too slow): '
              f'{tpy:.3f} s = {tpy / ts_:.0f}x our gram + solve ({ts_:.4f} s) on the same basis and data')
    if not args.skip_osqp:
        osqp_line(g, res, args.osqp_limit, 'SISO')
    threads_compare()
    whole_training(1, 180.0, 500)

    print('== MIMO 3x3 m=200, N=12000 at 200 Hz (60 s of 1 kHz data)')
    tp, ex = prepare(3, 60.0, 200)
    t, res = run('passive (default options: eps 1e-4, M 1000; method auto)', tp, ex['gram'], SynthesisOptions())
    td = dense_lstsq_seconds(ex, 200)
    ru = synthesize_ifir(ex['gram'], SynthesisOptions(enforce_passivity=False))
    print(f'  (a) dense-regressor lstsq: {td:.3f} s = {td / (t["gram"] + ru.timings["solve"]):.1f}x our gram + solve')
    if not args.skip_osqp:
        osqp_line(ex['gram'], res, args.osqp_limit, 'MIMO')
    whole_training(3, 60.0, 200)
    simulated_cartesian(args.compare_exchange)


def simulated_cartesian(compare_exchange):
    """The Cartesian experiments' training: 60 s of probing the simulated FR3 (the MuJoCo model with
    the libfranka pipeline), then each experiment's trainer section (m = 200, eps = 1 N s/m, M = 400)."""
    from dataclasses import replace
    import tempfile
    from ifir_ros.core.training.pipeline import train
    from ifir_ros.experiment.probing import probe
    from ifir_ros.experiment.setup_config import load_setup
    setups = [load_setup(name) for name in ('cartesian_mimo_mr1', 'cartesian_mimo_mr2')]
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        data = probe(setups[0], tmp, say=lambda line: None)
        print(f'== MIMO 3x3 m=200 on 60 s of simulated Cartesian probing ({time.perf_counter() - t0:.1f} s to simulate)')
    for setup in setups:
        for label, method in [('auto', 'auto')] + ([('exchange only', 'dual')] if compare_exchange else []):
            options = setup.trainer.training
            ifir_only = replace(options, baselines=(), passivity=replace(options.passivity, method=method))
            report = train(data, ifir_only).report['controllers']['ifir']
            tm = report['timings']
            stages = ', '.join(f'{k} {tm[k]:.4f}' for k in ('resample', 'virtual_error', 'gram', 'solve', 'cuts',
                                                            'certificate') if k in tm)
            print(f'{setup.name} ({label}): the iFIR file after {report["seconds"]:.3f} s, its last synthesis '
                  f'{report.get("synthesis_seconds", report["seconds"]):.3f} s | {stages}')
            if 'eps_selection_seconds' in report:
                print(f'    eps by the predicted rule: {report["eps_selection_seconds"]:.3f} s of it, every '
                      'candidate synthesis and its predicted selection profile')
            print(f'    status {report["status"]}, solver {report["solver"]}, rounds {report["rounds"]}, '
                  f'cost {report["objective"]:.8g}')


if __name__ == '__main__':
    main()
