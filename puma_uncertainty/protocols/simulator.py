"""The simulator the protocols drive, whatever carries it (ROS-free).

A protocol (control lines, a velocity-profile trial, a peg-in-hole trial) is written once against
:class:`Simulator`; ``transport.ros.PumaSimClient`` carries it over puma_sim's topics and
services, ``transport.in_process.InProcessSim`` onto a ``PumaSimulation`` in this process, doing
between ticks what the node does (``transport.stepping``), so that the same protocol, seed and
world draw give the same outcome through either.

Timing contract (docs/ARCHITECTURE.md): a command stamped in the simulation's future takes effect
at that time (rounded up to the next control step); stamp 0 means now and drops the queue.
Stamps and sample times are carried as ROS stamps are (whole nanoseconds, :func:`stamp_seconds`).
"""
from __future__ import annotations

import math
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, fields
from typing import Any, Protocol

__all__ = ["STREAMS", "Sample", "SimStatus", "Simulator", "stamp_seconds", "trial_seed"]

STREAMS = ("wrist_wrench", "tool_pose", "ground_truth/tool_pose", "clock")
"""What a simulator streams: the measured wrench (force x, y, z [N], torque x, y, z [N m], sensor
frame), the measured and the true tool pose (x, y, z [m], quaternion x, y, z, w; base frame), the
clock (no values)."""


def stamp_seconds(seconds: float) -> float:
    """``seconds`` as a ROS stamp carries it: whole nanoseconds (``ros.conversions.to_time``), back in s."""
    sec = int(math.floor(seconds))
    nanosec = int(round((seconds - sec) * 1e9))
    return sec + nanosec * 1e-9


def trial_seed(campaign_seed: int, index: int) -> int:
    """A simulator seed for trial ``index`` of a campaign: independent of the order trials run in."""
    return int((1_000_003 * int(campaign_seed) + 7919 * int(index) + 1) % (2 ** 31 - 1))


@dataclass(frozen=True)
class Sample:
    """One message of a stream: its stamp [s, sim time] and values (see :data:`STREAMS`)."""

    stamp: float
    values: tuple[float, ...]


@dataclass(frozen=True)
class SimStatus:
    """puma_sim's state as data (its latched ``~/status``): ``sim_time`` [s], ``paused``, ``queued``
    (future-stamped commands held), ``resets`` (count) and ``reset_time`` [s] of the last one,
    ``requests`` (reset / pause requests served), the guard's trip (time [s], force.z [N]; NaN
    when it has not tripped; a NaN float, e.g. ``reset_time`` before the first reset, is left out of
    the key values: a status carries finite numbers only)."""

    sim_time: float
    paused: bool
    queued: int
    resets: int
    reset_time: float
    requests: int
    guard_tripped: bool = False
    guard_trip_time: float = math.nan
    guard_trip_force: float = math.nan

    def key_values(self) -> list[tuple[str, str]]:
        """(key, value) texts: floats in full precision (``repr``), booleans ``true``/``false``."""
        def text(value: Any) -> str:
            return ("true" if value else "false") if isinstance(value, bool) else repr(value)
        return [(f.name, text(value)) for f in fields(self)
                if not (isinstance(value := getattr(self, f.name), float) and math.isnan(value))]

    @classmethod
    def from_key_values(cls, values: Mapping[str, str]) -> SimStatus:
        """The status from its key values; ValueError naming a missing or malformed key."""
        kwargs: dict[str, Any] = {}
        for f in fields(cls):
            if f.name not in values and f.type == "float":
                kwargs[f.name] = math.nan   # left out of the key values: not a number yet
                continue
            if f.name not in values:
                raise ValueError(f"puma_sim status: no key {f.name!r} (got {sorted(values)})")
            raw = values[f.name]
            try:
                if f.type == "bool":
                    if raw not in ("true", "false"):
                        raise ValueError(raw)
                    kwargs[f.name] = raw == "true"
                else:
                    kwargs[f.name] = int(raw) if f.type == "int" else float(raw)
            except ValueError:
                raise ValueError(f"puma_sim status: {f.name}={raw!r} is not a {f.type}") from None
        return cls(**kwargs)


class Simulator(Protocol):
    """What a protocol needs of a simulator (SI units, base frame, simulation time)."""

    def reset(self, seed: int | None = None) -> float:
        """Pause, set ``seed`` (None: keep it; a changed seed restarts the noise streams), reset:
        home, the world drawn anew from its uncertainty, the queue cleared, the guard re-armed.
        Returns the sim time of the reset; samples stamped up to it are dropped."""

    def set_parameters(self, values: Mapping[str, Any]) -> None:
        """Set puma_sim parameters by name (ValueError / RuntimeError when refused)."""

    def get_parameters(self, names: Sequence[str]) -> dict[str, Any]:
        """puma_sim parameters by name."""

    def set_paused(self, paused: bool) -> SimStatus:
        """Pause or resume; the status right after."""

    def status(self) -> SimStatus:
        """The latest status."""

    def send_twist(self, linear: Sequence[float], stamp: float, angular: Sequence[float] = (0.0, 0.0, 0.0)) -> None:
        """A tool velocity [m/s, rad/s] from ``stamp`` [s] (0: now, dropping the queue)."""

    def send_joint_move(self, joint_names: Sequence[str], points: Sequence[tuple[Sequence[float], float]],
                        stamp: float) -> None:
        """A joint trajectory: (positions [rad], time from ``stamp`` [s]) per point."""

    def deliver(self, count: int) -> None:
        """Until the (paused) simulator holds ``count`` queued commands: every command sent has arrived."""

    def samples(self, stream: str) -> Iterator[Sample]:
        """The stream's samples since the last reset, in order; while the simulator runs, as they
        come (RuntimeError when none comes: paused, or stalled)."""

    def collected(self, stream: str) -> list[Sample]:
        """Every sample of ``stream`` received since the last reset, without waiting."""

    def advance_to(self, t: float) -> None:
        """Until the (running) simulation time reaches ``t`` [s]."""
