"""Thin rclpy adapters over ``ifir_ros.runtime`` objects, one node per module."""
