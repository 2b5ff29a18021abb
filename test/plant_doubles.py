"""Test doubles shared by the runtime tests: a decoupled joint plant standing in for Fr3Sim."""
from dataclasses import dataclass

import numpy as np

from ifir_ros.core.controllers.spec import ControllerSpec

# Joint 7 as felt through the torque interface (fr3.md): armature-dominated inertia, viscous damping.
INERTIA = np.array([0.195, 0.195, 0.195, 0.195, 0.074, 0.074, 0.074])
DAMPING = 0.21


@dataclass
class PlantState:
    q: np.ndarray
    dq: np.ndarray
    tau: np.ndarray
    t: float


class DecoupledPlant:
    """Seven decoupled rigid joints J ddq = tau - b dq at 1 ms (semi-implicit Euler), Fr3Sim-like API."""

    def __init__(self, q0, dq0=None, inertia=INERTIA, damping=DAMPING):
        self.q = np.array(q0, dtype=float)
        self.dq = np.zeros(7) if dq0 is None else np.array(dq0, dtype=float)
        self.inertia = np.asarray(inertia, float)
        self.damping = float(damping)
        self.tau = np.zeros(7)
        self.t = 0.0
        self.error = None
        self.steps = 0
        self.reset_to = None
        self.recovered = 0

    @property
    def state(self):
        return PlantState(self.q.copy(), self.dq.copy(), self.tau.copy(), self.t)

    def step(self, tau):
        if tau is not None:
            self.tau = np.array(tau, dtype=float)
        self.dq = self.dq + 0.001 * (self.tau - self.damping * self.dq) / self.inertia
        self.q = self.q + 0.001 * self.dq
        self.t = round(self.t + 0.001, 9)
        self.steps += 1
        return self.state

    def reset(self, pose):
        self.reset_to = pose
        self.dq[:] = 0.0
        self.t = 0.0

    def recover(self):
        self.recovered += 1
        self.error = None


def pid_spec(kp, ki=0.0, kd=0.0, ts=0.005, nc=1):
    eye = np.eye(nc)
    return ControllerSpec(kind='pid', ts=ts, nc=nc, kp=kp * eye, ki=ki * eye, kd=kd * eye)


def ifir_spec(h, gamma, ts=0.005, nc=1):
    h = np.asarray(h, float)
    H = np.einsum('k,ij->kij', h, np.eye(nc))
    return ControllerSpec(kind='ifir', ts=ts, nc=nc, order=len(h), H=H, Gamma=gamma * np.eye(nc))
