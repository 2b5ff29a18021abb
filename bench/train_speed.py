"""Training speed benchmark: synthetic flexible plant -> VRFT -> Gram -> passive iFIR -> certificate.

Run:  OPENBLAS_NUM_THREADS=1 .venv/bin/python bench/train_speed.py [--skip-osqp]

Plant (own LTI model, torque -> velocity, collocated so passive): rigid inertia J with viscous
damping plus two lightly damped modes, G(s) = 1/(J s + c) + sum_i r_i s / (s^2 + 2 z_i w_i s + w_i^2),
simulated at 1 kHz under a multisine torque with a weak velocity feedback (keeps the drift
bounded, like the PD probe), with velocity measurement noise. Figures are printed, nothing asserted.
"""
import argparse
import os
import sys
import time

os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

import numpy as np                                          # noqa: E402
import scipy.signal as sig                                  # noqa: E402

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..'))
from ifir_ros.core import gram as gram_mod                  # noqa: E402
from ifir_ros.core.synthesis import SynthesisOptions, synthesize_ifir   # noqa: E402

FS = 1000.0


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
    for ch in range(nc):
        w = np.zeros_like(t)
        for f in np.geomspace(0.2, 30.0, 40):
            w += np.cos(2 * np.pi * f * t + rng.uniform(0, 2 * np.pi))
        w *= 0.5 / np.sqrt(40)
        # Closed loop u = w - kv y (y strictly proper: D = 0), simulated as one LTI system.
        Acl = Ad - kv * Bd @ Cd
        sysd = (Acl, Bd, np.vstack([Cd, -kv * Cd]), np.array([[0.0], [1.0]]), 1 / FS)
        _, out, _ = sig.dlsim(sysd, w)
        u_all.append(out[:, 1])
        y_all.append(out[:, 0] + noise * rng.standard_normal(len(t)))
    u, y = np.array(u_all).T, np.array(y_all).T
    if nc > 1:                                       # light cross coupling between channels
        y = y @ (np.eye(nc) + 0.05 * (np.ones((nc, nc)) - np.eye(nc)))
    return u, y


def resample_mean(u, y, D):
    """DESIGN.md `mean`: y_s[n] = mean(y[nD-D+1..nD]), u_s[n] = mean(u[nD..nD+D-1])."""
    n = (len(u) - D) // D
    idx = np.arange(1, n) * D
    ys = np.stack([y[idx - j] for j in range(D)]).mean(axis=0)
    us = np.stack([u[idx + j] for j in range(D)]).mean(axis=0)
    return us, ys


def virtual_error(y, ts, tau=0.05):
    """Exact inverse of the ZOH first-order model: r[k] = (y[k+1] - a y[k]) / (1 - a); e = r - y."""
    a = np.exp(-ts / tau)
    r = (y[1:] - a * y[:-1]) / (1 - a)
    return r - y[:-1]


def gram_of(e, u, m, ts):
    """The fast ifir_gram when another engineer has added it, else the dense reference."""
    fast = getattr(gram_mod, 'ifir_gram', None)
    if fast is not None:
        return fast(e, u, m, ts), 'ifir_gram'
    return gram_mod.dense_gram(e, u, m, ts), 'dense_gram (ifir_gram not present)'


def pipeline(nc, seconds, m, ts, options, seed=0):
    """Run all stages; return (timings dict, result, extras)."""
    D = int(round(ts * FS))
    u, y = simulate(nc, seconds, seed)
    t = {}
    t0 = time.perf_counter()
    us, ys = resample_mean(u, y, D)
    t['resample'] = time.perf_counter() - t0
    t0 = time.perf_counter()
    e = virtual_error(ys, ts)
    us = us[:-1]
    t['virtual_error'] = time.perf_counter() - t0
    t0 = time.perf_counter()
    g, gname = gram_of(e, us, m, ts)
    t['gram'] = time.perf_counter() - t0
    res = synthesize_ifir(g, options)
    t['solve'] = res.timings['solve'] + res.timings['cuts']
    t['certificate'] = res.timings['certificate']
    t['total'] = sum(t.values())
    return t, res, dict(e=e, u=us, gram=g, gram_name=gname)


def show(label, t, res):
    c = res.certificate
    print(f'{label}: total {t["total"]:.3f} s | ' + ', '.join(f'{k} {v:.4f}' for k, v in t.items() if k != 'total'))
    print(f'    status {res.status}, rounds {res.rounds}, rows {res.n_constraints}, cost {res.objective:.6g}, '
          f'min_eig_F {c.min_eig_F:.3g}, bound {c.bound:.3g} (grid {c.grid}), solver {res.solver}')


def dense_lstsq_seconds(e, u, m, ts):
    t0 = time.perf_counter()
    phi, rows = gram_mod.regressor_rows(e, m, ts)
    np.linalg.lstsq(phi, u[rows], rcond=None)
    return time.perf_counter() - t0


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument('--skip-osqp', action='store_true')
    args = ap.parse_args()
    ts = 0.005
    print('== SISO m=500, N=36000 at 200 Hz (180 s of 1 kHz data)')
    opts = SynthesisOptions()
    t, res, ex = pipeline(1, 180.0, 500, ts, opts)
    show('passive daqp/primal (default)', t, res)
    print(f'    gram by {ex["gram_name"]}')
    g = ex['gram']
    for method in ('dual',):
        r2 = synthesize_ifir(g, SynthesisOptions(method=method))
        print(f'  daqp/{method}: solve {r2.timings["solve"] + r2.timings["cuts"]:.3f} s, status {r2.status}, '
              f'cost {r2.objective:.6g} (rel diff {abs(r2.objective - res.objective) / res.objective:.2e})')
    for solver in ('piqp', 'clarabel'):
        r2 = synthesize_ifir(g, SynthesisOptions(solver=solver))
        print(f'  {solver}/primal: solve {r2.timings["solve"] + r2.timings["cuts"]:.3f} s, status {r2.status}, '
              f'cost rel diff {abs(r2.objective - res.objective) / res.objective:.2e}')
    ru = synthesize_ifir(g, SynthesisOptions(enforce_passivity=False))
    print(f'  unconstrained: solve {ru.timings["solve"]:.4f} s, cost {ru.objective:.6g}, certified '
          f'{ru.certificate.certified} (min_eig_F {ru.certificate.min_eig_F:.3g})')
    td = dense_lstsq_seconds(ex['e'], ex['u'], 500, ts)
    print(f'  (a) dense-regressor lstsq: {td:.3f} s -> ratio to our unconstrained gram+solve '
          f'{td / (t["gram"] + ru.timings["solve"]):.1f}x')
    if not args.skip_osqp:
        r2 = synthesize_ifir(g, SynthesisOptions(solver='osqp', tol=1e-6))
        s2 = r2.timings['solve'] + r2.timings['cuts']
        print(f'  (c) osqp/primal eps 1e-6: solve {s2:.2f} s ({s2 / (t["solve"]):.1f}x default), status '
              f'{r2.status}, cost rel diff {abs(r2.objective - res.objective) / res.objective:.2e}')

    print('== MIMO 3x3 m=200, N=12000 at 200 Hz')
    t, res, ex = pipeline(3, 60.0, 200, ts, SynthesisOptions())
    show('passive daqp/dual (default)', t, res)
    if not args.skip_osqp:
        r2 = synthesize_ifir(ex['gram'], SynthesisOptions(solver='osqp', method='primal', tol=1e-6))
        s2 = r2.timings['solve'] + r2.timings['cuts']
        print(f'  (c) osqp/primal: solve {s2:.2f} s ({s2 / t["solve"]:.1f}x), status {r2.status}, '
              f'cost rel diff {abs(r2.objective - res.objective) / res.objective:.2e}')


if __name__ == '__main__':
    main()
