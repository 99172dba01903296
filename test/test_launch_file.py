"""launch/puma_uncertainty.launch.py where ``launch`` and ``launch_ros`` are not installed, and with the
real ``ros2 launch`` where they are.

They have no PyPI wheels, so here the installed launch file runs against stand-ins that record
what it asks for: every node it starts must be an executable of lib/puma_uncertainty (what
``ros2 launch`` runs) with its installed config/<node>.yaml, the recorder only on
``record:=true``, and on ``rviz:=true`` robot_state_publisher (with the URDF puma_sim publishes)
and rviz2 (with config/puma_uncertainty.rviz) where they are installed, else one line saying
they are not.  On a full ROS 2 install the last two tests run ``ros2 launch ... rviz:=true`` itself.
"""
from __future__ import annotations

import importlib.util
import os
import shutil
import signal
import subprocess
import sys
import types
from pathlib import Path

import pytest
import yaml
from ros_helpers import process_group, signal_group, wait_until

from puma_uncertainty.paths import share_dir

VIEWERS = ("robot_state_publisher", "rviz2")


class _Recorded:
    """A stand-in class of launch/launch_ros: keeps its arguments."""

    def __init__(self, *args, **kwargs) -> None:
        self.args, self.kwargs = args, kwargs


def _stand_ins() -> dict[str, types.ModuleType]:
    modules = {}
    for name, classes in (("launch", ("LaunchDescription",)), ("launch.actions", ("DeclareLaunchArgument", "LogInfo")),
                          ("launch.conditions", ("IfCondition",)), ("launch.substitutions", ("LaunchConfiguration",)),
                          ("launch_ros", ()), ("launch_ros.actions", ("Node",)),
                          ("launch_ros.parameter_descriptions", ("ParameterValue",))):
        module = types.ModuleType(name)
        for cls in classes:
            setattr(module, cls, type(cls, (_Recorded,), {}))
        modules[name] = module
    return modules


def _describe(monkeypatch, viewers_installed: bool | None = None):
    """The launch description with the stand-ins; ``viewers_installed`` fakes the ament index's answer
    for robot_state_publisher and rviz2 (None: the real one)."""
    for name, module in _stand_ins().items():
        monkeypatch.setitem(sys.modules, name, module)
    if viewers_installed is not None:
        import ament_index_python.packages as index

        real = index.get_package_share_directory

        def lookup(package: str) -> str:
            if package in VIEWERS:
                if viewers_installed:
                    return f"/opt/ros/jazzy/share/{package}"
                raise index.PackageNotFoundError(package)
            return real(package)

        monkeypatch.setattr(index, "get_package_share_directory", lookup)
    path = share_dir() / "launch" / "puma_uncertainty.launch.py"
    spec = importlib.util.spec_from_file_location("puma_uncertainty_launch_stand_in", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.generate_launch_description().args[0]


def _of_type(actions, name: str) -> list:
    return [a for a in actions if type(a).__name__ == name]


def test_the_launch_file_starts_installed_executables_with_their_config(monkeypatch):
    actions = _describe(monkeypatch, viewers_installed=False)
    arguments = {a.args[0] for a in _of_type(actions, "DeclareLaunchArgument")}
    assert arguments == {"namespace", "record", "bag", "storage", "rviz"}
    nodes = {a.kwargs["executable"]: a.kwargs for a in _of_type(actions, "Node")}
    assert set(nodes) == {"puma_sim", "uncertainty_estimator", "planner", "recorder"}
    lib = share_dir().parents[1] / "lib" / "puma_uncertainty"
    for executable, kwargs in nodes.items():
        assert kwargs["package"] == "puma_uncertainty" and kwargs["name"] == executable
        assert os.access(lib / executable, os.X_OK), f"{lib / executable} is not an installed executable"
    for name in ("puma_sim", "uncertainty_estimator", "planner"):
        (params,) = nodes[name]["parameters"]
        assert Path(params).is_file()
        assert Path(params).resolve() == (share_dir() / "config" / f"{name}.yaml").resolve()
        assert "condition" not in nodes[name]
    condition = nodes["recorder"]["condition"]
    assert type(condition).__name__ == "IfCondition" and condition.args[0].args == ("record",)


def test_rviz_where_the_viewers_are_not_installed_is_refused_in_one_line(monkeypatch):
    actions = _describe(monkeypatch, viewers_installed=False)
    assert not {a.kwargs["executable"] for a in _of_type(actions, "Node")} & set(VIEWERS)
    (line,) = _of_type(actions, "LogInfo")
    assert line.kwargs["condition"].args[0].args == ("rviz",)  # said on rviz:=true only
    message = line.kwargs["msg"]
    assert "\n" not in message and "robot_state_publisher and rviz2 not installed" in message


def test_rviz_where_the_viewers_are_installed_starts_them_with_the_urdf_and_the_rviz_config(monkeypatch):
    from puma_uncertainty.robot.arms import resolve_arm
    from puma_uncertainty.ros.robot_description import robot_description

    actions = _describe(monkeypatch, viewers_installed=True)
    assert not _of_type(actions, "LogInfo")
    nodes = {a.kwargs["executable"]: a.kwargs for a in _of_type(actions, "Node")}
    for name in VIEWERS:
        assert nodes[name]["package"] == name and nodes[name]["condition"].args[0].args == ("rviz",)
    (params,) = nodes["robot_state_publisher"]["parameters"]
    urdf = params["robot_description"]
    robot = yaml.safe_load((share_dir() / "config" / "puma_sim.yaml").read_text())["puma_sim"]["ros__parameters"]["robot"]
    assert urdf.args == (robot_description(resolve_arm(robot)),) and urdf.kwargs == {"value_type": str}
    flag, config = nodes["rviz2"]["arguments"]
    assert flag == "-d" and Path(config) == share_dir() / "config" / "puma_uncertainty.rviz" and Path(config).is_file()


def test_the_rviz_config_shows_the_arm_the_transforms_markers_and_tool_poses_in_base_link():
    config = yaml.safe_load((share_dir() / "config" / "puma_uncertainty.rviz").read_text())
    manager = config["Visualization Manager"]
    assert manager["Global Options"]["Fixed Frame"] == "base_link"
    displays = {(d["Class"], d.get("Topic", d.get("Description Topic", {})).get("Value")) for d in manager["Displays"]}
    assert displays == {
        ("rviz_default_plugins/Grid", None), ("rviz_default_plugins/TF", None),
        ("rviz_default_plugins/RobotModel", "/robot_description"),
        ("rviz_default_plugins/MarkerArray", "/fixture_markers"),
        ("rviz_default_plugins/MarkerArray", "/velocity_profile/markers"),
        ("rviz_default_plugins/MarkerArray", "/peg_in_hole/markers"),
        ("rviz_default_plugins/PoseWithCovariance", "/tool_pose"),
        ("rviz_default_plugins/Pose", "/ground_truth/tool_pose")}
    by_class = {d["Class"]: d for d in manager["Displays"]}
    assert by_class["rviz_default_plugins/RobotModel"]["Description Source"] == "Topic"
    # latched topics are read transient-local, as the nodes publish them (ros.qos.LATCHED)
    for display in manager["Displays"]:
        topic = display.get("Topic", display.get("Description Topic"))
        if topic and topic["Value"] in ("/robot_description", "/fixture_markers", "/velocity_profile/markers",
                                        "/peg_in_hole/markers"):
            assert topic["Durability Policy"] == "Transient Local", topic["Value"]
    assert by_class["rviz_default_plugins/PoseWithCovariance"]["Covariance"]["Value"] is True


# -- the real ros2 launch (a full ROS 2 install) ----------------------------------------------------
FULL_INSTALL = shutil.which("ros2") is not None and importlib.util.find_spec("launch_ros") is not None


def _launch_rviz(tmp_path: Path, env: dict[str, str], wanted, timeout: float = 60.0) -> str:
    """Run ``ros2 launch puma_uncertainty puma_uncertainty.launch.py rviz:=true`` until ``wanted(output)``
    (bounded), then SIGINT it; its output."""
    log = tmp_path / "launch.log"
    with log.open("w") as out, process_group(["ros2", "launch", "puma_uncertainty", "puma_uncertainty.launch.py",
                                              "rviz:=true"], env=env, stdout=out, stderr=subprocess.STDOUT) as proc:
        try:
            wait_until(lambda: wanted(log.read_text()) or proc.poll() is not None, timeout, "the launch's output")
        except AssertionError:
            pass   # judged on what it printed
        if proc.poll() is None:
            signal_group(proc, signal.SIGINT)
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                pass   # the block's end kills the group
    return log.read_text()


def _installed(package: str) -> bool:
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

    try:
        get_package_share_directory(package)
    except PackageNotFoundError:
        return False
    return True


@pytest.mark.ros  # starts ROS 2 nodes
@pytest.mark.skipif(not FULL_INSTALL, reason="ros2 launch (a full ROS 2 install) is not installed here")
def test_ros2_launch_with_rviz_starts_robot_state_publisher_and_rviz2_or_says_why_not(tmp_path: Path):
    installed = all(_installed(p) for p in VIEWERS)
    env = {**os.environ, "QT_QPA_PLATFORM": os.environ.get("QT_QPA_PLATFORM", "offscreen")}

    def started(text: str, name: str) -> bool:
        return any(f"[{name}-" in line and "process started" in line for line in text.splitlines())

    if installed:
        output = _launch_rviz(tmp_path, env, lambda text: started(text, "robot_state_publisher")
                              and started(text, "rviz2"))
        assert started(output, "robot_state_publisher") and started(output, "rviz2"), output
        assert not [line for line in output.splitlines()
                    if "[robot_state_publisher-" in line and "process has died" in line], output
    else:
        output = _launch_rviz(tmp_path, env, lambda text: "rviz:=true refused" in text and started(text, "puma_sim"))
        assert [line for line in output.splitlines() if "rviz:=true refused" in line], output
        assert not started(output, "robot_state_publisher") and started(output, "puma_sim"), output
