"""What an experiment kind gives the campaign runner: two thin functions and its parameters.

``prepare(cell) -> Prepared``: the cell's plan and its predicted probabilities (once per cell,
on a worker); ``trials(cell, prepared, seeds) -> outcomes``: one mapping event -> bool per trial
seed, each trial drawing its randomness from its own seed only.  ``check(cell)`` raises
ValueError (naming the parameter and value) for a cell that cannot run; it must be cheap, since
every cell is checked before anything runs.

An experiment with pybullet cells also gives :class:`SimTrials`: how one of its trials runs on a
:class:`~puma_uncertainty.protocols.simulator.Simulator`, so that the same trial runs on the
worker's :class:`~puma_uncertainty.transport.in_process.InProcessSim` and, for the cross-check,
on puma_sim over ROS (:mod:`.ros_check`).
"""
from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from puma_uncertainty.protocols.simulator import trial_seed

__all__ = ["Experiment", "Outcome", "Prepared", "SimTrials", "choice", "flag", "sim_seed"]

Outcome = dict[str, bool]


@dataclass(frozen=True)
class Prepared:
    """A cell's predicted probability per event (``predicted``), notes for the results
    (``info``, JSON-able) and what its trials need (``payload``: a profile, directions...)."""

    predicted: dict[str, float]
    info: dict[str, Any] = field(default_factory=dict)
    payload: Any = None


@dataclass(frozen=True)
class SimTrials:
    """An experiment's trials on a simulator: ``applies(cell)``: the cell's trials run on one;
    ``parameters(cell)``: the puma_sim parameters the cell sets (over puma_sim's parameter file);
    ``run(sim, cell, prepared, seed)``: one trial, its world and noise drawn from ``seed`` only."""

    applies: Callable[[dict[str, Any]], bool]
    parameters: Callable[[dict[str, Any]], dict[str, Any]]
    run: Callable[[Any, dict[str, Any], Prepared, np.random.SeedSequence], Outcome]


@dataclass(frozen=True)
class Experiment:
    name: str
    description: str
    defaults: Mapping[str, Any]
    check: Callable[[dict[str, Any]], None]
    prepare: Callable[[dict[str, Any]], Prepared]
    trials: Callable[[dict[str, Any], Prepared, Sequence[np.random.SeedSequence]], list[Outcome]]
    sim_trials: SimTrials | None = None


def choice(cell: Mapping[str, Any], name: str, allowed: Sequence[str]) -> str:
    """``cell[name]``, which must be one of ``allowed`` (ValueError naming it otherwise)."""
    value = cell[name]
    if value not in allowed:
        raise ValueError(f"{name}={value!r}: expected one of {', '.join(allowed)}")
    return value


def flag(cell: Mapping[str, Any], name: str) -> bool:
    """``cell[name]``, which must be true or false (ValueError naming it otherwise)."""
    value = cell[name]
    if not isinstance(value, bool):
        raise ValueError(f"{name}={value!r}: expected true or false")
    return value


def sim_seed(seed: np.random.SeedSequence) -> int:
    """The simulator's seed of a trial seeded ``SeedSequence(campaign seed, spawn_key=(index,))``
    (:func:`.spec.trial_seeds`): :func:`~puma_uncertainty.protocols.simulator.trial_seed` of the two."""
    return trial_seed(int(seed.entropy), int(seed.spawn_key[-1]))
