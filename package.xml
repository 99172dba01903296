<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>puma_uncertainty</name>
  <version>0.1.0</version>
  <description>
    Continuous (SDE) uncertainty models for robot motion after Timcenko and Allen (1992):
    a simulated PUMA-560 with injected sensor, control and environment noise, an estimator of
    sigma_c and sigma_m with statistical tests, and planners that maximise a task's success
    probability (velocity profiles under time and impact-force limits, peg-in-hole directions).
  </description>
  <maintainer email="puma_uncertainty@example.org">puma_uncertainty developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>rmw_fastrtps_cpp</exec_depend>
  <!-- Optional (bag reading falls back to importing the message module). -->
  <exec_depend>rosidl_runtime_py</exec_depend>
  <!-- The arms ur5, ur10, panda: URDFs and meshes (the cmeel wheel on PyPI, this ROS package on a full install). -->
  <exec_depend>example-robot-data</exec_depend>
  <!-- launch/puma_uncertainty.launch.py -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <!-- rviz:=true of the launch file (optional: the launch file says when they are missing) -->
  <exec_depend>robot_state_publisher</exec_depend>
  <exec_depend>rviz2</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-shapely</exec_depend>
  <exec_depend>python3-dask</exec_depend>
  <exec_depend>python3-distributed</exec_depend>
  <!-- Not in rosdep's base keys: installed from PyPI (see requirements.txt). -->
  <exec_depend>python3-pybullet-pip</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <exec_depend>python3-markdown-it-py-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>rosidl_parser</test_depend>
  <test_depend>python3-pytest-timeout</test_depend>
  <test_depend>python3-pytest-xdist</test_depend>
  <test_depend>python3-psutil</test_depend>
  <!-- From PyPI (requirements-dev.txt): an independent reader of the recorder's MCAP bags. -->
  <test_depend>python3-mcap-pip</test_depend>
  <test_depend>python3-mcap-ros2-support-pip</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
