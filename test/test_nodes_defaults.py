"""One world by default (issue 23): every node started as a user starts it, without a parameter
file, has its shipped config/<node>.yaml's value for every parameter it declares, and the file
names every one of them (the recorder ships none: its values are its rows' defaults)."""
from __future__ import annotations

import pytest

pytest.importorskip("rclpy")

from ros_helpers import RosSession  # noqa: E402

from puma_uncertainty.paths import node_params_file, read_params_file  # noqa: E402

pytestmark = pytest.mark.ros  # starts ROS 2 nodes

NODES = ["puma_sim", "uncertainty_estimator", "planner", "recorder"]
# Declared by rclpy for every node, not by the project.
ROS_OWN = {"use_sim_time", "start_type_description_service"}


@pytest.fixture(scope="module")
def session():
    with RosSession("nodes_defaults") as ros:
        yield ros


def _rows(node: str) -> dict:
    from rclpy.parameter import Parameter

    from puma_uncertainty.nodes.parameter_files import NODES as WITH_FILES

    if node in WITH_FILES:
        rows = WITH_FILES[node]()
    else:
        from puma_uncertainty.nodes.recorder import PARAMS as rows
    # A typed declaration without a value (the recorder's topics) is unset.
    return {r.name: None if isinstance(r.default, Parameter.Type) else r.default for r in rows}


@pytest.mark.parametrize("node", NODES)
def test_a_node_without_a_parameter_file_has_the_shipped_values(node, session, node_processes, tmp_path):
    # The recorder needs somewhere to write: its output, not compared, is the only value given.
    given = {"output": str(tmp_path / "bag")} if node == "recorder" else {}
    proc = node_processes.start(node, given)
    assert "--params-file" not in proc.command
    session.wait_for_node(node, 90.0, proc, {f"/{node}/list_parameters", f"/{node}/get_parameters"})
    names = set(session.list_parameters(node)) - ROS_OWN
    values = session.get_parameters(node, sorted(names))
    path = node_params_file(node)
    shipped = read_params_file(path, node) if path is not None else _rows(node)
    assert (path is None) == (node == "recorder"), path
    assert names == set(shipped), f"declared but not in {path}: {sorted(names - set(shipped))}; " \
                                  f"in it but not declared: {sorted(set(shipped) - names)}"
    assert names == set(_rows(node))
    differ = {name: (values[name], shipped[name]) for name in sorted(names - set(given))
              if values[name] != shipped[name]}
    assert not differ, f"{node}'s built-in defaults (node, {path}): {differ}"
