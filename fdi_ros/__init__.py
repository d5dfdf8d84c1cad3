"""fdi_ros: fault detection and isolation by EKF parameter estimation.

The core (``models``, ``sim``, ``estimation``, ``detection``, ``bagio``, ``evaluation``)
imports no ROS; ``nodes`` holds the thin rclpy adapters.
"""
__version__ = "0.1.0"
