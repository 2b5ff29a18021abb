"""The ``bridge`` diagnostics status, pure: `WindowStats` summarise one window's samples, and
`diagnostic_level` turns the robot's state and that window into OK, WARN or ERROR.

ERROR while the robot is aborted; WARN when, in realtime, the window's timing is degraded (the
thresholds below), when invalid commands were dropped in it, or when more than one node publishes
on the command topic; OK otherwise. Lockstep has no timing to
degrade: it runs as fast as the graph answers.
"""
import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus

from ifir_ros.runtime.clocks import SIM_DT

__all__ = ['WindowStats', 'timing_level', 'diagnostic_level']

# Degraded timing (WARN): the window's p99 tick period error above half a tick, the controller's
# command inter-arrival error above half its period, or a real-time factor outside 5 %.
_WARN_PERIOD_ERROR = 0.5
_WARN_COMMAND_JITTER = 0.5
_WARN_RTF = 0.05


class WindowStats:
    """Samples [s] collected between two diagnostics -> p50 / p99 / max, then cleared.

    Each diagnostics message thus describes its own window (about 1 s), so a reader can tell a
    start-up hiccup from steady-state behaviour.
    """

    def __init__(self, name):
        self.name = name
        self.samples = []

    def add(self, value):
        self.samples.append(value)

    def summary(self, nominal=None):
        """Dict ``<name>_p50 / _p99 / _max / _n`` (of |x - nominal| when nominal is given)."""
        x = np.asarray(self.samples)
        self.samples = []
        if not x.size:
            return {}
        if nominal is not None:
            x = np.abs(x - nominal)
        return {f'{self.name}_p50': float(np.percentile(x, 50)),
                f'{self.name}_p99': float(np.percentile(x, 99)),
                f'{self.name}_max': float(x.max()), f'{self.name}_n': int(x.size)}


def timing_level(values, command_period, realtime):
    """Diagnostic level and message of one window's timing (``values`` as in the diagnostics).

    Returns
    -------
    (level, message) : (bytes, str)
        WARN naming each degraded figure, else OK. Lockstep has no timing to degrade.
    """
    if not realtime:
        return DiagnosticStatus.OK, 'ok'
    problems = []
    if values.get('period_error_p99', 0.0) > _WARN_PERIOD_ERROR * SIM_DT:
        problems.append(f"tick period error p99 {values['period_error_p99'] * 1e3:.2f} ms")
    if values.get('command_jitter_p99', 0.0) > _WARN_COMMAND_JITTER * command_period:
        problems.append(f"command jitter p99 {values['command_jitter_p99'] * 1e3:.2f} ms")
    rtf = values.get('window_real_time_factor')
    if rtf is not None and abs(rtf - 1.0) > _WARN_RTF:
        problems.append(f'real-time factor {rtf:.2f}')
    if problems:
        return DiagnosticStatus.WARN, 'degraded timing: ' + ', '.join(problems)
    return DiagnosticStatus.OK, 'ok'


def diagnostic_level(values, error, dropped_in_window, command_period, realtime, overruns_in_window=0,
                     command_publishers=0):
    """(level, message) of the bridge status: ERROR while aborted, then WARN, then OK.

    ``overruns_in_window``: times in the window the bridge woke more than half a command timeout
    (at most 0.1 s) late (its host paused) and skipped the ticks it missed; degraded timing (WARN).
    ``command_publishers``: publishers on the command topic; more than one is a WARN in either
    time mode (the robot takes whichever command came last, so two controllers fight).
    """
    if error:
        return DiagnosticStatus.ERROR, f'aborted: {error} (call ~/recover)'
    level, message = timing_level(values, command_period, realtime)
    warnings = [] if level == DiagnosticStatus.OK else [message]
    if realtime and overruns_in_window:
        warnings.append(f'the bridge paused {overruns_in_window} time(s) and skipped the ticks it missed')
    if dropped_in_window:
        warnings.append(f'{dropped_in_window} invalid commands dropped')
    if command_publishers > 1:
        warnings.append(f'{command_publishers} publishers on the command topic (one controller '
                        'expected)')
    if not warnings:
        return level, message
    return DiagnosticStatus.WARN, '; '.join(warnings)
