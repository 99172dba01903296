"""ROS clients: the puma_sim transport and the experiment drivers over ROS topics and services."""
