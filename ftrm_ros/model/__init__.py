"""The ROS-free physics core of ftrm_ros (numpy/scipy only). See PHYSICS.md and the paper."""
