"""MuJoCo FR3 with libfranka's torque interface and flexible payloads (no ROS).

>>> from sim_bridge import Fr3Sim
>>> sim = Fr3Sim(payload='strip', strip_length=1.0, seed=0)
>>> sim.reset('joint_space')
>>> s = sim.step([0.0] * 7)
"""
from .mjcf import ModelOptions as ModelOptions
from .mjcf import RigidLoad as RigidLoad
from .mjcf import fr3_mjcf as fr3_mjcf
from .sim import COMM_ABORT as COMM_ABORT
from .sim import DISCONTINUITY_ABORT as DISCONTINUITY_ABORT
from .sim import POSITION_ABORT as POSITION_ABORT
from .sim import VELOCITY_ABORT as VELOCITY_ABORT
from .sim import Fr3Sim as Fr3Sim
from .sim import SimState as SimState
from .sim import SimulationError as SimulationError
from .strip import StripParams as StripParams
from .strip import strip_modes as strip_modes

__all__ = ['Fr3Sim', 'SimState', 'SimulationError', 'StripParams', 'RigidLoad', 'ModelOptions',
           'fr3_mjcf', 'strip_modes', 'VELOCITY_ABORT', 'POSITION_ABORT', 'DISCONTINUITY_ABORT', 'COMM_ABORT']
