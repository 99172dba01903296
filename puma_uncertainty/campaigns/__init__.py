"""Validation campaigns (ROS-free): specs, an experiment registry and a Dask runner."""
