"""The simulation engine, ROS-free: the parameter table and its validator, the config → model
factory, the stage servo and references, and the stepping engine the node and re-simulation share."""
