"""The rows of one experiment's results.json, one per non-Bode profile.

Each row holds every controller's NRMSE, stability, torque figures (`evaluation.Run.torque`) and
prediction beside the paper's numbers.
"""
from ifir_ros.core.signals.metrics import improvement_pct

__all__ = ['NAMES', 'summary_rows']

# The controllers a row holds, in the tables' order.
NAMES = ('pid', 'ifir', 'ifir_unconstrained')


def summary_rows(outcome):
    """results.json rows: one per (case, non-Bode profile)."""
    exp = outcome.setup.exp
    paper = {p: i for i, p in enumerate(exp['paper.profiles'])}
    rows = []
    for profile in [p for p in exp['profiles'] if p != 'bode']:
        runs = {r.controller: r for r in outcome.runs if r.profile == profile}
        nrmse_ = {c: (runs[c].nrmse if c in runs else None) for c in NAMES}
        stable = {c: (runs[c].stable if c in runs else None) for c in NAMES}
        imp = (improvement_pct(nrmse_['pid'], nrmse_['ifir'])
               if nrmse_['pid'] is not None and nrmse_['ifir'] is not None else None)
        predicted = outcome.training.get('predicted', {}).get(profile, {})
        predicted_torque = outcome.training.get('predicted_torque', {}).get(profile, {})
        torque = {c: (runs[c].torque if c in runs else None) for c in NAMES}
        row = {'case': exp['case'], 'profile': profile, 'nrmse': nrmse_, 'improvement_pct': imp,
               'stable': stable,
               'torque_rms': {c: None if t is None else t[0] for c, t in torque.items()},
               'torque_rate_rms': {c: None if t is None else t[1] for c, t in torque.items()},
               'predicted': {c: predicted.get(c) for c in NAMES},
               'predicted_torque_rate_rms': {c: (predicted_torque.get(c) or {}).get('torque_rate_rms')
                                             for c in NAMES},
               'prediction_band': outcome.training.get('prediction_band')}
        if profile in paper:
            i = paper[profile]
            row['paper'] = {'pid': _at(exp['paper.pid'], i), 'ifir': _at(exp['paper.ifir'], i),
                            'improvement_pct': _at(exp['paper.improvement_pct'], i)}
            if exp['paper.ifir_unconstrained']:
                row['paper']['ifir_unconstrained'] = exp['paper.ifir_unconstrained']
        rows.append(row)
    return rows


def _at(values, i):
    return values[i] if i < len(values) else None
