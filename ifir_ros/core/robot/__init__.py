"""The robot: FR3 kinematics, limits and joint names, and the passive pose task.

- ``kinematics``: the modified-DH table, limits and joint names (the one source), FK, flange pose,
  the 6×7 Jacobian.
- ``pose_task``: the orientation and null-space task added to J_v^T F.
"""
