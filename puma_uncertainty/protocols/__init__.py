"""The experiments' trial protocols, ROS-free: written once against the simulator interface."""
