"""ftrm_ros: a ROS 2 simulator of a flexible translating robot manipulator (FTRM).

The physics lives in :mod:`ftrm_ros.model`, which imports nothing from ROS; the rclpy node,
recorder, replay and report modules sit beside it.
"""

__version__ = "0.1.0"
