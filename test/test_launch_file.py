"""launch/puma_uncertainty.launch.py where ``launch`` and ``launch_ros`` are not installed.

They have no PyPI wheels, so here the installed launch file runs against stand-ins that record
what it asks for: every node it starts must be an executable of lib/puma_uncertainty (what
``ros2 launch`` runs) with its installed config/<node>.yaml, and the recorder only on
``record:=true``.  On a full ROS 2 install test_suite_end_to_end.py also runs it with the real
packages.
"""
from __future__ import annotations

import importlib.util
import os
import sys
import types
from pathlib import Path

import pytest

from puma_uncertainty.paths import share_dir


class _Recorded:
    """A stand-in class of launch/launch_ros: keeps its arguments."""

    def __init__(self, *args, **kwargs) -> None:
        self.args, self.kwargs = args, kwargs


def _stand_ins() -> dict[str, types.ModuleType]:
    modules = {}
    for name, classes in (("launch", ("LaunchDescription",)), ("launch.actions", ("DeclareLaunchArgument",)),
                          ("launch.conditions", ("IfCondition",)), ("launch.substitutions", ("LaunchConfiguration",)),
                          ("launch_ros", ()), ("launch_ros.actions", ("Node",))):
        module = types.ModuleType(name)
        for cls in classes:
            setattr(module, cls, type(cls, (_Recorded,), {}))
        modules[name] = module
    return modules


@pytest.fixture
def description(monkeypatch):
    for name, module in _stand_ins().items():
        monkeypatch.setitem(sys.modules, name, module)
    path = share_dir() / "launch" / "puma_uncertainty.launch.py"
    spec = importlib.util.spec_from_file_location("puma_uncertainty_launch_stand_in", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.generate_launch_description()


def test_the_launch_file_starts_installed_executables_with_their_config(description):
    actions = description.args[0]
    arguments = {a.args[0] for a in actions if type(a).__name__ == "DeclareLaunchArgument"}
    assert arguments == {"namespace", "record", "bag", "storage"}
    nodes = {a.kwargs["executable"]: a.kwargs for a in actions if type(a).__name__ == "Node"}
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
