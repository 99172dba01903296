"""ROS clients: the experiment drivers over ROS topics and services (puma_sim's transport: ``transport.ros``)."""
