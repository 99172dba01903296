"""What puma_sim does to its simulation between ticks, ROS-free: the node and the in-process transport.

:class:`SimStepper` holds a :class:`~puma_uncertainty.sim.simulation.PumaSimulation` and applies
commands (a stamp <= 0 means now and drops the queue), parameter changes and resets (on the grid
of the control and reading ticks, :meth:`SimStepper.reset`) exactly as ``nodes/puma_sim.py``
does, and steps it from one publishing boundary to the next (the least common boundary of ``publish_rate``, ``joint_state_rate`` and ``clock_rate``), reading the
measured and true state at each publishing tick: the sensor and guard see the same readings,
in the same order, whoever drives it.  So a protocol run through ROS and in process gives the
same numbers by construction.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Collection, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from puma_uncertainty.protocols.simulator import SimStatus
from puma_uncertainty.sim.simulation import PumaSimulation, SimConfig

__all__ = ["SimStepper", "Tick", "arm_overlaps"]


@dataclass(frozen=True)
class Tick:
    """One publishing boundary: which streams are due, at ``time`` [s], and the readings (measured,
    true: joint positions, velocities, efforts, tool position, quaternion, wrench) when
    the pose / wrench (``pub``) or joint states (``js``) are due, else None."""

    steps: int
    time: float
    pub: bool
    js: bool
    clock: bool
    measured: Any = None
    truth: Any = None


def arm_overlaps(sim: PumaSimulation) -> list[tuple[str, str]]:
    """(fixture, link) pairs that intersect the arm at home, the tool beyond the wrist sensor aside: a
    fixture drawn into the tool is a start in contact, which the sensor reads at rest (a few mm
    press it with k x, hundreds of N; the velocity-profile trial's ``start_in_contact``)."""
    tool = {sim.spec.sensor_link, sim.spec.tool_link}
    return [(fixture, link) for fixture, link in sim.fixture_overlaps() if link not in tool]


class SimStepper:
    """``sim`` driven as puma_sim drives it (module docstring).

    ``config_from(values)``: the SimConfig of a full set of puma_sim parameter values (ValueError
    when inconsistent); ``live``: the parameters applied at once (the others at the next reset).
    """

    def __init__(self, sim: PumaSimulation, config_from: Callable[[Mapping[str, Any]], SimConfig],
                 live: Collection[str], rates: tuple[float, float, float]) -> None:
        self.sim = sim
        self._config_from = config_from
        self._live = frozenset(live)
        self.resets = 0
        self.reset_time = math.nan
        self.requests = 0
        self.set_rates(*rates)

    def set_rates(self, publish_rate: float, joint_state_rate: float, clock_rate: float) -> None:
        """Publishing rates [Hz, sim time] as decimations of the physics rate."""
        physics = self.sim.config.physics_rate
        self.decimations = tuple(int(round(physics / float(rate)))
                                 for rate in (publish_rate, joint_state_rate, clock_rate))

    # ---------------------------------------------------------------- commands and parameters
    def command_twist(self, linear: Sequence[float], angular: Sequence[float], stamp: float) -> bool:
        """A cmd_vel; True when clamped to the speed limits (ValueError for bad values)."""
        if stamp <= 0.0:
            self.sim.clear_commands()  # "now" overrides a queued plan (a driver reacting to contact, say)
        return self.sim.set_tool_velocity(linear, angular, start_time=stamp if stamp > 0.0 else None)

    def command_trajectory(self, names: Sequence[str], positions: Sequence[Sequence[float]], times: Sequence[float],
                           stamp: float) -> bool:
        """A joint_trajectory; True when executed at the joint velocity limits (ValueError for bad values)."""
        return self.sim.set_joint_targets(positions, times, names, start_time=stamp if stamp > 0.0 else None)

    def configure(self, name: str, value: Any) -> None:
        """A parameter change: at once when live, else it waits for the next :meth:`reset`."""
        if name in self._live:
            self.sim.configure(**{name: value})

    def reset(self, values: Mapping[str, Any]) -> tuple[bool, str]:
        """Rebuild the world from the parameter ``values``, keeping the clock; the seed restarts the
        streams when it changed.  A world built into the arm is refused, the old one kept."""
        sim = self.sim
        self.requests += 1
        config = self._config_from(values)
        sim.step(-sim.step_count % self._reset_grid())
        seed_changed = config.seed != sim.config.seed
        previous = sim.config
        sim.config = config
        sim.reset(seed=config.seed if seed_changed else None, keep_time=True)
        overlaps = arm_overlaps(sim)
        if overlaps:
            # A world built into the arm pushes it through its joint limits: refuse, keep the old world.
            fixture, link = overlaps[0]
            sim.config = previous
            sim.reset(seed=previous.seed if seed_changed else None, keep_time=True)
            return False, (f"reset refused: fixture {fixture!r} would intersect link {link!r} of the arm at home; "
                           f"the previous world is kept: move it ({fixture}_position, table_height) or disable it "
                           f"({fixture}_enabled:=false)")
        self.resets += 1
        self.reset_time = sim.time
        return True, f"reset at t = {sim.time:.6f} s"

    def _reset_grid(self) -> int:
        """Physics steps a reset falls on a multiple of: the same phase of the control ticks and of the
        readings (pose and wrench; joint states when they come between them) whenever it comes,
        so that a trial does not depend on when the node was paused (at any publishing tick)."""
        control = int(round(self.sim.control_period / self.sim.dt))
        dec_pub, dec_js, _ = self.decimations
        return math.lcm(control, dec_pub, 1 if dec_js % dec_pub == 0 else dec_js)

    def status(self, paused: bool) -> SimStatus:
        sim = self.sim
        trip = sim.guard_trip
        return SimStatus(sim_time=sim.time, paused=paused, queued=sim.pending_commands, resets=self.resets,
                         reset_time=self.reset_time, requests=self.requests, guard_tripped=trip is not None,
                         guard_trip_time=math.nan if trip is None else float(trip[0]),
                         guard_trip_force=math.nan if trip is None else float(trip[1]))

    # ---------------------------------------------------------------- stepping
    def now(self) -> Tick:
        """Every stream due now, without stepping (the node's first publication)."""
        measured, truth = self.sim.measure_lists(guard=True)
        return Tick(0, self.sim.time, True, True, True, measured, truth)

    def advance(self) -> Tick:
        """Step to the next publishing boundary and read what is due there."""
        sim = self.sim
        now = sim.step_count
        dec_pub, dec_js, dec_clock = self.decimations
        target = min(now + dec_pub - now % dec_pub, now + dec_js - now % dec_js, now + dec_clock - now % dec_clock)
        sim.step(target - now)
        pub, js, clock = target % dec_pub == 0, target % dec_js == 0, target % dec_clock == 0
        if not (pub or js):
            return Tick(target - now, sim.time, pub, js, clock)
        measured, truth = sim.measure_lists(guard=pub)
        return Tick(target - now, sim.time, pub, js, clock, measured, truth)
