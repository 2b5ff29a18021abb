"""Pure numerical core: controllers, reference models, VRFT, passive synthesis, certificates, files.

Nothing in this package imports rclpy or mujoco.
"""
