"""Continuous uncertainty models for robot motion (Timcenko & Allen, 1992) on a simulated PUMA-560.

Layout: everything but ``puma_uncertainty.ros``, ``puma_uncertainty.nodes`` and the
``puma_uncertainty.clients`` (the ROS transport) is ROS-free and imports no rclpy.
"""
__version__ = "0.1.0"
