"""Campaign specs: what to run, read from YAML and checked whole before anything runs.

A spec names an experiment of :mod:`.registry`, fixed ``settings`` and a ``grid`` of settings
(the cells are the grid's cartesian product, in the order of its axes), ``trials`` per cell, the
campaign ``seed`` and ``chunk`` (trials per task).  ``points``, a list of settings, picks cells that
are no product (a fractional design, say): each point is crossed with the grid, in order, so the
cells are every point with every grid point.  An optional ``small`` mapping overrides any of
these for a variant fast enough for tests (``load_spec(path, small=True)``).

Trial ``i`` of every cell is seeded by ``SeedSequence(seed, spawn_key=(i,))``: the cells share
their worlds (common random numbers, so planners are compared on the same draws), and a trial's
outcome depends neither on the chunking, nor on the workers, nor on the order tasks run in.
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from puma_uncertainty.campaigns.registry import EXPERIMENTS, Experiment

__all__ = ["CampaignSpec", "SpecError", "load_spec", "parse_spec", "trial_seeds"]

KEYS = ("description", "experiment", "seed", "trials", "chunk", "settings", "grid", "points", "small")
DEFAULT_CHUNK = 25


class SpecError(ValueError):
    """A spec refused before anything runs; the message is one line."""


@dataclass(frozen=True)
class CampaignSpec:
    """A checked spec: ``cells`` holds every cell's full settings (defaults filled in)."""

    experiment: str
    seed: int
    trials: int
    chunk: int
    settings: dict[str, Any]
    grid: dict[str, list[Any]]
    cells: tuple[dict[str, Any], ...]
    description: str = ""
    points: tuple[dict[str, Any], ...] = ()

    @property
    def axes(self) -> list[str]:
        """The parameters that vary between cells: the points' (in order of appearance), then the grid's."""
        return list(dict.fromkeys([k for p in self.points for k in p] + list(self.grid)))

    @property
    def adapter(self) -> Experiment:
        return EXPERIMENTS[self.experiment]

    @property
    def total_trials(self) -> int:
        return self.trials * len(self.cells)

    def chunks(self) -> list[tuple[int, int]]:
        """The trial ranges [start, stop) of one cell's tasks."""
        return [(a, min(a + self.chunk, self.trials)) for a in range(0, self.trials, self.chunk)]

    def as_dict(self) -> dict[str, Any]:
        return {"description": self.description, "experiment": self.experiment, "seed": self.seed,
                "trials": self.trials, "chunk": self.chunk, "settings": self.settings, "grid": self.grid,
                "points": [dict(p) for p in self.points]}


def trial_seeds(seed: int, start: int, stop: int) -> list[np.random.SeedSequence]:
    """The seeds of trials start .. stop - 1 (the same in every cell)."""
    return [np.random.SeedSequence(seed, spawn_key=(i,)) for i in range(start, stop)]


def _count(data: dict[str, Any], key: str, default: int | None, least: int) -> int:
    value = data.get(key, default)
    if value is None:
        raise SpecError(f"{key}: missing (an integer >= {least})")
    if isinstance(value, bool) or not isinstance(value, int) or value < least:
        raise SpecError(f"{key}={value!r}: must be an integer >= {least}")
    return value


def _mapping(data: dict[str, Any], key: str) -> dict[str, Any]:
    value = data.get(key) or {}
    if not isinstance(value, dict) or not all(isinstance(k, str) for k in value):
        raise SpecError(f"{key}: must be a mapping of parameter names to values")
    return value


def parse_spec(data: Any, small: bool = False, source: str = "spec") -> CampaignSpec:
    """Check a spec's data (a mapping, as YAML gives it) and expand its grid; SpecError says why not."""
    if not isinstance(data, dict):
        raise SpecError(f"{source}: must be a mapping with keys {', '.join(KEYS)}")
    unknown = sorted(set(data) - set(KEYS))
    if unknown:
        raise SpecError(f"unknown key(s) {', '.join(map(repr, unknown))}: expected {', '.join(KEYS)}")
    if small:
        override = _mapping(data, "small")
        if not override:
            raise SpecError(f"{source}: has no 'small' variant")
        bad = sorted(set(override) - (set(KEYS) - {"small", "experiment"}))
        if bad:
            raise SpecError(f"small: cannot set {', '.join(map(repr, bad))}")
        data = {**data, **override}
    name = data.get("experiment")
    if name not in EXPERIMENTS:
        raise SpecError(f"experiment={name!r}: unknown, expected one of {', '.join(sorted(EXPERIMENTS))}")
    adapter = EXPERIMENTS[name]
    seed = _count(data, "seed", None, 0)
    trials = _count(data, "trials", None, 1)
    chunk = _count(data, "chunk", DEFAULT_CHUNK, 1)
    settings, grid, points = _mapping(data, "settings"), _mapping(data, "grid"), _points(data)
    if not grid and not points:
        raise SpecError("grid: empty (give at least one parameter with a list of values, or points)")
    pointed = {k for p in points for k in p}
    for key in list(settings) + list(grid) + sorted(pointed):
        if key not in adapter.defaults:
            raise SpecError(f"parameter {key!r}: unknown to experiment {name!r} "
                            f"(expected one of {', '.join(sorted(adapter.defaults))})")
    for what, a, b in (("settings and grid", settings, grid), ("settings and points", settings, pointed),
                       ("grid and points", grid, pointed)):
        both = sorted(set(a) & set(b))
        if both:
            raise SpecError(f"parameter(s) {', '.join(map(repr, both))}: in both {what}")
    for key, values in grid.items():
        if not isinstance(values, list) or not values:
            raise SpecError(f"grid: {key!r} must be a non-empty list of values, got {values!r}")
    cells = []
    for point, product in itertools.product(points or ({},), itertools.product(*grid.values())):
        cell = {**adapter.defaults, **settings, **point, **dict(zip(grid, product))}
        try:
            adapter.check(cell)
        except (ValueError, TypeError) as error:
            varying = {k: cell[k] for k in [*point, *grid]}
            raise SpecError(f"cell {varying}: {error}") from None
        cells.append(cell)
    return CampaignSpec(name, seed, trials, chunk, dict(settings), {k: list(v) for k, v in grid.items()},
                        tuple(cells), str(data.get("description", "")).strip(), points)


def _points(data: dict[str, Any]) -> tuple[dict[str, Any], ...]:
    value = data.get("points")
    if value is None:
        return ()
    if not (isinstance(value, list) and value and all(isinstance(p, dict) and p for p in value)
            and all(isinstance(k, str) for p in value for k in p)):
        raise SpecError(f"points: must be a non-empty list of non-empty mappings of parameter names to values, "
                        f"got {value!r}"[:300])
    return tuple(dict(p) for p in value)


def load_spec(path: Path | str, small: bool = False) -> CampaignSpec:
    """Read and check a YAML spec (:func:`parse_spec`); a missing or unreadable file is a SpecError too."""
    path = Path(path)
    if not path.is_file():
        raise SpecError(f"spec {str(path)!r}: no such file")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as error:
        raise SpecError(f"spec {str(path)!r}: not YAML ({' '.join(str(error).split())})") from None
    return parse_spec(data, small=small, source=str(path))
