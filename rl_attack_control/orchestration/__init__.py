"""The node suite as processes: parameters, executables, ROS domain locks, supervision."""
