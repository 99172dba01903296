"""A campaign's results: per cell and event the measured rate against the prediction, as JSON,
a markdown table and the calibration figure.

Agreement is the project's one check (:mod:`puma_uncertainty.protocols.agreement`): the exact
two-sided binomial test of the count against the prediction at the 3-sigma level; ``band`` is the
3-sigma range of a binomial rate of the cell's trials around the prediction (the figure's grey
band).  The ROS cross-check (:mod:`.ros_check`), when it ran, is in the JSON and under the table.
"""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from puma_uncertainty.campaigns.runner import CampaignResult
from puma_uncertainty.protocols.agreement import SIGMA_LEVEL, agrees, binomial_p_value

__all__ = ["band", "rows", "table", "to_json", "write_outputs"]

FILES = {"json": "campaign.json", "table": "table.md", "figure": "calibration.png"}


def band(n: int, p: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
    """The central 1 - SIGMA_LEVEL range of Binomial(n, p) / n (3 standard errors)."""
    p = np.clip(np.asarray(p, dtype=float), 0.0, 1.0)
    return stats.binom.ppf(SIGMA_LEVEL / 2, n, p) / n, stats.binom.isf(SIGMA_LEVEL / 2, n, p) / n


def rows(result: CampaignResult) -> list[dict[str, Any]]:
    """One row per cell and event: the grid's settings, prediction, count, rate and the test."""
    out = []
    for index, cell in enumerate(result.cells):
        varying = {k: cell.settings[k] for k in result.spec.grid}
        for event, hits in cell.outcomes.items():
            n, k = len(hits), int(np.count_nonzero(hits))
            p = float(np.clip(cell.prepared.predicted[event], 0.0, 1.0))
            rate, se = k / n, math.sqrt(p * (1.0 - p) / n)
            p_value = binomial_p_value(k, n, p)
            lo, hi = band(n, p)
            out.append({"cell": index, **varying, "event": event, "predicted": p, "trials": n,
                        "successes": k, "measured": rate, "standard_error": se,
                        "abs_error": abs(rate - p), "z": (rate - p) / se if se > 0 else 0.0,
                        "binomial_p_value": p_value, "agrees_3_sigma": agrees(p_value), "band": [float(lo), float(hi)]})
    return out


def to_json(result: CampaignResult, ros_check: dict[str, Any] | None = None) -> dict[str, Any]:
    """Everything needed to redo or check the campaign: spec, rows, per-trial outcomes, how it ran,
    and the ROS cross-check (``ros_check``: :func:`.ros_check.ros_check`'s, when it ran)."""
    cells = [{"settings": c.settings, "predicted": c.prepared.predicted, "info": c.prepared.info,
              "outcomes": {e: "".join("1" if h else "0" for h in hits) for e, hits in c.outcomes.items()}}
             for c in result.cells]
    return {"spec": result.spec.as_dict(), "rows": rows(result), "cells": cells,
            "run": {"workers": result.workers, "scheduler": result.scheduler, "tasks": result.tasks,
                    "elapsed [s]": result.elapsed, "trials": result.spec.total_trials,
                    "trials per second": result.trials_per_second}, "ros_check": ros_check}


def _cell_text(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def table(result: CampaignResult, ros_check: dict[str, Any] | None = None) -> str:
    """The rows as a markdown table, with a summary line under it (and the ROS cross-check's)."""
    data = rows(result)
    axes = list(result.spec.grid)
    head = axes + ["event", "predicted", "measured", "successes / trials", "|error|", "z", "p", "3 sigma"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in data:
        cols = [_cell_text(r[a]) for a in axes] + [
            r["event"], f"{r['predicted']:.4f}", f"{r['measured']:.4f}", f"{r['successes']} / {r['trials']}",
            f"{r['abs_error']:.4f}", f"{r['z']:+.2f}", f"{r['binomial_p_value']:.3g}",
            "yes" if r["agrees_3_sigma"] else "**no**"]
        lines.append("| " + " | ".join(cols) + " |")
    agree = sum(r["agrees_3_sigma"] for r in data)
    worst = max((r["abs_error"] for r in data), default=math.nan)
    lines.append("")
    lines.append(f"{agree}/{len(data)} within 3 standard errors; largest |measured - predicted| {worst:.4f}; "
                 f"{result.spec.total_trials} trials on {result.workers} worker(s) in {result.elapsed:.1f} s.")
    if ros_check is not None and ros_check["checked"]:
        lines += ["", f"ROS cross-check: {ros_check['matched']}/{ros_check['checked']} trials gave the same outcomes "
                  f"through puma_sim over ROS ({ros_check['per_cell']} per pybullet cell, "
                  f"{ros_check['trials per second']:.2f} trials/s)."]
        for t in ros_check["trials"]:
            if not t["match"]:
                lines.append(f"- cell {t['cell']}, trial {t['trial']}: in process {t['in_process']}, ROS {t['ros']}")
    return "\n".join(lines) + "\n"


def write_outputs(result: CampaignResult, out_dir: Path, ros_check: dict[str, Any] | None = None
                  ) -> dict[str, Path]:
    """campaign.json, table.md and calibration.png in ``out_dir`` (created)."""
    from puma_uncertainty.figures.campaign import calibration_figure

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {key: out_dir / name for key, name in FILES.items()}
    paths["json"].write_text(json.dumps(to_json(result, ros_check), indent=1, default=float) + "\n")
    paths["table"].write_text(table(result, ros_check))
    title = f"{result.spec.experiment}: {len(result.cells)} cells x {result.spec.trials} trials"
    calibration_figure(paths["figure"], rows(result), band, title)
    return paths
