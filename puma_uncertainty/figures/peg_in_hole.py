"""Figure 8 of the paper: obstacle, goal edge, planned path A, B, C, ... with uncertainty circles,
and Psi(phi) of every step from both estimators (eq. 13 with the paper's N and the sampling one).
"""
from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Circle, Polygon as MplPolygon  # noqa: E402

from puma_uncertainty.peg_in_hole import optimiser as op  # noqa: E402
from puma_uncertainty.peg_in_hole.geometry import Scene  # noqa: E402
from puma_uncertainty.peg_in_hole.paper_setting import PAPER_N  # noqa: E402
from puma_uncertainty.peg_in_hole.success import PaperEstimator, SamplingEstimator  # noqa: E402
from puma_uncertainty.peg_in_hole.trials import PegModel  # noqa: E402


def draw_scene(ax, scene: Scene, plan: op.Plan | None = None, n_sigma: float = 2.0, color: str = "tab:blue",
               label: str = "planned path") -> None:
    for poly in scene.obstacles:
        ax.add_patch(MplPolygon(poly.vertices, closed=True, facecolor="0.8", edgecolor="k", lw=1.0))
    ax.plot(*scene.goal.T, color="tab:green", lw=4, solid_capstyle="butt", label="goal G")
    if plan is not None:
        draw_plan(ax, plan, n_sigma, color, label)
    xmin, xmax, ymin, ymax = scene.bounds
    ax.set_xlim(xmin, xmax)
    ax.set_ylim(ymin, ymax)
    ax.set_aspect("equal")
    ax.set_xlabel("x")
    ax.set_ylabel("y")


def draw_plan(ax, plan: op.Plan, n_sigma: float = 2.0, color: str = "tab:blue", label: str = "planned path") -> None:
    """The nominal waypoints A, B, C, ... with their ``n_sigma`` uncertainty circles."""
    wp = plan.waypoints
    ax.plot(wp[:, 0], wp[:, 1], "-o", color=color, ms=4, label=label)
    for k, (p, s) in enumerate(zip(wp, plan.sigmas)):
        ax.add_patch(Circle(p, n_sigma * s, fill=False, color=color, lw=0.8, ls="--"))
        ax.annotate(chr(ord("A") + k), p, textcoords="offset points", xytext=(5, 5), color=color)


def psi_curves(scene: Scene, model: PegModel, plan: op.Plan, n_grid: int = 120, paper_n: int = PAPER_N,
               sampling_n: int = 10_000, seed: int = 0) -> list[dict[str, np.ndarray]]:
    """Psi(phi) at every step's waypoint and std: both estimators, with their standard errors."""
    phis = op.grid(n_grid)
    out = []
    for k, phi_k in enumerate(plan.directions):
        q, s = plan.waypoints[k], float(plan.sigmas[k])
        # the criterion the planner used at this step: horizon h > 1 where one move's Psi vanished
        h = plan.decisions[k].horizon if k < len(plan.decisions) else 1
        m = model if h == 1 else replace(model, dt=model.dt * h)
        a, sa = SamplingEstimator(scene, m, q, s, n=sampling_n, seed=seed + k).evaluate(phis)
        b, sb = PaperEstimator(scene, m, q, s, n=paper_n, seed=seed + 100 + k).evaluate(phis)
        out.append({"phi": phis, "sampling": a, "sampling_se": sa, "paper": b, "paper_se": sb, "chosen": phi_k,
                    "horizon": h})
    return out


def probability_limits(curve: dict[str, np.ndarray]) -> tuple[float, float]:
    """y limits of a Psi(phi) panel: [0, a little over the curves], at most 1.  eq. 13's 2-SE bars
    at N = 200 reach far outside [0, 1] (-0.5 .. 1.5 at step AB of the notch) and would squash
    the curves they are compared with; they are clipped, not the estimates."""
    top = max(float(np.max(curve["sampling"] + 2 * curve["sampling_se"])), float(np.max(curve["paper"])))
    return 0.0, min(1.0, 1.15 * top) if top > 0 else 1.0


def figure(scene: Scene, model: PegModel, plan: op.Plan, path: str | Path, paper_n: int = PAPER_N,
           sampling_n: int = 10_000, n_grid: int = 120, seed: int = 0) -> Path:
    """Write the PNG; returns its path."""
    curves = psi_curves(scene, model, plan, n_grid, paper_n, sampling_n, seed)
    n = len(curves)
    fig = plt.figure(figsize=(4.0 + 3.0 * n, 4.2))
    grid = fig.add_gridspec(1, n + 1, width_ratios=[1.4] + [1.0] * n)
    ax = fig.add_subplot(grid[0, 0])
    draw_scene(ax, scene, plan)
    ax.set_title(f"{scene.name}: path and 2-sigma circles")
    ax.legend(loc="upper right", fontsize=7)
    for k, c in enumerate(curves):
        a = fig.add_subplot(grid[0, k + 1])
        deg = np.degrees(c["phi"])
        a.fill_between(deg, c["sampling"] - 2 * c["sampling_se"], c["sampling"] + 2 * c["sampling_se"],
                       color="tab:blue", alpha=0.25, lw=0)
        a.plot(deg, c["sampling"], color="tab:blue", lw=1.2, label=f"sampling, N={sampling_n}")
        a.errorbar(deg[::4], c["paper"][::4], yerr=2 * c["paper_se"][::4], fmt=".", color="tab:red",
                   ms=3, lw=0.6, label=f"eq. 13, N={paper_n}")
        a.axvline(math.degrees(c["chosen"]), color="k", lw=0.8, ls=":")
        hz = "" if c["horizon"] == 1 else f" (horizon {c['horizon']} moves)"
        a.set_title(f"step {chr(ord('A') + k)}{chr(ord('B') + k)}: Psi(phi){hz}", fontsize=9)
        a.set_xlabel("phi [deg]")
        a.set_xlim(-180, 180)
        a.set_ylim(*probability_limits(c))
        if k == 0:
            a.set_ylabel("Psi (eq. 8)")
            a.legend(fontsize=6, loc="upper left")
    return _save(fig, path)


def comparison_figure(tables: dict[str, list], path: str | Path, plans: dict[str, op.Plan] | None = None,
                      scene: Scene | None = None) -> Path:
    """The planners side by side (:func:`peg_in_hole.comparison.compare` rows per geometry, or
    any rows with ``planner``, ``predicted``, ``measured`` and their ``_se``): predicted and
    measured success probability with 2-SE bars; with ``plans`` and ``scene``, a first panel
    draws each plan's nominal path on the scene.  Returns the PNG's path."""
    paths = plans is not None and scene is not None
    panels = len(tables) + int(paths)
    width = [max(4.5, 0.8 * len(rows) + 1.5) for rows in tables.values()]
    fig, axes = plt.subplots(1, panels, figsize=(sum(width) + 4.0 * paths, 3.8), squeeze=False,
                             gridspec_kw={"width_ratios": ([4.0] if paths else []) + width})
    if paths:
        ax = axes[0][0]
        draw_scene(ax, scene)
        for (name, plan), color in zip(plans.items(), ("tab:red", "tab:blue", "tab:purple")):
            draw_plan(ax, plan, color=color, label=name)
        ax.set_title(f"{scene.name}: nominal paths, 2-sigma circles", fontsize=9)
        ax.legend(loc="upper right", fontsize=7)
    for ax, (name, rows) in zip(axes[0][int(paths):], tables.items()):
        x = np.arange(len(rows))
        for shift, key, color in ((-0.12, "predicted", "tab:blue"), (0.12, "measured", "tab:orange")):
            ax.errorbar(x + shift, [getattr(r, key) for r in rows], yerr=[2 * getattr(r, key + "_se") for r in rows],
                        fmt="o", color=color, ms=4, capsize=3, label=key)
        ax.set_xticks(x, [r.planner for r in rows], rotation=20, fontsize=8)
        ax.set_ylim(0.0, 1.0)
        ax.set_ylabel("P(stuck on the goal)")
        ax.set_title(f"{name}: predicted and measured (2-SE bars)", fontsize=9)
        ax.legend(fontsize=7, loc="lower right")
    return _save(fig, path)


def _save(fig, path: str | Path) -> Path:
    """Lay ``fig`` out, write it as a PNG at ``path`` (its folder made), close it; the path."""
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
