"""The campaign's cross-check through ROS: a sample of its pybullet trials run again on puma_sim.

For each pybullet cell, ``per_cell`` trials spread over its trial indices run through a puma_sim
node (a :class:`~puma_uncertainty.clients.processes.NodeProcess`, started from the same parameters
as the workers' in-process simulators: :func:`.simulators.base_parameters`) driven by
:class:`~puma_uncertainty.transport.ros.PumaSimClient` with the same protocol, cell
parameters, seeds and world draws (:class:`.experiment.SimTrials`); each trial's outcomes are
compared with the campaign's, event by event.  The planner node is not needed: the plans are the
campaign's own.
"""
from __future__ import annotations

import time
from typing import Any

import numpy as np

from puma_uncertainty.campaigns.runner import CampaignResult
from puma_uncertainty.campaigns.simulators import BASE
from puma_uncertainty.campaigns.spec import trial_seeds

__all__ = ["ros_check", "sample_indices"]


def sample_indices(trials: int, k: int) -> list[int]:
    """``k`` trial indices spread evenly over 0 .. trials - 1 (all of them when k >= trials)."""
    if k < 0:
        raise ValueError(f"k={k!r}: must be >= 0")
    if k >= trials:
        return list(range(trials))
    return sorted({int(i) for i in np.linspace(0, trials - 1, k).round()})


def ros_check(result: CampaignResult, per_cell: int, timeout: float = 60.0) -> dict[str, Any]:
    """Run the sample through ROS (module docstring): {"checked", "matched", "per_cell", "trials"
    (cell, trial, in_process, ros, match), "wall [s]" (nodes started and stopped), "trials [s]" and
    "trials per second" (the trials alone)}; nothing is started
    when no cell runs on pybullet or ``per_cell`` is 0."""
    sim_trials = result.spec.adapter.sim_trials
    cells = [(c, cell) for c, cell in enumerate(result.cells)
             if sim_trials is not None and sim_trials.applies(cell.settings)]
    rows: list[dict[str, Any]] = []
    start, busy = time.perf_counter(), 0.0
    if cells and per_cell > 0:
        # rclpy: campaigns are ROS-free; only a cross-check (--ros-check N > 0) talks to a puma_sim node
        from puma_uncertainty.transport.factory import open_simulator
        from puma_uncertainty.clients.session import ros_session

        with ros_session(BASE, planner=None, timeout=timeout) as session:
            sim = open_simulator(node=session.node, timeout=timeout)   # every stream: the factory's default
            try:
                for c, cell in cells:
                    sim.set_parameters(sim_trials.parameters(cell.settings))
                    for i in sample_indices(result.spec.trials, per_cell):
                        seed = trial_seeds(result.spec.seed, i, i + 1)[0]
                        t = time.perf_counter()
                        got = sim_trials.run(sim, cell.settings, cell.prepared, seed)
                        busy += time.perf_counter() - t
                        want = {e: bool(hits[i]) for e, hits in cell.outcomes.items()}
                        rows.append({"cell": c, "trial": i, "in_process": want, "ros": got, "match": got == want})
            finally:
                sim.close()
    wall = time.perf_counter() - start
    return {"checked": len(rows), "matched": sum(r["match"] for r in rows), "per_cell": per_cell, "trials": rows,
            "wall [s]": wall, "trials [s]": busy,
            "trials per second": len(rows) / busy if rows and busy > 0 else float("nan")}
