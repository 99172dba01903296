"""A campaign's results: per cell and event the measured rate against the prediction, as JSON,
a markdown table and the calibration figure.

Agreement is the project's one check (:mod:`puma_uncertainty.protocols.agreement`): the exact
two-sided binomial test of the count against the prediction at the 3-sigma level; ``band`` is the
3-sigma range of a binomial rate of the cell's trials around the prediction (the figure's grey
band).  The rows are also tested as one family (:mod:`.family`: Holm's step-down over the same
p-values at 0.05, each row's |error| against 0.03), in the JSON's ``family`` and under the table.
The ROS cross-check (:mod:`.ros_check`), when it ran, is in the JSON and under the table.
"""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from puma_uncertainty.campaigns.family import ERROR_TOLERANCE, FAMILY_ALPHA, family_summary, holm_adjusted
from puma_uncertainty.campaigns.runner import CampaignResult
from puma_uncertainty.protocols.agreement import SIGMA_LEVEL, agrees, binomial_p_value

__all__ = ["band", "rows", "table", "to_json", "write_outputs"]

FILES = {"json": "campaign.json", "table": "table.md", "figure": "calibration.png"}


def band(n: int, p: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
    """The central 1 - SIGMA_LEVEL range of Binomial(n, p) / n (3 standard errors)."""
    p = np.clip(np.asarray(p, dtype=float), 0.0, 1.0)
    return stats.binom.ppf(SIGMA_LEVEL / 2, n, p) / n, stats.binom.isf(SIGMA_LEVEL / 2, n, p) / n


def rows(result: CampaignResult) -> list[dict[str, Any]]:
    """One row per cell and event: the grid's settings, prediction, count, rate, the test, its
    Holm-adjusted p-value over all the rows and whether |error| is within ERROR_TOLERANCE."""
    out = []
    for index, cell in enumerate(result.cells):
        varying = {k: cell.settings[k] for k in result.spec.axes}
        for event, hits in cell.outcomes.items():
            n, k = len(hits), int(np.count_nonzero(hits))
            p = float(np.clip(cell.prepared.predicted[event], 0.0, 1.0))
            rate, se = k / n, math.sqrt(p * (1.0 - p) / n)
            p_value = binomial_p_value(k, n, p)
            lo, hi = band(n, p)
            out.append({"cell": index, **varying, "event": event, "predicted": p, "trials": n,
                        "successes": k, "measured": rate, "standard_error": se,
                        "abs_error": abs(rate - p), "z": (rate - p) / se if se > 0 else 0.0,
                        "binomial_p_value": p_value, "agrees_3_sigma": agrees(p_value), "band": [float(lo), float(hi)],
                        "within_error": abs(rate - p) <= ERROR_TOLERANCE})
    for row, adjusted in zip(out, holm_adjusted([r["binomial_p_value"] for r in out])):
        row["holm_p_value"] = float(adjusted)
        row["holm_rejected"] = bool(adjusted <= FAMILY_ALPHA)
    return out


def to_json(result: CampaignResult, ros_check: dict[str, Any] | None = None) -> dict[str, Any]:
    """Everything needed to redo or check the campaign: spec, rows, per-trial outcomes, how it ran,
    and the ROS cross-check (``ros_check``: :func:`.ros_check.ros_check`'s, when it ran)."""
    cells = [{"settings": c.settings, "predicted": c.prepared.predicted, "info": c.prepared.info,
              "outcomes": {e: "".join("1" if h else "0" for h in hits) for e, hits in c.outcomes.items()}}
             for c in result.cells]
    data = rows(result)
    return {"spec": result.spec.as_dict(), "rows": data, "family": family_summary(data), "cells": cells,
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
    axes = result.spec.axes
    head = axes + ["event", "predicted", "measured", "successes / trials", "|error|", "z", "p", "Holm p", "3 sigma"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in data:
        error = f"{r['abs_error']:.4f}"
        cols = [_cell_text(r[a]) for a in axes] + [
            r["event"], f"{r['predicted']:.4f}", f"{r['measured']:.4f}", f"{r['successes']} / {r['trials']}",
            error if r["within_error"] else f"**{error}**", f"{r['z']:+.2f}", f"{r['binomial_p_value']:.3g}",
            f"{r['holm_p_value']:.3g}" if not r["holm_rejected"] else f"**{r['holm_p_value']:.3g}**",
            "yes" if r["agrees_3_sigma"] else "**no**"]
        lines.append("| " + " | ".join(cols) + " |")
    agree = sum(r["agrees_3_sigma"] for r in data)
    family = family_summary(data)
    lines.append("")
    lines.append(f"{agree}/{len(data)} within 3 standard errors; {family['within_error']}/{len(data)} within "
                 f"{family['error_tolerance']:g} (largest |measured - predicted| {family['largest_abs_error']:.4f}, "
                 f"largest |z| {family['largest_abs_z']:.2f}); {result.spec.total_trials} trials on "
                 f"{result.workers} worker(s) in {result.elapsed:.1f} s.")
    refused = ", ".join(f"cell {data[i]['cell']} {data[i]['event']}" for i in family["rejected"])
    verdict = "passes" if family["passes"] else f"**fails** ({refused} rejected)"
    lines.append(f"Family: Holm-corrected exact binomial test of the {len(data)} rows at {family['alpha']:g}: "
                 f"{verdict}; smallest adjusted p {family['smallest_holm_p_value']:.3g}.")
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
    # matplotlib (1.2-1.5 s of start-up): the campaign CLI's --help and the suite load this module
    from puma_uncertainty.figures.campaign import calibration_figure

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {key: out_dir / name for key, name in FILES.items()}
    paths["json"].write_text(json.dumps(to_json(result, ros_check), indent=1, default=float) + "\n")
    paths["table"].write_text(table(result, ros_check))
    title = f"{result.spec.experiment}: {len(result.cells)} cells x {result.spec.trials} trials"
    calibration_figure(paths["figure"], rows(result), band, title, ERROR_TOLERANCE)
    return paths
