"""Figures 6 and 7 of the paper for the velocity-profile task (matplotlib, Agg, SI units).

* Fig. 6 (:func:`figure_success_map`): the success map (success_map.py: Psi{S} of following the
  plan to s and then moving at the constant speed v), grey scale (dark = low), the planned
  profile drawn over it, the safe speed dashed.
* Fig. 7 (:func:`figure_profile`): the planned velocity against position (top; plotted negative
  along the vertical axis as in the paper when ``downward``) and the measured force against
  time (bottom) of trial records that carry a force trace, or their peak forces at their contact
  times when they do not (core-level trials).
* The sweep of issue 15 (:func:`figure_sweep`): Psi{S} of the optimiser, its upper bound and the
  baselines (step-by-step, best constant speed, best brake profile) in each of the 36 scenarios.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from puma_uncertainty.protocols.velocity_profile import TrialRecord  # noqa: E402
from puma_uncertainty.velocity_profile.model import VelocityProfile  # noqa: E402
from puma_uncertainty.velocity_profile.planner import PlanningProblem, ProfilePlan  # noqa: E402
from puma_uncertainty.velocity_profile.success_map import SuccessMap, success_map  # noqa: E402
from puma_uncertainty.velocity_profile.sweep import SweepRow  # noqa: E402

__all__ = ["figure_planned_trials", "figure_profile", "figure_success_map", "figure_sweep", "make_figures"]


def figure_success_map(problem: PlanningProblem, plan: ProfilePlan, path: Path, smap: SuccessMap | None = None) -> Path:
    smap = success_map(problem, plan) if smap is None else smap
    fig, ax = plt.subplots(figsize=(6.4, 4.2), dpi=120)
    (s0, s1), (v0, v1) = smap.position_range, smap.velocity_range
    im = ax.imshow(smap.values, origin="lower", aspect="auto", extent=(s0, s1, v0, v1), cmap="gray",
                   vmin=0.0, vmax=1.0)
    ax.plot(plan.profile.s, plan.profile.v, color="tab:red", lw=1.5, label=f"planned ({plan.method})")
    if 0 < problem.v_safe < problem.v_max:
        ax.axhline(problem.v_safe, color="tab:orange", ls="--", lw=1, label="largest safe speed")
    ax.axvline(problem.model.distance, color="tab:blue", ls=":", lw=1, label="nominal contact")
    ax.set_xlabel("position along the approach s [m]")
    ax.set_ylabel("velocity v [m/s]")
    ax.set_title(f"Success map, Psi{{S}} = {plan.success:.3f}")
    fig.colorbar(im, ax=ax, label="Psi{S}")
    ax.legend(loc="upper right", fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return Path(path)


def figure_profile(problem: PlanningProblem, plan: ProfilePlan, records: list[TrialRecord], path: Path,
                   downward: bool = True) -> Path:
    sign = -1.0 if downward else 1.0
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(6.4, 6.0), dpi=120)
    top.plot(plan.profile.s, sign * plan.profile.v, color="k")
    top.axvline(problem.model.distance, color="tab:blue", ls=":", lw=1)
    top.set_xlabel("position s [m]")
    top.set_ylabel("velocity [m/s]" + (" (downward < 0)" if downward else ""))
    top.set_title(f"Planned profile: Psi{{S}} = {plan.success:.3f}")
    traced = [r for r in records if r.trace_time.size]
    if traced:
        for r in traced[:20]:
            bottom.plot(r.trace_time, r.trace_force, lw=0.7, color="tab:green" if r.success else "tab:red")
    else:
        hit = [r for r in records if r.contact]
        bottom.scatter([r.contact_time for r in hit], [r.peak_force for r in hit], s=6,
                       c=["tab:green" if r.success else "tab:red" for r in hit])
    bottom.axhline(problem.f_max, color="tab:red", ls="--", lw=1, label="f_max")
    bottom.axvline(problem.tau_max, color="tab:orange", ls="--", lw=1, label="tau_max")
    bottom.set_xlabel("time [s]")
    bottom.set_ylabel("measured force [N]" if traced else "peak force at contact [N]")
    bottom.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return Path(path)


def make_figures(problem: PlanningProblem, plan: ProfilePlan, records: list[TrialRecord], outdir: Path) -> list[Path]:
    """Both figures as outdir/velocity_profile_fig6.png and velocity_profile_fig7.png."""
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    return [figure_success_map(problem, plan, out / "velocity_profile_fig6.png"),
            figure_profile(problem, plan, records, out / "velocity_profile_fig7.png")]


def figure_planned_trials(path: Path, method: str, profile: VelocityProfile, records: list[TrialRecord],
                          success_map_image: tuple[np.ndarray, tuple[float, float, float, float]] | None,
                          predicted: float, f_max: float, tau_max: float) -> Path:
    """The suite's figure of one planner: its success map (``success_map_image``: values and
    extent s0, s1, v0, v1, as the planner node publishes it; None: the profile alone) with the
    commanded cell speeds over it (top), the trials' peak forces at their contact times (bottom)."""
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(6.4, 6.4))
    if success_map_image is not None:
        values, extent = success_map_image
        top.imshow(values, origin="lower", aspect="auto", extent=extent, cmap="gray", vmin=0, vmax=1)
    # cell mean speeds (what is commanded): the node speeds rebuilt from the plan's times alternate
    mid = 0.5 * (profile.s[1:] + profile.s[:-1])
    top.plot(mid, np.diff(profile.s) / np.diff(profile.t), color="tab:red", label=f"planned ({method})")
    top.set_xlabel("position along the approach s [m]")
    top.set_ylabel("velocity [m/s]")
    shown = "success map and profile" if success_map_image is not None else "profile (planned in the core)"
    top.set_title(f"{shown}, predicted Psi{{S}} = {predicted:.3f}")
    top.legend(loc="upper right")
    hits = [r for r in records if r.contact]
    bottom.scatter([r.contact_time for r in hits], [r.peak_force for r in hits],
                   c=["tab:green" if r.success else "tab:red" for r in hits], s=14)
    bottom.axhline(f_max, color="k", ls="--", lw=1, label="f_max")
    bottom.axvline(tau_max, color="k", ls=":", lw=1, label="tau_max")
    bottom.set_xlabel("contact time [s]")
    bottom.set_ylabel("peak force [N]")
    bottom.set_title(f"puma_sim trials: {sum(r.success for r in records)}/{len(records)} successful")
    bottom.legend(loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


SWEEP_SERIES = (("upper_bound", "optimiser's upper bound", "k", "_"), ("optimised", "optimised", "tab:red", "o"),
                ("step_by_step", "step-by-step (paper)", "tab:blue", "x"),
                ("constant", "best constant speed", "tab:green", "s"), ("brake", "best brake profile", "tab:orange", "+"))


def figure_sweep(path: Path, rows: list[SweepRow]) -> Path:
    """Psi{S} per scenario (top) and each baseline's margin below the optimiser (bottom; > 0: the
    optimiser is better), scenarios ordered by sigma_w0, then tau_max, then f_max."""
    rows = sorted(rows, key=lambda r: (r.sigma_w0, r.tau_max, r.f_max))
    x = np.arange(len(rows))
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(9.0, 6.4), sharex=True)
    for key, label, color, marker in SWEEP_SERIES:
        top.plot(x, [getattr(r, key) for r in rows], ls="none", marker=marker, ms=5, color=color, label=label,
                 mfc="none" if marker in "os" else None)
        if key not in ("upper_bound", "optimised"):
            bottom.plot(x, [r.optimised - getattr(r, key) for r in rows], ls="none", marker=marker, ms=5,
                        color=color, label=label, mfc="none" if marker in "os" else None)
    for k in range(1, 3):   # the sigma_w0 groups
        for ax in (top, bottom):
            ax.axvline(k * len(rows) / 3 - 0.5, color="0.7", lw=0.8)
    bottom.axhline(0.0, color="k", lw=0.8)
    bottom.set_yscale("symlog", linthresh=1e-4)
    top.set_ylabel("Psi{S}")
    top.set_title("velocity-profile sweep: d = 0.1 m, the calibrated impact model")
    top.legend(fontsize=7, loc="lower right")
    bottom.set_ylabel("optimised - baseline")
    bottom.set_xticks(x, [f"{r.tau_max:g}s {r.f_max:g}N\n{r.sigma_w0 * 100:g}cm" if r.f_max == rows[0].f_max
                          else f"{r.tau_max:g}s {r.f_max:g}N" for r in rows], rotation=90, fontsize=6)
    bottom.set_xlabel("scenario (tau_max, f_max; sigma_w0 in groups)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)
