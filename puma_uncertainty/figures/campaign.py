"""A campaign's calibration figure: measured against predicted success, one point per cell and event
with its 3-standard-error bar (the binomial standard error at the prediction, the z of the table),
over the 3-sigma band of a binomial count around the prediction and the +-0.03 error tolerance (Agg)."""
from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def calibration_figure(path: Path, rows: Sequence[dict[str, Any]], band: Any, title: str,
                       tolerance: float | None = None) -> Path:
    """Draw ``rows`` (``predicted``, ``measured``, ``trials``, ``standard_error``, ``band``, ``event``,
    ``agrees_3_sigma``) to ``path``.

    ``band(n, p) -> (lo, hi)``: the band of a measured rate of ``n`` trials under prediction ``p``;
    ``tolerance``: the largest |measured - predicted| allowed, drawn about the diagonal (None: not drawn).
    """
    fig, ax = plt.subplots(figsize=(5.6, 5.6))
    try:
        # zoomed on the points (the coverage campaigns all lie near 0.95)
        values = [v for r in rows for v in (r["predicted"], r["measured"], *r["band"])]
        lo, hi = max(0.0, min(values) - 0.05), min(1.0, max(values) + 0.05)
        grid = np.linspace(lo, hi, 201)
        for i, n in enumerate(sorted({int(r["trials"]) for r in rows})):
            low, high = band(n, grid)
            ax.fill_between(grid, low, high, color="0.85", lw=0, label="3-sigma binomial band" if i == 0 else None)
        ax.plot([lo, hi], [lo, hi], color="0.4", lw=0.8, ls="--", label="measured = predicted")
        if tolerance is not None:
            for sign in (-1.0, 1.0):
                ax.plot([lo, hi], [lo + sign * tolerance, hi + sign * tolerance], color="0.4", lw=0.6, ls=":",
                        label=f"|error| = {tolerance:g}" if sign > 0 else None)
        for k, event in enumerate(sorted({r["event"] for r in rows})):
            mine = [r for r in rows if r["event"] == event]
            x = np.array([r["predicted"] for r in mine])
            y = np.array([r["measured"] for r in mine])
            ok = np.array([bool(r["agrees_3_sigma"]) for r in mine])
            se = np.array([float(r["standard_error"]) for r in mine])
            points = ax.scatter(x, y, s=22, label=f"{event} ({int(ok.sum())}/{ok.size} within 3 sigma)", zorder=3)
            ax.errorbar(x, y, yerr=3.0 * se, fmt="none", ecolor=points.get_facecolor()[0], elinewidth=0.8,
                        capsize=2, zorder=2, label="+-3 standard errors" if k == 0 else None)
            if not ok.all():
                ax.scatter(x[~ok], y[~ok], s=70, facecolors="none", edgecolors="tab:red", zorder=4)
            points.set_edgecolor("k")
        ax.set_xlim(lo, hi)
        ax.set_ylim(lo, hi)
        ax.set_aspect("equal")
        ax.set_xlabel("predicted success probability")
        ax.set_ylabel("measured success rate")
        ax.set_title(title, fontsize=10)
        ax.legend(loc="upper left", fontsize=8)
        fig.tight_layout()
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=120)
    finally:
        plt.close(fig)
    return path
