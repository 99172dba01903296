"""The velocity-profile sweep of issue 15 (``velocity_profile.sweep``), cached for the suite's report.

The 36 scenarios take about 100 s, too long for every ``puma-uncertainty run``: the table is
computed once for the impact model of config/planner.yaml and kept in
config/velocity_profile_sweep.json (installed with the config), with the model it was computed
for; the velocity-profile step shows it (:func:`load_table`: None when it is missing or was
computed for another impact model).  After recalibrating the impact model:

    ./dev exec python -m puma_uncertainty.suite.vp_sweep            # rewrite the table (~100 s)
    ./dev exec python -m puma_uncertainty.suite.vp_sweep --check    # exit 1 if it is stale

(from the repository root, or give it: ``... vp_sweep [--check] [ROOT]``).
"""
from __future__ import annotations

import json
import sys
from dataclasses import asdict, fields
from pathlib import Path
from typing import Any

from puma_uncertainty.paths import node_params_file, read_params_file, share_dir
from puma_uncertainty.velocity_profile.impact import ImpactModel
from puma_uncertainty.velocity_profile.sweep import SweepRow, sweep

__all__ = ["TABLE", "configured_impact", "load_table", "main"]

TABLE = "velocity_profile_sweep.json"
IMPACT_KEYS = ("impact_gain", "impact_offset", "impact_noise", "impact_noise_slope")


def configured_impact() -> ImpactModel:
    """The planner's impact model of config/planner.yaml."""
    values = read_params_file(node_params_file("planner"), "planner")
    return ImpactModel(*(float(values["velocity_profile." + k]) for k in IMPACT_KEYS))


def load_table(path: Path | None = None) -> list[SweepRow] | None:
    """The cached rows, or None when the table is missing or was computed for another impact model."""
    if path is None:
        try:
            path = share_dir() / "config" / TABLE
        except FileNotFoundError:
            return None
    if not Path(path).is_file():
        return None
    data = json.loads(Path(path).read_text())
    if data.get("impact") != asdict(configured_impact()):
        return None
    names = [f.name for f in fields(SweepRow)]
    return [SweepRow(**{k: float(row[k]) for k in names}) for row in data["rows"]]


def table_data(rows: list[SweepRow], impact: ImpactModel) -> dict[str, Any]:
    return {"impact": asdict(impact), "command": "python -m puma_uncertainty.suite.vp_sweep",
            "rows": [asdict(r) for r in rows]}


def main(argv: list[str]) -> int:
    roots = [a for a in argv if a != "--check"]
    path = Path(roots[0] if roots else ".") / "config" / TABLE
    if not path.parent.is_dir():
        raise FileNotFoundError(f"{path.parent} not found: give the repository root")
    if "--check" in argv:
        if load_table(path) is None:
            print(f"{path}: missing or computed for another impact model than config/planner.yaml's")
            return 1
        return 0
    impact = configured_impact()
    rows = sweep(impact)
    path.write_text(json.dumps(table_data(rows, impact), indent=1) + "\n")
    worst = max(rows, key=lambda r: r.shortfall)
    print(f"{path}: {len(rows)} scenarios; the largest shortfall of the optimiser {worst.shortfall:.2e} "
          f"(tau_max {worst.tau_max}, f_max {worst.f_max}, sigma_w0 {worst.sigma_w0})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
