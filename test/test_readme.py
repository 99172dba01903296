"""The README documents what a user needs: the two commands, and every node parameter."""
import re
from pathlib import Path

import pytest
import rclpy

ROOT = Path(__file__).resolve().parent.parent
README = (ROOT / "README.md").read_text()


def test_first_code_block_holds_the_two_commands_ci_runs():
    block = re.search(r"^```[^\n]*\n(.*?)^```", README, re.S | re.M).group(1)
    lines = [line for line in block.splitlines() if line.strip() and not line.startswith("#")]
    assert lines == ["./dev run", "./dev test"]
    assert "./dev test" in (ROOT / ".ci" / "run").read_text()


@pytest.mark.ros  # starts ROS 2 nodes
@pytest.mark.parametrize("module, cls", [("puma_sim", "PumaSim"),
                                         ("uncertainty_estimator", "UncertaintyEstimatorNode"),
                                         ("planner", "Planner")])
def test_every_parameter_is_in_the_readme(module, cls):
    import importlib

    rclpy.init()
    try:
        node = getattr(importlib.import_module(f"puma_uncertainty.nodes.{module}"), cls)()
        try:
            names = set(node._parameters) - {"use_sim_time", "start_type_description_service"}
        finally:
            if hasattr(node, "close"):
                node.close()
            node.destroy_node()
    finally:
        rclpy.try_shutdown()
    table = re.search(rf"<!-- parameters:{module} -->\n(.*?)<!-- /parameters:{module} -->", README, re.S)
    assert table, f"README has no parameter table for {module}"
    missing = sorted(n for n in names if f"| `{n}` |" not in table.group(1))
    assert not missing, f"README's {module} table lacks {missing}"
