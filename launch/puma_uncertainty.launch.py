"""Start puma_sim, uncertainty_estimator and planner with their config/<node>.yaml (full ROS 2 install).

    ros2 launch puma_uncertainty puma_uncertainty.launch.py [record:=true] [bag:=/path/to/new_bag]
        [storage:=mcap|sqlite3] [namespace:=/ns] [rviz:=true]

Each node applies the loopback-only DDS profile itself before rclpy.init (run_node), unless
PUMA_UNCERTAINTY_DDS=system is set.  With record:=true the recorder records every topic into
``bag`` (default: rosbag2_<UTC time> in the working directory) and finishes it on Ctrl-C.
With rviz:=true robot_state_publisher (the URDF puma_sim loads, for the ``robot`` of
config/puma_sim.yaml) publishes /tf from joint_states and rviz2 opens config/puma_uncertainty.rviz;
where either package is not installed (the PyPI wheels have neither) one line says so and the
rest starts as without it.
"""
import os

import yaml
from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, LogInfo
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

PACKAGE = "puma_uncertainty"
NODES = ("puma_sim", "uncertainty_estimator", "planner")
VIEWERS = ("robot_state_publisher", "rviz2")


def _missing(packages):
    missing = []
    for package in packages:
        try:
            get_package_share_directory(package)
        except PackageNotFoundError:
            missing.append(package)
    return missing


def _urdf(share):
    """The robot_description puma_sim publishes, for the robot its config file names."""
    from puma_uncertainty.robot.arms import resolve_arm
    from puma_uncertainty.ros.robot_description import robot_description

    with open(os.path.join(share, "config", "puma_sim.yaml")) as stream:
        robot = yaml.safe_load(stream)["puma_sim"]["ros__parameters"].get("robot", "puma560")
    return robot_description(resolve_arm(robot))


def _viewers(share, namespace, rviz):
    """robot_state_publisher and rviz2 on rviz:=true, or the one line that says they are not installed."""
    missing = _missing(VIEWERS)
    if missing:
        return [LogInfo(condition=IfCondition(rviz),
                        msg=f"rviz:=true refused: {' and '.join(missing)} not installed here (a full ROS 2 Jazzy "
                            f"install has them); starting without")]
    return [
        Node(package="robot_state_publisher", executable="robot_state_publisher", name="robot_state_publisher",
             namespace=namespace, output="screen", condition=IfCondition(rviz),
             # a URDF string must not be read as YAML
             parameters=[{"robot_description": ParameterValue(_urdf(share), value_type=str)}]),
        Node(package="rviz2", executable="rviz2", name="rviz2", output="screen", condition=IfCondition(rviz),
             arguments=["-d", os.path.join(share, "config", "puma_uncertainty.rviz")]),
    ]


def generate_launch_description() -> LaunchDescription:
    share = get_package_share_directory(PACKAGE)
    namespace = LaunchConfiguration("namespace")
    actions = [
        DeclareLaunchArgument("namespace", default_value="", description="namespace of every node"),
        DeclareLaunchArgument("record", default_value="false", description="also record every topic"),
        DeclareLaunchArgument("bag", default_value="", description="bag directory to create (record:=true)"),
        DeclareLaunchArgument("storage", default_value="mcap", description="mcap or sqlite3"),
        DeclareLaunchArgument("rviz", default_value="false",
                              description="also robot_state_publisher and rviz2 with config/puma_uncertainty.rviz"),
    ]
    for name in NODES:
        params = os.path.join(share, "config", f"{name}.yaml")
        actions.append(Node(package=PACKAGE, executable=name, name=name, namespace=namespace, output="screen",
                            parameters=[params] if os.path.isfile(params) else [], emulate_tty=True))
    actions.append(Node(package=PACKAGE, executable="recorder", name="recorder", namespace=namespace,
                        output="screen", condition=IfCondition(LaunchConfiguration("record")),
                        parameters=[{"output": LaunchConfiguration("bag"),
                                     "storage": LaunchConfiguration("storage")}],
                        # SIGINT first: the recorder finishes its bag on it
                        sigterm_timeout="10", sigkill_timeout="10"))
    actions += _viewers(share, namespace, LaunchConfiguration("rviz"))
    return LaunchDescription(actions)
