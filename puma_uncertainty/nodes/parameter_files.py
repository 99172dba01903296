"""config/<node>.yaml and the README's parameter tables, written from the nodes' ``Param`` rows.

The rows are the one source of every parameter's name, default, range and description, and a
node's defaults are its world's (the config file restates them; where a value comes from is a
comment above it, :data:`COMMENTS`); this writes them out for users::

    ./dev exec python -m puma_uncertainty.nodes.parameter_files          # rewrite the files
    ./dev exec python -m puma_uncertainty.nodes.parameter_files --check  # exit 1 if they drifted

in the repository root (or the directory given): ``config/puma_sim.yaml``,
``config/uncertainty_estimator.yaml``, ``config/planner.yaml`` and the README's
``<!-- parameters:NODE -->`` blocks (the recorder's too: its starter gives its parameters, so it
has no config file).  test/test_readme.py fails when they drift.
"""
from __future__ import annotations

import argparse
import enum
import json
import re
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from puma_uncertainty.nodes import recorder, uncertainty_estimator
from puma_uncertainty.params import Param
from puma_uncertainty.ros import peg_in_hole_server, velocity_profile_server
from puma_uncertainty.sim.parameters import parameter_table


def _planner_rows() -> list[Param]:
    return [*velocity_profile_server.PARAMS, *peg_in_hole_server.PARAMS]  # the node's declaration order


def _estimator_rows() -> list[Param]:
    return list(uncertainty_estimator.PARAMS)


def _puma_sim_rows() -> list[Param]:
    return parameter_table()


def _recorder_rows() -> list[Param]:
    return list(recorder.PARAMS)


NODES: dict[str, Callable[[], list[Param]]] = {
    "puma_sim": _puma_sim_rows,
    "uncertainty_estimator": _estimator_rows,
    "planner": _planner_rows,
}
"""Each node's rows, in the order it declares them."""
TABLE_ONLY: dict[str, Callable[[], list[Param]]] = {"recorder": _recorder_rows}
"""Nodes whose starter gives their parameters (the suite, the launch file): a README table, no config file."""

NOTES = {
    "puma_sim": "The values are the PUMA-560's (robot: puma560); for another robot leave home, sensed_point "
                "and the fixtures out: their defaults follow the arm.",
}

COMMENTS: dict[str, dict[str, str]] = {
    "planner": {"velocity_profile.impact_gain": """\
Impact model F_peak = gain v + offset + (noise + noise_slope v) N(0, 1) [N], v [m/s]: calibrated
on puma_sim in process (transport.in_process: the node's trial outcomes, one seed per trial):
280 impacts (40 at each of 0.02, 0.035, 0.05, 0.065, 0.08, 0.1, 0.12 m/s; config/puma_sim.yaml,
compliant, table height scattered by 1 mm, sigma_m 0; its wrist sensor sampled at the control
ticks) of the velocity-profile trial (contact threshold 2 N, hold 5 N, puma_sim's guard reacting
20 ms of sim time after the tripping sample), Gaussian maximum likelihood
(velocity_profile.impact.calibrate).  Scatter ratio (rms of the standardized residuals): 1.000 on
the fit, 1.070 on 120 held-out impacts (40 at each of 0.0275, 0.0575, 0.09 m/s).  Reproduce (about
1 min; --ros: through the node, the same impacts):
  ./dev exec python -m puma_uncertainty.suite.calibrate_impact 40 40
Held-out speeds: test/test_velocity_profile_calibration.py.  The coefficients are the node's defaults
(ros/velocity_profile_server.py); after a change, write this file again and refresh the cached sweep:
  ./dev exec python -m puma_uncertainty.nodes.parameter_files
  ./dev exec python -m puma_uncertainty.suite.vp_sweep"""},
}
"""Comments above parameters of a config file: where their values come from (the planner's impact
model: its calibration on puma_sim)."""


def _yaml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_yaml_value(v) for v in value) + "]"
    return repr(value)


def description(row: Param) -> str:
    """The row's description as its ROS descriptor gives it (the choices appended)."""
    return row.description + (f" (one of: {', '.join(row.choices)})" if row.choices else "")


def yaml_text(node: str, rows: Sequence[Param]) -> str:
    """The parameter file of ``node``: every row's default, its description and range above it."""
    lines = [f"# GENERATED from the Param rows by `python -m puma_uncertainty.nodes.parameter_files`: edit the rows.",
             f"# Parameters of the {node} node (ros2 run puma_uncertainty {node} --ros-args --params-file "
             f"config/{node}.yaml).",
             f"# Units SI; the sigma convention of docs/ARCHITECTURE.md. Descriptions and ranges: ros2 param "
             f"describe /{node} <name>."]
    if node in NOTES:
        lines.append(f"# {NOTES[node]}")
    lines += [f"{node}:", "  ros__parameters:"]
    comments = COMMENTS.get(node, {})
    unknown = sorted(set(comments) - {row.name for row in rows})
    if unknown:
        raise ValueError(f"{node}: comments for parameters it does not have: {unknown}")
    for row in rows:
        bounds = f" [{row.low!r} .. {row.high!r}]" if row.low is not None and row.high is not None else ""
        lines += [f"    # {line}".rstrip() for line in comments.get(row.name, "").splitlines()]
        lines.append(f"    # {description(row)}{bounds}")
        lines.append(f"    {row.name}: {_yaml_value(row.default)}")
    return "\n".join(lines) + "\n"


def _short(value: Any) -> str:
    if isinstance(value, enum.Enum):  # a type, declared without a value (rclpy's Parameter.Type)
        return "(unset)"
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, (list, tuple)):
        items = [_short(v) for v in value]
        return "[" + ", ".join(items[:4] + (["…"] if len(items) > 4 else [])) + "]"
    return str(value)


def readme_table(rows: Sequence[Param]) -> str:
    """The README's table of ``rows``, sorted by name."""
    out = ["| parameter | default | description |", "|---|---|---|"]
    for row in sorted(rows, key=lambda r: r.name):
        text = description(row)
        if row.low is not None and row.high is not None and not isinstance(row.default, bool):
            text += f" Range {_short(row.low)} … {_short(row.high)}."
        out.append(f"| `{row.name}` | `{_short(row.default)}` | {text} |")
    return "\n".join(out) + "\n"


def readme_with_tables(readme: str, tables: dict[str, str]) -> str:
    """``readme`` with each ``<!-- parameters:NODE -->`` block replaced by ``tables[NODE]``."""
    for node, table in tables.items():
        pattern = re.compile(rf"(<!-- parameters:{node} -->\n).*?(<!-- /parameters:{node} -->)", re.S)
        if not pattern.search(readme):
            raise ValueError(f"README has no <!-- parameters:{node} --> ... <!-- /parameters:{node} --> block")
        readme = pattern.sub(lambda m: m.group(1) + table + m.group(2), readme, count=1)
    return readme


def generated(root: Path) -> dict[Path, str]:
    """Every generated file under ``root`` and the text it must hold."""
    rows = {node: make() for node, make in NODES.items()}
    out = {root / "config" / f"{node}.yaml": yaml_text(node, r) for node, r in rows.items()}
    rows.update({node: make() for node, make in TABLE_ONLY.items()})
    readme = root / "README.md"
    if not readme.is_file():
        raise FileNotFoundError(f"{readme} not found: give the repository root")
    out[readme] = readme_with_tables(readme.read_text(), {node: readme_table(r) for node, r in rows.items()})
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m puma_uncertainty.nodes.parameter_files", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("root", nargs="?", default=".", type=Path, help="the repository root (default: .)")
    parser.add_argument("--check", action="store_true", help="only compare; exit 1 when a file drifted")
    args = parser.parse_args(argv)
    try:
        files = generated(args.root)
    except (FileNotFoundError, ValueError) as error:
        print(f"parameter_files: {error}", file=sys.stderr)
        return 2
    drifted = []
    for path, text in files.items():
        if path.is_file() and path.read_text() == text:
            continue
        drifted.append(path)
        if not args.check:
            path.write_text(text)
    verb = "drifted from the Param rows" if args.check else "rewritten from the Param rows"
    for path in drifted:
        print(f"{path}: {verb}")
    return 1 if args.check and drifted else 0


if __name__ == "__main__":
    sys.exit(main())
