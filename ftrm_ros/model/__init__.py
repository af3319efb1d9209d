"""The ROS-free physics core of ftrm_ros (numpy/scipy only). See docs/model.md and the paper."""
