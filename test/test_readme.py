"""The README documents what a user needs: the two commands, and every node parameter."""
import re
from pathlib import Path

import pytest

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

    from ros_helpers import RosSession

    with RosSession(spin=False) as session:
        node = session.add(getattr(importlib.import_module(f"puma_uncertainty.nodes.{module}"), cls)(
            context=session.context))
        names = set(node._parameters) - {"use_sim_time", "start_type_description_service"}
    table = re.search(rf"<!-- parameters:{module} -->\n(.*?)<!-- /parameters:{module} -->", README, re.S)
    assert table, f"README has no parameter table for {module}"
    missing = sorted(n for n in names if f"| `{n}` |" not in table.group(1))
    assert not missing, f"README's {module} table lacks {missing}"


def test_config_files_and_parameter_tables_are_generated_from_the_rows():
    """config/*.yaml and the README's tables hold what the Param rows say (regenerate them with
    ``./dev exec python -m puma_uncertainty.nodes.parameter_files``)."""
    from puma_uncertainty.nodes.parameter_files import generated

    drifted = [str(path.relative_to(ROOT)) for path, text in generated(ROOT).items() if path.read_text() != text]
    assert not drifted, f"{drifted} drifted from the Param rows: run python -m puma_uncertainty.nodes.parameter_files"


def test_a_changed_row_changes_the_generated_files():
    import dataclasses

    from puma_uncertainty.nodes.parameter_files import readme_table, readme_with_tables, yaml_text
    from puma_uncertainty.sim.parameters import parameter_table

    rows = parameter_table()
    changed = [dataclasses.replace(r, default=0.004) if r.name == "sigma_m" else r for r in rows]
    assert "    sigma_m: 0.003\n" in yaml_text("puma_sim", rows)
    assert "    sigma_m: 0.004\n" in yaml_text("puma_sim", changed)
    table = readme_table(changed)
    assert "| `sigma_m` | `0.004` |" in table
    assert readme_with_tables(README, {"puma_sim": table}) != README
    with pytest.raises(ValueError, match="parameters:nowhere"):
        readme_with_tables(README, {"nowhere": table})
