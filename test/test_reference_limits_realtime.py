"""References that cannot drive the arm past its limits, through the real node processes in realtime.

One realtime graph (bridge + controller, the parameters of ``config/ros_demo.yaml``: joint 7 with
the 1 m strip, the committed joint_nominal iFIR) runs the three cases in turn: (a) a step from 0
to ``reference_limit`` (and back, so joint 7 stays clear of its position limits), (b) +1e308 and
-1e308 at 50 Hz, (c) the same joint named twice. The arm's peak velocity, from the recorded
``franka/joint_states``, stays under the velocity limit and ``franka/error`` stays '' throughout;
in (b) and (c), refused, the arm holds the last valid reference (rest) and the controller's
diagnostics count every refusal. Assertions are on recorded states and events with generous
timeouts, never on how fast a loaded machine runs a phase.
"""
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip('rclpy')
pytestmark = pytest.mark.realtime   # graphs on the wall clock: run one at a time (conftest.py)

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import String  # noqa: E402

from ros_support import Graph, Recorder, write_params  # noqa: E402
from ifir_ros.core.robot.kinematics import DQ_MAX  # noqa: E402
from ifir_ros.params.schema import load_parameter_file, node_section  # noqa: E402
from ifir_ros.nodes.common import DIAGNOSTICS_QOS, LATCHED_QOS, REFERENCE_QOS  # noqa: E402
from ifir_ros.runtime.controller_config import ControllerConfig  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
CONTROLLER_FILE = ROOT / 'results' / 'joint_nominal' / 'controllers' / 'ifir.yaml'
LIMIT = float(ControllerConfig().reference_limit[6])   # joint 7's default reference_limit
PERIOD = 0.02                                          # 50 Hz, as the hostile battery sent them
# Joint 7 holding a zero reference (it was at rest to 0.1 rad/s before), as the mean over a refused
# phase [rad/s]: an accepted 0.5 rad/s (the smallest refused value, the duplicates' first) would
# average over 0.4 in the phase's 0.5 s. A mean, not a peak: on a loaded machine a normally
# scheduled 200 Hz loop's delays alone can swing the strip past a few tenths of a rad/s.
REST = 0.2


def _params(tmp_path):
    demo = load_parameter_file(ROOT / 'config' / 'ros_demo.yaml')
    bridge = dict(node_section(demo, 'bridge'))
    controller = dict(node_section(demo, 'controller'))
    # A loaded 2-core machine stalls processes for tens of ms: the robot's 20 ms watchdog and the
    # 10 ms state timeout are not what this test is about.
    bridge.update(command_timeout=0.5)
    controller.update(controller_file=str(CONTROLLER_FILE), state_timeout=0.2, stall_timeout=0.5,
                      diagnostics_period=0.2)
    return write_params(tmp_path / 'p.yaml', {'bridge': bridge, 'controller': controller})


class _Run:
    """The graph, the recorded states, ``franka/error``, the controller's diagnostics, and a
    reference publisher whose phases are kept in wall time (the realtime states' stamps)."""

    def __init__(self, tmp_path):
        self.graph = Graph(tmp_path, _params(tmp_path))
        node = self.graph.node
        self.rec = Recorder(self.graph, commands=True)
        self.errors = []
        self.refused = []   # count_reference_refused of each controller diagnostic
        node.create_subscription(String, 'franka/error', lambda m: self.errors.append(m.data),
                                 LATCHED_QOS)
        node.create_subscription(DiagnosticArray, 'diagnostics', self._diag, DIAGNOSTICS_QOS)
        self.pub = node.create_publisher(JointState, 'reference/joint_velocity', REFERENCE_QOS)
        self.phases = {}
        self.last_diag = {}

    def _diag(self, msg):
        for s in msg.status:
            values = {kv.key: kv.value for kv in s.values}
            if s.name == 'controller' and 'count_reference_refused' in values:
                self.refused.append(int(values['count_reference_refused']))
                self.last_diag = values

    def send(self, name, names, velocities, seconds, until=None, at_least=0.0):
        """Publish one reference at 50 Hz for ``seconds`` of wall time, or from ``at_least`` s on
        until ``until()``; keep the phase's span. Returns whether ``until`` came true."""
        t0 = time.time()
        start = time.monotonic()
        done = False
        while time.monotonic() < start + seconds:
            self.pub.publish(JointState(name=list(names), velocity=[float(v) for v in velocities]))
            self.graph.spin_for(PERIOD)
            done = until is not None and until()
            if done and time.monotonic() >= start + at_least:
                break
        self.phases[name] = (t0, time.time())
        return done

    def refuse(self, name, names, velocities):
        """Send a reference that must be refused for 0.5 s at least, and until the controller's
        diagnostics have counted a refusal of it (however long a loaded machine takes to take
        one from the queue, which keeps the newest 10). Returns whether it was counted."""
        before = self.refused[-1] if self.refused else 0
        return self.send(name, names, velocities, 30.0, at_least=0.5,
                         until=lambda: self.refused and self.refused[-1] > before)

    def quiet(self, window=0.3, tol=0.1):
        """Whether joint 7 was at rest (|dq7| < ``tol``) in the newest ``window`` s recorded."""
        end = self.rec.last_tick()
        recent = [self.rec.states[k][1][6] for k in self.rec.states if k > end - window * 1000]
        # Not every state arrives: a loaded machine drops some of the 1 kHz best-effort stream.
        return len(recent) >= 20 and max(map(abs, recent)) < tol

    def joint7(self):
        """Joint 7's newest recorded (q, dq) (this test may lag the 1 kHz states)."""
        q, dq = self.rec.states[self.rec.last_tick()][:2]
        return q[6], dq[6]

    def dq(self, phase=None):
        """Recorded joint velocities (n, 7): all, or those stamped within ``phase``."""
        ticks, _, dq = self.rec.series()
        if phase is None:
            return dq
        t0, t1 = self.phases[phase]
        return dq[(ticks >= t0 * 1000) & (ticks <= t1 * 1000)]


def _report(run):
    """Print each phase's duration, joint 7's position at its ends and its velocity range."""
    ticks, q, dq = run.rec.series()
    for name, (t0, t1) in run.phases.items():
        keep = (ticks >= t0 * 1000) & (ticks <= t1 * 1000)
        if keep.any():
            print(f'{name}: {t1 - t0:.3f} s, q7 {q[keep, 6][0]:.3f} -> {q[keep, 6][-1]:.3f} rad, '
                  f'dq7 in [{dq[keep, 6].min():.3f}, {dq[keep, 6].max():.3f}] rad/s')


def test_step_to_the_limit_huge_values_and_repeated_names_stay_under_the_velocity_limit(tmp_path):
    run = _Run(tmp_path)
    j7 = ['fr3_joint7']
    try:
        run.graph.start('bridge')
        run.graph.start('controller')
        # The controller certifies the 500-tap iFIR before it runs: a loaded machine takes a while.
        # The test's own state subscription may match after the controller's: wait for both.
        assert run.graph.spin_until(lambda: len(run.rec.commands) > 50 and bool(run.rec.states), 120)
        run.send('rest', j7, [0.0], 0.3)
        q0 = run.joint7()[0]
        # (a) A step from 0 to the limit until joint 7 runs at it, then to -limit until it is back
        # where it started (as long as a loaded machine takes), then rest. 1 rad of travel at
        # most, as far as this test has seen: even seconds behind, joint 7 stays clear of its
        # position limits, and a stalled test's reference times out after reference_timeout.
        run.send('step_up', j7, [LIMIT], 20.0,
                 until=lambda: run.joint7()[1] > 0.95 * LIMIT or run.joint7()[0] > q0 + 1.0)
        run.send('step_down', j7, [-LIMIT], 20.0, until=lambda: run.joint7()[0] < q0)
        # Rest until the strip's swing has died out (the refused cases below must hold rest).
        run.send('settle_a', j7, [0.0], 20.0, until=run.quiet)
        # None of the valid references of (a) was refused (every diagnostic so far came before (c)).
        valid_refused = run.refused[-1] if run.refused else 0
        # (c) One joint named twice: refused, the last valid reference (0) holds.
        counted = [run.refuse('repeated', ['fr3_joint7', 'fr3_joint7'], [0.5, 2.5])]
        # (b) Values that are not physical, either sign: refused like NaN.
        counted.append(run.refuse('huge_plus', j7, [1e308]))
        counted.append(run.refuse('huge_minus', j7, [-1e308]))
        run.send('settle_b', j7, [0.0], 0.3)
        recorded = run.rec.wait_for_states(until=run.phases['settle_b'][1], timeout=60)
    finally:
        run.graph.close()
    _report(run)
    assert recorded and all(counted), (counted, run.rec.last_tick(), run.refused[-3:])
    peak = np.abs(run.dq()).max(axis=0)
    print(f'peak |dq| per joint {np.round(peak, 3)} rad/s (limits {DQ_MAX}); reference_limit '
          f'{LIMIT:.3f}; errors {set(run.errors)}; '
          f'controller {({k: v for k, v in run.last_diag.items() if k.startswith("count_")})}')
    assert not any(run.errors), run.errors                 # no abort at any point
    assert valid_refused == 0
    assert np.all(peak < DQ_MAX), peak
    # (a) The step was tracked (not refused), and stayed under the limit (the whole case: a loaded
    # controller may take the step's references late).
    t0, t1 = run.phases['step_up'][0], run.phases['settle_a'][1]
    run.phases['a'] = (t0, t1)
    up = run.dq('a')[:, 6].max()
    assert 0.8 * LIMIT < up < DQ_MAX[6], up
    # (b), (c) Refused: the arm stays at the rest it was told last.
    for phase in ('repeated', 'huge_plus', 'huge_minus'):
        held = run.dq(phase)[:, 6]
        assert held.size >= 20 and abs(held.mean()) < REST, (phase, held.size, held.mean())

