"""The simulation's command queue: velocity and joint-trajectory commands stamped in physics steps.

Commands carry a start time [s, sim]: they are queued and take effect at the first control step
at or after it (``None`` = now), in stamp order, ties in the order they came.  A velocity command
stays in force until the next command takes effect or ``timeout`` after its own start time, then
the arm holds still.  This module checks the commands and keeps the queue; ``PumaSimulation``
executes them.
"""
from __future__ import annotations

import heapq
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass(order=True)
class Command:
    step: int
    seq: int
    kind: str = field(compare=False)
    """``velocity``: payload (v, w, until step); ``trajectory``: payload (joint indices, positions, times)"""
    payload: Any = field(compare=False)


class CommandQueue:
    """Commands in the order they take effect (a heap on (step, arrival))."""

    def __init__(self) -> None:
        self._heap: list[Command] = []
        self._seq = 0

    def __len__(self) -> int:
        return len(self._heap)

    def push(self, step: int, kind: str, payload: Any) -> None:
        self._seq += 1
        heapq.heappush(self._heap, Command(step, self._seq, kind, payload))

    def due(self, step: int) -> bool:
        """Whether a command takes effect at or before ``step``."""
        return bool(self._heap) and self._heap[0].step <= step

    def pop(self) -> Command:
        return heapq.heappop(self._heap)

    def next_step(self) -> int | None:
        """The step at which the next queued command takes effect (None: none queued)."""
        return self._heap[0].step if self._heap else None

    def drop_from(self, step: int) -> None:
        """Drop the commands that would take effect at ``step`` or later."""
        self._heap = [cmd for cmd in self._heap if cmd.step < step]
        heapq.heapify(self._heap)

    def clear(self) -> None:
        self._heap.clear()


def to_step(t: float | None, now: int, dt: float) -> int:
    """The physics step at which a command stamped ``t`` [s] takes effect (``None``/<= 0: ``now``)."""
    if t is None or t <= 0.0:
        return now
    return max(now, int(math.ceil(t / dt - 1e-6)))


def _vector(values: Sequence[float]) -> tuple[float, float, float] | None:
    """Three finite floats, or None."""
    try:
        x, y, z = values   # the common case: three numbers
        out = (float(x), float(y), float(z))
    except (TypeError, ValueError):
        try:
            out = tuple(float(c) for c in np.asarray(values, dtype=float).reshape(-1))
        except (TypeError, ValueError):
            return None
    return out if len(out) == 3 and all(math.isfinite(x) for x in out) else None  # type: ignore[return-value]


def _limited(v: tuple[float, float, float], limit: float) -> tuple[tuple[float, float, float], bool]:
    norm = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    if norm <= limit:
        return v, False
    k = limit / norm
    return (v[0] * k, v[1] * k, v[2] * k), True


def velocity_command(linear: Sequence[float], angular: Sequence[float], start_time: float | None,
                     timeout: float, max_speed: float, max_angular_speed: float, now: int,
                     dt: float) -> tuple[int, tuple[tuple[float, ...], tuple[float, ...], int], bool]:
    """(start step, payload (v, w, until step), clamped) of a tool velocity command
    (``PumaSimulation.set_tool_velocity``)."""
    v, w = _vector(linear), _vector(angular)
    if v is None or w is None:
        raise ValueError(f"tool velocity must be 3 + 3 finite numbers, got linear={linear!r} angular={angular!r}")
    if start_time is not None and not math.isfinite(start_time):
        raise ValueError(f"start_time={start_time!r}: must be finite")
    if not (math.isfinite(timeout) and timeout > 0.0):
        raise ValueError(f"timeout={timeout!r}: must be positive")
    v, clamped_v = _limited(v, max_speed)
    w, clamped_w = _limited(w, max_angular_speed)
    clamped = clamped_v or clamped_w
    start = to_step(start_time, now, dt)
    # The timeout counts from the command's own stamp (a stale command expires at once).
    stamped = start if start_time is None or start_time <= 0.0 else int(math.ceil(start_time / dt - 1e-6))
    until = stamped + max(1, int(math.ceil(timeout / dt - 1e-6)))
    return start, (v, w, until), clamped


def trajectory_command(joint_names: Sequence[str], lower: np.ndarray, upper: np.ndarray,
                       velocity_limit: np.ndarray, positions: Sequence[Sequence[float]] | Sequence[float],
                       times: Sequence[float] | float,
                       names: Sequence[str] | None) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray], bool]:
    """(payload, too fast) of a joint trajectory (``PumaSimulation.set_joint_targets``)."""
    names = list(joint_names) if names is None else list(names)
    unknown = [n for n in names if n not in joint_names]
    if unknown:
        raise ValueError(f"unknown joint names {unknown!r}; expected some of {list(joint_names)!r}")
    if len(set(names)) != len(names):
        raise ValueError(f"duplicate joint names in {names!r}")
    pts = np.asarray(positions, dtype=float)
    if pts.ndim == 1:
        pts = pts.reshape(1, -1)
    if pts.ndim != 2 or pts.shape[1] != len(names):
        raise ValueError(f"positions have shape {pts.shape}, expected (k, {len(names)}) for joints {names!r}")
    t = np.atleast_1d(np.asarray(times, dtype=float))
    if t.shape != (pts.shape[0],):
        raise ValueError(f"{t.shape[0]} times for {pts.shape[0]} trajectory points")
    if not (np.all(np.isfinite(pts)) and np.all(np.isfinite(t))):
        raise ValueError("trajectory positions and times must be finite")
    if t[0] <= 0.0 or np.any(np.diff(t) <= 0.0):
        raise ValueError(f"trajectory times {t.tolist()!r} must be positive and strictly increasing")
    idx = [list(joint_names).index(n) for n in names]
    bad = np.any((pts < lower[idx]) | (pts > upper[idx]), axis=0)
    if np.any(bad):
        which = [names[i] for i in np.flatnonzero(bad)]
        raise ValueError(f"trajectory positions outside the joint limits for {which!r}")
    # Speed check against the limits (from the previous point; the first from nothing known).
    steps = np.diff(pts, axis=0) / np.diff(t)[:, None] if len(t) > 1 else np.zeros((0, len(idx)))
    return (np.array(idx), pts, t), bool(np.any(np.abs(steps) > velocity_limit[idx]))


def trajectory_plan(q_now: np.ndarray, payload: tuple[np.ndarray, np.ndarray, np.ndarray], now: int,
                    dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(step times, full joint rows) of a trajectory starting from ``q_now`` at step ``now``:
    the joints the trajectory does not name hold their positions."""
    idx, pts, t = payload
    full = np.tile(q_now, (len(t) + 1, 1))
    for row in range(len(t)):
        full[row + 1] = full[row]
        full[row + 1, idx] = pts[row]
    return now + np.concatenate([[0.0], t]) / dt, full
