"""The protocols' two transports behind one factory (``factory.open_simulator``): puma_sim in this
process (``in_process``) and over ROS (``ros``), and the stepping both share (``stepping``)."""
