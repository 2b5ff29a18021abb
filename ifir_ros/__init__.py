"""ifir_ros: passive data-driven iFIR velocity control (Zhang, Wang, Forni) for torque-controlled arms.

``ifir_ros.core`` holds the pure math (no ROS, no MuJoCo); ``ifir_ros.runtime`` the pure objects the
ROS nodes and the embedded runner drive; ``ifir_ros.nodes`` the thin rclpy adapters.
"""
__version__ = '0.1.0'
