"""What an experiment kind gives the campaign runner: two thin functions and its parameters.

``prepare(cell) -> Prepared``: the cell's plan and its predicted probabilities (once per cell,
on a worker); ``trials(cell, prepared, seeds) -> outcomes``: one mapping event -> bool per trial
seed, each trial drawing its randomness from its own seed only.  ``check(cell)`` raises
ValueError (naming the parameter and value) for a cell that cannot run; it must be cheap, since
every cell is checked before anything runs.
"""
from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["Experiment", "Outcome", "Prepared", "choice", "int_seed"]

Outcome = dict[str, bool]


@dataclass(frozen=True)
class Prepared:
    """A cell's predicted probability per event (``predicted``), notes for the results
    (``info``, JSON-able) and what its trials need (``payload``: a profile, directions...)."""

    predicted: dict[str, float]
    info: dict[str, Any] = field(default_factory=dict)
    payload: Any = None


@dataclass(frozen=True)
class Experiment:
    name: str
    description: str
    defaults: Mapping[str, Any]
    check: Callable[[dict[str, Any]], None]
    prepare: Callable[[dict[str, Any]], Prepared]
    trials: Callable[[dict[str, Any], Prepared, Sequence[np.random.SeedSequence]], list[Outcome]]


def choice(cell: Mapping[str, Any], name: str, allowed: Sequence[str]) -> str:
    """``cell[name]``, which must be one of ``allowed`` (ValueError naming it otherwise)."""
    value = cell[name]
    if value not in allowed:
        raise ValueError(f"{name}={value!r}: expected one of {', '.join(allowed)}")
    return value


def int_seed(seed: np.random.SeedSequence) -> int:
    """A non-negative 31-bit integer from a trial's seed (for APIs that take an int)."""
    return int(seed.generate_state(1)[0] & 0x7FFFFFFF)
