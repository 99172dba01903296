"""The main job's in-process trials: the plans a step ran through ROS, run again by the thousand as
a campaign (:mod:`puma_uncertainty.campaigns`) on the run's Dask workers.

The campaign's pybullet cells run the ROS path's own trial protocols on puma_sim in each worker's
process, trial ``i`` seeded ``trial_seed(seed, i)`` as the step seeds its trials through ROS, so
the first trials of both are the same trials (:func:`matched` counts the equal outcomes).  The
workers' simulators start from puma_sim's parameter file (:func:`.campaigns.simulators.base_parameters`)
and the cell's settings; :func:`world_differences` says where the run's puma_sim node was started
otherwise, in which case the in-process trials would not be its world and the step leaves them out.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from puma_uncertainty.campaigns.experiment import Prepared
from puma_uncertainty.campaigns.report import rows as campaign_rows
from puma_uncertainty.campaigns.runner import CampaignResult, run_campaign
from puma_uncertainty.campaigns.simulators import base_parameters
from puma_uncertainty.campaigns.spec import CampaignSpec, parse_spec
from puma_uncertainty.suite.step_api import Context

__all__ = ["CHUNK", "in_process_spec", "matched", "plans_campaign", "result_rows", "run_plans",
           "world_differences"]

CHUNK = 25   # trials per task: ~5 s of a worker, so a lost worker costs little
_PER_RUN = ("seed", "real_time_factor", "start_paused")
"""puma_sim parameters that differ between the node and the workers by design: each trial
resets with its own seed, and the workers run as fast as they can"""
_UNREAD = ("joint_state_rate", "clock_rate")
"""rates of streams no trial reads: they may differ while their ticks fall on the readings' (the
publish_rate a whole multiple of each on both sides: no reading, no noise draw in between)"""


def _on_reading_ticks(values: Mapping[str, Any], name: str) -> bool:
    ratio = float(values["publish_rate"]) / float(values[name])
    return ratio >= 1.0 and abs(ratio - round(ratio)) < 1e-9


def plans_campaign(experiment: str, seed: int, trials: int, settings: Mapping[str, Any], axis: str,
                   labels: Sequence[str]) -> CampaignSpec:
    """The spec of ``trials`` trials per plan: one cell per label of ``axis`` (ValueError from the
    experiment's check when a setting is bad)."""
    return parse_spec({"experiment": experiment, "seed": int(seed), "trials": int(trials),
                       "chunk": min(CHUNK, int(trials)), "settings": dict(settings), "grid": {axis: list(labels)}},
                      source=f"the main job's {experiment} trials")


def world_differences(node: Mapping[str, Any], spec: CampaignSpec, trial_sets_cell: bool = False
                      ) -> dict[str, tuple[Any, Any]]:
    """puma_sim parameters the run's node was started with that the workers' simulators of
    ``spec``'s cells do not have: {name: (node's, workers')}; empty when they share the world.
    ``trial_sets_cell``: the step's trials through ROS set the cell's parameters themselves (as
    the peg-in-hole client sets its fixture and noise), so only the others must agree."""
    sim_trials = spec.adapter.sim_trials
    out: dict[str, tuple[Any, Any]] = {}
    for cell in spec.cells:
        own = sim_trials.parameters(cell)
        workers = {**base_parameters(), **own}
        for name, value in node.items():
            if (name in _PER_RUN or name.startswith("guard_") or name not in workers
                    or (trial_sets_cell and name in own)):
                continue
            if name in _UNREAD and _on_reading_ticks({**workers, **node}, name) and _on_reading_ticks(workers, name):
                continue
            theirs = workers[name]
            if not np.array_equal(np.asarray(value, dtype=object), np.asarray(theirs, dtype=object)):
                out[name] = (value, theirs)
    return out


def in_process_spec(context: Context, option: str, experiment: str, settings: Mapping[str, Any], axis: str,
                    labels: Sequence[str], node: Mapping[str, Any], trial_sets_cell: bool = False
                    ) -> tuple[CampaignSpec | None, str | None]:
    """The step's campaign of ``context.options[option]`` trials per plan (:func:`plans_campaign`),
    or None and why not: none asked for, a setting the experiment refuses, or the run's puma_sim
    node (parameters ``node``) in another world (:func:`world_differences`)."""
    n = int(context.options.get(option, 0))
    if n <= 0:
        return None, f"not asked for ({option} = 0)"
    try:
        spec = plans_campaign(experiment, context.seed, n, settings, axis, labels)
    except ValueError as error:
        return None, f"not runnable in process: {error}"
    differences = world_differences(node, spec, trial_sets_cell)
    if differences:
        reason = f"puma_sim was started in another world than the workers' simulators: {differences}"
        context.log(f"no in-process trials: {reason}")
        return None, reason
    return spec, None


def run_plans(context: Context, spec: CampaignSpec, plans: Sequence[Prepared], priority: int = 0) -> CampaignResult:
    """Run ``spec``'s trials of the given plans (one per cell) on the run's Dask client, advancing
    the step's progress bar chunk by chunk; ``priority`` over the other steps' campaigns (higher
    first: a step waiting for its trials before one that runs in the background)."""
    done = [0]

    def advance(total_done: int, _total: int) -> None:
        context.progress.advance(total_done - done[0])
        done[0] = total_done

    return run_campaign(spec, context.campaigns(), progress=False, plans=plans, on_chunk=advance, priority=priority)


def result_rows(result: CampaignResult, names: Sequence[str]) -> list[dict[str, Any]]:
    """The campaign's rows (:func:`.campaigns.report.rows`) named for the step's table, one per cell."""
    keys = ("predicted", "trials", "successes", "measured", "standard_error", "z", "binomial_p_value",
            "agrees_3_sigma")
    return [{"name": name, **{k: row[k] for k in keys}, "band_3_sigma": row["band"]}
            for row, name in zip(campaign_rows(result), names)]


def matched(result: CampaignResult, cell: int, successes: Sequence[bool]) -> int:
    """How many of ``successes`` (trials 0, 1, ... through ROS, seeded as the campaign's) equal the
    campaign's outcome of the same trial in ``cell``."""
    hits = result.cells[cell].outcomes["success"]
    return int(sum(bool(a) == bool(b) for a, b in zip(successes, hits)))
