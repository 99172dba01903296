"""The pybullet cells' simulator: puma_sim in the worker's process, and a trial's fresh reset.

Both transports start from the same parameters (:func:`base_parameters`: puma_sim's parameter
file, run as fast as it can), each cell sets its own on top (:class:`.experiment.SimTrials`), and
every trial restarts the noise streams from its own seed.  A reset restarts them only when the
seed changed, and the cells share their trial seeds (trial i of the next cell may follow trial i
of this one on a worker), so :func:`fresh_reset` first moves the seed away when it is the same.
"""
from __future__ import annotations

import functools
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from puma_uncertainty.campaigns.experiment import Outcome, Prepared, SimTrials
from puma_uncertainty.paths import node_params_file, read_params_file
from puma_uncertainty.protocols.simulator import STREAMS, Simulator

__all__ = ["BASE", "base_parameters", "fresh_reset", "run_in_process", "trial_simulator"]

BASE: dict[str, Any] = {"real_time_factor": 0.0}
"""Over puma_sim's parameter file, on both transports."""

_SIMS: dict[str, Any] = {}


def base_parameters() -> dict[str, Any]:
    """puma_sim's parameter file (config/puma_sim.yaml) with :data:`BASE` over it."""
    return dict(_base())


@functools.lru_cache(maxsize=1)
def _base() -> dict[str, Any]:
    return {**read_params_file(node_params_file("puma_sim"), "puma_sim"), **BASE}


def trial_simulator(overrides: Mapping[str, Any] | None = None, streams: Sequence[str] = STREAMS) -> Simulator:
    """puma_sim in this process for trials, the one place one is set up: :func:`base_parameters`
    with ``overrides`` over them, keeping ``streams``."""
    # pybullet prints its build time on stdout when imported: not at the import of a campaign module
    from puma_uncertainty.transport.factory import open_simulator

    return open_simulator({**base_parameters(), **(overrides or {})}, streams=streams)


def fresh_reset(sim: Simulator, seed: int) -> None:
    """Make the next ``reset(seed)`` restart the streams: when ``seed`` is already the simulator's,
    reset once with another (the world of that reset is not used)."""
    if int(sim.get_parameters(["seed"])["seed"]) == int(seed):
        sim.reset((int(seed) + 1) % (2 ** 31 - 1))


def run_in_process(experiment: str, sim_trials: SimTrials, cell: dict[str, Any], prepared: Prepared,
                   seeds: Sequence[np.random.SeedSequence]) -> list[Outcome]:
    """The cell's trials on this process's :func:`trial_simulator` of ``experiment`` (built once per
    process: ~0.5 s; one per experiment, so that one's fixtures never meet another's trials)."""
    if experiment not in _SIMS:
        _SIMS[experiment] = trial_simulator()
    sim = _SIMS[experiment]
    sim.set_parameters(sim_trials.parameters(cell))
    return [sim_trials.run(sim, cell, prepared, s) for s in seeds]
