"""Transports of the protocols: the ROS-free stepping both share, and the in-process simulator."""
