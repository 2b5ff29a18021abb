"""The velocity-control law: what one controller period computes, as a pure block.

The controller node (``runtime/controller.py``), the prediction's channel loop
(``core/prediction/channel.py``) and its arm loop (``core/prediction/arm_model.py``) all run this
law, so a prediction runs the controller with the runtime's own averaging, error and torque map.

`VelocityLaw`, a block with declared inputs, state and outputs:

- inputs: a measurement at the state rate (`VelocityLaw.sample`: the joint velocity (7,), or a
  channel model's output (nc,)); at each controller tick the reference r and the measured
  output y (`VelocityLaw.step`);
- state: the sum and count of the measurements since the last tick and their last mean, the
  streaming controller, and what a bumpless change of controller kind needs (the offset it
  absorbs and the recent errors the new controller is primed on);
- outputs: the mean of the measurements since the last tick (`VelocityLaw.end_period`), the
  controller's output u and its error e = r - y (`VelocityLaw.step`).

The output maps turn the mean joint velocity into the law's output y and its u into joint torque:
`JointOutput` (u is the torque of the controlled joints) and `CartesianOutput` (y is the flange's
linear velocity J_v dq, and the torque J_v^T u plus the pose task of ``core/robot/pose_task.py``).
A channel model's output is the law's output itself.

Nothing here knows time: the caller decides when a tick is (the runtime's clock, the prediction's
every k-th model period) and which reference the law sees (the runtime shapes it, from y, between
``end_period`` and ``step``).
"""
from collections import deque

import numpy as np

from ifir_ros.core.robot.pose_task import pose_task_torque

__all__ = ['VelocityLaw', 'JointOutput', 'CartesianOutput']

# Errors kept for priming a new controller of another kind when the controller has no order.
DEFAULT_HISTORY = 3


class VelocityLaw:
    """The mean of the measurements since the last tick, e = r - y, u = C(e) + offset.

    Parameters
    ----------
    size : int
        Length of one measurement (7 joint velocities, or nc channel outputs).
    nc : int
        Channels of the controller (of r, y, e and u).
    controller : object, optional
        Streaming controller (``step(e) -> u``, ``reset()``; ``order`` if it has a FIR); None
        until one is loaded (`load`).
    offset_decay : float
        Factor per tick by which the offset absorbed at a kind change to a law without integral
        action decays (exp(-ts / tau) for a bleed time constant tau).

    Attributes
    ----------
    controller : object or None
        The controller in force.
    """

    def __init__(self, size, nc, controller=None, offset_decay=1.0):
        self.nc = int(nc)
        self.offset_decay = float(offset_decay)
        self._sum = np.zeros(size)
        self._count = 0
        self._mean = np.zeros(size)
        self.controller = controller
        self._offset_decays = False
        self._forget()

    # ----------------------------------------------------------------- measurement
    def sample(self, x):
        """Take one measurement at the state rate, (size,)."""
        self._sum += x
        self._count += 1

    def end_period(self):
        """The mean of the measurements since the last tick, (size,); it starts the next period.

        With none since the last tick, the last mean holds.
        """
        if self._count:
            self._mean = self._sum / self._count
        self._sum[:] = 0.0
        self._count = 0
        return self._mean

    # ----------------------------------------------------------------- the controller
    def step(self, r, y):
        """One controller period on the reference r and the measured output y, (nc,) each.

        Returns
        -------
        u, e : (nc,) ndarray
            The controller's output (with the offset a kind change absorbed) and e = r - y.
        """
        e = r - y
        u = np.asarray(self.controller.step(e), dtype=float).reshape(-1) + self._offset
        if self._offset_decays:
            self._offset *= self.offset_decay
        self._errors.append(e.copy())
        if len(self._errors) > self.history_length():
            self._errors.popleft()
        self._u_last = u
        return u, e

    def history_length(self):
        """Errors kept for priming a controller of another kind: the FIR's order, or 3."""
        m = getattr(self.controller, 'order', None)
        return int(m) if m else DEFAULT_HISTORY

    def reset(self):
        """Restart from a fresh state: the controller reset, no offset, no error history."""
        if self.controller is not None:
            self.controller.reset()
        self._forget()

    def load(self, controller):
        """Run ``controller`` from a fresh state."""
        self.controller = controller
        self._forget()

    def change_kind(self, controller, integrates):
        """Run ``controller``, of another kind, without a jump in the output.

        It is primed on the recent errors; the difference between the last output and its own is
        absorbed as an offset: constant if ``integrates`` (the new law has integral action), else
        decaying by ``offset_decay`` per tick.
        """
        u_new = np.zeros(self.nc)
        for e in self._errors:
            u_new = np.asarray(controller.step(e), dtype=float).reshape(-1)
        if self._errors:
            self._offset = self._u_last - u_new
        self._offset_decays = not integrates
        self.controller = controller

    def _forget(self):
        self._offset = np.zeros(self.nc)
        self._errors = deque()
        self._u_last = np.zeros(self.nc)


class JointOutput:
    """The controlled joints' velocities as the law's output; u is their torque [Nm].

    Parameters
    ----------
    indices : (nc,) array_like of int
        The controlled joints among fr3_joint1..7.
    """

    def __init__(self, indices):
        self.indices = np.asarray(indices, dtype=int)
        self._others = np.ones(7, bool)
        self._others[self.indices] = False

    def output(self, mean_dq):
        """y (nc,): the controlled joints' mean velocity [rad/s]."""
        return mean_dq[self.indices]

    def torque(self, u, others):
        """Joint torque (7,) [Nm]: u on the controlled joints, ``others`` (7,) on the rest."""
        tau = np.where(self._others, others, 0.0)
        tau[self.indices] += u
        return tau


class CartesianOutput:
    """The flange's linear velocity as the law's output; u is a force [N] on the flange.

    Its torque is J_v^T u plus the pose task that holds the flange's orientation and the arm's
    null-space posture at a reference pose.

    Parameters
    ----------
    kinematics : module or object
        ``forward_kinematics(q) -> (4, 4)``, ``jacobian(q) -> (6, 7)``.
    q_ref : (7,) array_like
        The pose whose flange orientation and null-space posture the task holds [rad].
    gains : TaskGains
    """

    def __init__(self, kinematics, q_ref, gains):
        self.kinematics = kinematics
        self.q_ref = np.array(q_ref, dtype=float)
        self.R_ref = np.asarray(kinematics.forward_kinematics(self.q_ref))[:3, :3].copy()
        self.gains = gains

    def jacobian(self, q):
        """The flange Jacobian J(q) (6, 7), linear rows first."""
        return np.asarray(self.kinematics.jacobian(q))

    def output(self, J, mean_dq):
        """y (3,): the flange's linear velocity J_v mean_dq [m/s] at the Jacobian J of the tick."""
        return J[:3] @ mean_dq

    def torque(self, u, J, q, dq):
        """Joint torque (7,) [Nm]: J_v^T u plus the pose task at the state (q, dq)."""
        R = np.asarray(self.kinematics.forward_kinematics(q))[:3, :3]
        return J[:3].T @ u + pose_task_torque(J, R, dq, q, self.R_ref, self.q_ref, self.gains)
