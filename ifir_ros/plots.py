"""Figures of an experiment report (matplotlib, Agg). Colours as in the paper.

Target M_r(r) black, passive iFIR red, PID blue, non-passive iFIR grey. Every function takes arrays
and a path and writes one PNG; computing stays elsewhere (python-control's *_response / *_plot split).
"""
import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

COLOURS = {'target': 'black', 'ifir': 'tab:red', 'pid': 'tab:blue', 'ifir_unconstrained': 'tab:gray',
           'open_loop': 'tab:blue'}
LABELS = {'target': 'target $M_r(r)$', 'ifir': 'passive iFIR', 'pid': 'PID',
          'ifir_unconstrained': 'iFIR (no passivity constraint)'}


def _finish(fig, path):
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def time_response_plot(path, t, target, responses, title, ylabel, channel_names=None):
    """Closed-loop responses against the target. ``responses``: {name: (N,) or (N, nc)}."""
    target = np.atleast_2d(np.asarray(target).T).T
    nc = target.shape[1]
    fig, axes = plt.subplots(nc, 1, figsize=(7, 2.4 * nc + 0.6), sharex=True, squeeze=False)
    for c in range(nc):
        ax = axes[c, 0]
        ax.plot(t, target[:, c], color=COLOURS['target'], lw=1.6, label=LABELS['target'])
        for name, y in responses.items():
            y = np.atleast_2d(np.asarray(y).T).T
            ax.plot(t[:len(y)], y[:, c], color=COLOURS.get(name, None), lw=1.0, label=LABELS.get(name, name))
        ax.set_ylabel(channel_names[c] if channel_names else ylabel)
        ax.grid(alpha=0.3)
    axes[0, 0].set_title(title)
    axes[0, 0].legend(fontsize=8, loc='best')
    axes[-1, 0].set_xlabel('time [s]')
    return _finish(fig, path)


def _bode_axes(title, w_model, model_response, model_label):
    """Gain and phase axes with the reference model drawn in black."""
    fig, (ax_g, ax_p) = plt.subplots(2, 1, figsize=(6.5, 5.5), sharex=True)
    ax_g.semilogx(w_model, 20 * np.log10(np.abs(model_response)), color=COLOURS['target'], label=model_label)
    ax_p.semilogx(w_model, np.degrees(np.unwrap(np.angle(model_response))), color=COLOURS['target'])
    ax_g.set_ylabel('gain [dB]')
    ax_p.set_ylabel('phase [deg]')
    ax_p.set_xlabel('frequency [rad/s]')
    ax_g.set_title(title)
    for ax in (ax_g, ax_p):
        ax.grid(alpha=0.3, which='both')
    return fig, ax_g, ax_p


def bode_points_plot(path, w_model, model_response, points, title):
    """Sampled closed-loop Bode points against M_r. ``points``: {name: (w, gain, phase_rad)}."""
    fig, ax_g, ax_p = _bode_axes(title, w_model, model_response, '$M_r$')
    for name, (w, gain, phase) in points.items():
        ax_g.semilogx(w, 20 * np.log10(gain), 'o', color=COLOURS.get(name), label=LABELS.get(name, name))
        ax_p.semilogx(w, np.degrees(phase), 'o', color=COLOURS.get(name))
    ax_g.legend(fontsize=8)
    return _finish(fig, path)


def passivity_plot(path, curves, title):
    """lambda_min F over frequency per controller. ``curves``: {name: (w [rad/s], lam_min)}.

    Frequency rather than theta = w ts, because controllers at different rates share the plot.
    """
    fig, ax = plt.subplots(figsize=(6.5, 3.5))
    for name, (w, lam) in curves.items():
        ax.semilogx(w[1:], lam[1:], color=COLOURS.get(name), lw=1.0, label=LABELS.get(name, name))
    ax.axhline(0.0, color='k', lw=0.8, ls='--')
    ax.set_xlabel(r'frequency $\omega = \theta / T_s$ [rad/s], up to each Nyquist frequency')
    ax.set_ylabel(r'$\lambda_{min} F(\theta)$')
    ax.set_title(title)
    ax.grid(alpha=0.3, which='both')
    ax.legend(fontsize=8)
    return _finish(fig, path)


def open_loop_plot(path, w, response, w_model, model_response, title):
    """Open-loop estimate u -> y from probing data (points) with the reference model for scale."""
    fig, ax_g, ax_p = _bode_axes(title, w_model, model_response, '$M_r$')
    response = np.asarray(response)
    ax_g.semilogx(w, 20 * np.log10(np.abs(response)), 'o-', color=COLOURS['open_loop'], ms=4,
                  label='estimated plant $P$ (probe data)')
    ax_p.semilogx(w, np.degrees(np.unwrap(np.angle(response))), 'o-', color=COLOURS['open_loop'], ms=4)
    ax_g.legend(fontsize=8)
    return _finish(fig, path)
