"""FR3 figures used to build the simulated robot (public Franka specifications, see docs/fr3.md).

Everything is in SI units; joint-indexed arrays have shape (7,) and follow fr3_joint1..7.
"""
import numpy as np

from ifir_ros.core.robot import kinematics as kin

# Kinematics and limits have one home, the controllers' model in ifir_ros.core.robot.kinematics.
JOINT_NAMES = kin.JOINT_NAMES
# Modified (Craig) DH rows (a, d, alpha) for joints 1..7, then the flange offset.
DH = np.column_stack((kin.DH_A[:7], kin.DH_D[:7], kin.DH_ALPHA[:7]))
FLANGE_D = float(kin.DH_D[7])

Q_MIN, Q_MAX, DQ_MAX, TAU_MAX = kin.Q_MIN, kin.Q_MAX, kin.DQ_MAX, kin.TAU_MAX
TAU_RATE_MAX = 1000.0  # Nm/s, i.e. 1 Nm per 1 ms tick

# Link inertials in the DH link frames: mass, CoM (3,), (Ixx, Iyy, Izz, Ixy, Ixz, Iyz).
LINK_MASS = np.array([2.92747, 2.93554, 2.24490, 2.61560, 2.32712, 1.81704, 0.62714])
LINK_COM = np.array([
    [4.1e-7, -0.018125, -0.038604],
    [0.003183, -0.074322, 0.008815],
    [0.040702, -0.004820, -0.028973],
    [-0.045910, 0.063049, -0.008519],
    [-0.001604, 0.029254, -0.097297],
    [0.059713, -0.041029, -0.010169],
    [0.004523, 0.008626, -0.016163],
])
LINK_INERTIA = np.array([
    [0.023927, 0.022482, 0.006350, 1.33e-5, -1.14e-4, -1.995e-3],
    [0.041939, 0.025145, 0.061702, 2.03e-4, 4.078e-3, -4.225e-3],
    [0.024101, 0.019741, 0.019044, 2.405e-3, -2.856e-3, -2.104e-3],
    [0.034530, 0.028882, 0.041255, 1.3226e-2, 1.0151e-2, -9.76e-4],
    [0.051610, 0.047877, 0.016424, -5.715e-3, -3.567e-3, 1.0674e-2],
    [0.005412, 0.014058, 0.016081, 6.193e-3, 1.422e-3, -1.314e-3],
    [2.109e-4, 1.772e-4, 5.99e-5, -2.43e-5, 4.56e-5, 8.74e-5],
])

# Joint dynamics as felt through the torque interface (identified values).
ARMATURE = np.array([0.195, 0.195, 0.195, 0.195, 0.074, 0.074, 0.074])
DAMPING = np.full(7, 0.21)
FRICTION = np.array([1.137, 1.137, 1.137, 1.137, 0.763, 0.44, 0.248])

HOME = kin.HOME
CHECK_Q = np.array([0.0, -np.pi / 4, 0.0, -3 * np.pi / 4, 0.0, np.pi / 2, np.pi / 4])
CHECK_FLANGE = np.array([0.3069, 0.0, 0.5903])
