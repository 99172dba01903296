"""Control lines on a simulator (ROS-free): the timeline of the protocol's lines, run in simulation time.

Per line (:mod:`puma_uncertainty.protocols.control` gives the lines): a joint move to the line's
start pose, reached after ``move_time`` (the first line after a reset, from home:
``first_move_time``); after ``settle + hold`` the line itself as future-stamped tool velocities
every ``setpoint_period`` s (shorter than the simulator's ``cmd_vel_timeout`` so the motion never
lapses) and a zero command at its end.  The whole timeline is computed in advance, every stamp
on the ``grid`` (0.02 s: a multiple of the control period, so a line starts exactly at its stamp).

At the start of a *segment* (the lines between two resets) the runner pauses the simulator,
sends the first ``batches_ahead`` batches of ``batch_lines`` lines, waits until it holds them
all, and resumes it.  From then on it never pauses: whenever the simulation time passes the
start of a batch it sends the batch ``batches_ahead`` further on, a whole batch ahead of the
simulation; only if the simulation ever came within ``margin`` s of a stamp not yet sent (a
stalled driver) does it pause while sending.  So every command arrives before its stamp, and
what happens in the simulation does not depend on the driver's or the middleware's timing.

A reset happens as ``reset`` asks: ``"experiment"`` (once before the first line, default),
``"place"`` (before each place), ``"line"`` (before every line), ``"star"`` (before each star: one
place and repetition) or ``"never"``; with it the simulator's ``seed`` may be set (``seeds``: a
function of the segment's first line), so that a segment's noise is the same whichever simulator
ran it and whatever ran before.  Everything commanded is returned as :class:`CommandedLine` records.

The simulator the lines run on (:func:`simulator_parameters`: the suite's control simulators and
the coverage campaign's pybullet cells) publishes poses at :data:`POSE_RATE` (every 20 physics
steps: a multiple of the control period, so resets fall on the control grid) and reaches a
commanded velocity within one control period (``max_tool_acceleration`` >= speed x
control_rate): the commanded path length the estimator assumes is then exactly the one the noise
of eq. 1 accrues on (a ramp over several periods would shift it by v^2 / 2a - v T / 2, biasing
sigma_c down, see docs/ARCHITECTURE.md).  The estimator averages the last
:func:`stationary_window` of each line's hold into its start point.
"""
from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from puma_uncertainty.protocols.control import ControlUncertaintyProtocol, Line
from puma_uncertainty.protocols.simulator import Simulator
from puma_uncertainty.sim.parameters import default

__all__ = ["CLOCK_RATE", "CommandedLine", "JOINT_STATE_RATE", "LineRunner", "POSE_RATE", "RESET_MODES",
           "commands", "save_commanded", "simulator_parameters", "stationary_window"]

RESET_MODES = ("experiment", "place", "star", "line", "never")
POSE_RATE = 50.0  # [Hz] tool_pose of the control simulators: every 20 physics steps
CLOCK_RATE = 10.0  # [Hz] /clock: the client paces batches half a second ahead, each wake-up costs
JOINT_STATE_RATE = 10.0  # [Hz] nobody reads joint_states here: fewer messages, a faster sim


def simulator_parameters(protocol: ControlUncertaintyProtocol) -> dict[str, float]:
    """puma_sim's rates and acceleration limit for the lines of ``protocol`` (module docstring), over
    its defaults (``control_rate``, and ``max_tool_acceleration`` as the least)."""
    reach = math.ceil(protocol.speed * float(default("control_rate")))
    return {"publish_rate": POSE_RATE, "clock_rate": CLOCK_RATE, "joint_state_rate": JOINT_STATE_RATE,
            "max_tool_acceleration": float(max(float(default("max_tool_acceleration")), reach))}


def stationary_window(protocol: ControlUncertaintyProtocol) -> float:
    """The estimator's stationary window [s]: the hold before each line, at most 0.5 s."""
    return min(0.5, protocol.hold)


@dataclass(frozen=True)
class CommandedLine:
    """What was commanded for one line (times in s of simulation time)."""

    line: Line
    trajectory_stamp: float
    t_start: float
    t_end: float
    setpoint_stamps: tuple[float, ...]
    seed: int | None = None
    """puma_sim's seed for the segment the line belongs to (None: not set by the client)"""

    def to_dict(self) -> dict:
        ln = self.line
        return {"index": ln.index, "place": ln.place, "repetition": ln.repetition,
                "direction_index": ln.direction_index, "angle": ln.angle, "start": ln.start.tolist(),
                "q_start": ln.q_start.tolist(), "length": ln.length, "speed": ln.speed,
                "velocity": ln.velocity.tolist(), "trajectory_stamp": self.trajectory_stamp,
                "t_start": self.t_start, "t_end": self.t_end, "setpoint_stamps": list(self.setpoint_stamps),
                "seed": self.seed}


@dataclass(frozen=True)
class _Planned:
    line: Line
    t_traj: float
    move_time: float
    t0: float
    t1: float
    setpoints: tuple[float, ...]


def _ceil_to(t: float, grid: float) -> float:
    return math.ceil(t / grid - 1e-6) * grid


class LineRunner:
    """Runs lines of a protocol on ``sim`` (module docstring); ``pause``: pause while queueing."""

    def __init__(self, sim: Simulator, lead: float = 0.2, setpoint_period: float = 0.4, pause: bool = True,
                 batch_lines: int = 16, batches_ahead: int = 2, grid: float = 0.02, first_move_time: float = 1.0,
                 margin: float = 0.5) -> None:
        for name, value in (("lead", lead), ("margin", margin)):
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name}={value!r}: must be finite and >= 0 [s]")
        for name, value in (("setpoint_period", setpoint_period), ("grid", grid),
                            ("first_move_time", first_move_time)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name}={value!r}: must be finite and positive [s]")
        if batch_lines < 1 or batches_ahead < 1:
            raise ValueError(f"batch_lines={batch_lines!r}, batches_ahead={batches_ahead!r}: must be >= 1")
        self.sim = sim
        self.lead, self.setpoint_period, self.pause = lead, setpoint_period, pause
        self.batch_lines, self.batches_ahead = int(batch_lines), int(batches_ahead)
        self.grid, self.first_move_time, self.margin = grid, first_move_time, margin
        self.queued = 0
        """how many commands the simulator held queued at the last pause or resume"""
        self.pauses = 0
        """how many times the runner paused the simulation (a measure of its round trips)"""
        self.last_segment_base: float | None = None
        """the simulation time [s] the last segment's timeline is relative to (its reset)"""

    def set_paused(self, paused: bool) -> float:
        """Pause or resume; the simulation time it happened at (:attr:`queued` updated too)."""
        status = self.sim.set_paused(paused)
        if paused:
            self.pauses += 1
        self.queued = status.queued
        return status.sim_time

    def plan(self, lines: Sequence[Line], protocol: ControlUncertaintyProtocol, t_base: float) -> list[_Planned]:
        """The timeline of ``lines`` from ``t_base`` [s sim] (a segment: the first line starts from home)."""
        out: list[_Planned] = []
        t = t_base + self.lead
        for i, line in enumerate(lines):
            if not np.all(np.isfinite(line.q_start)):
                raise ValueError(f"line {line.index}: no start configuration (build the lines with the IK)")
            t_traj = _ceil_to(t, self.grid)
            move = max(protocol.move_time, self.first_move_time) if i == 0 else protocol.move_time
            t0 = _ceil_to(t_traj + move + protocol.settle + protocol.hold, self.grid)
            t1 = t0 + line.duration
            n = max(1, int(math.ceil(line.duration / self.setpoint_period - 1e-9)))
            stamps = tuple(t0 + k * self.setpoint_period for k in range(n))
            out.append(_Planned(line, t_traj, move, t0, t1, stamps))
            t = t1 + self.grid  # the stop takes effect, then the next move
        return out

    def _send_plan(self, planned: Sequence[_Planned], protocol: ControlUncertaintyProtocol) -> int:
        """Send the lines' commands; how many (each a queued command of the simulator)."""
        for p in planned:
            self.sim.send_joint_move(protocol.joint_names, [(p.line.q_start, p.move_time)], p.t_traj)
            for stamp in p.setpoints:
                self.sim.send_twist(p.line.velocity, stamp)
            self.sim.send_twist(np.zeros(3), p.t1)
        return sum(len(p.setpoints) + 2 for p in planned)

    def run_segment(self, lines: Sequence[Line], protocol: ControlUncertaintyProtocol, reset: bool = True,
                    seed: int | None = None,
                    progress: Callable[[int], None] | None = None) -> list[CommandedLine]:
        """Lines from one reset (or from where the arm is, ``reset=False``), pipelined (module docstring)."""
        if not lines:
            return []
        sim = self.sim
        t_base: float | None = self.set_paused(True) if self.pause else None
        queued = self.queued if self.pause else 0   # (what the pause found queued; a reset clears it)
        if reset:
            t_base = sim.reset(seed)
            queued = 0
        elif seed is not None:
            sim.set_parameters({"seed": int(seed)})
        if t_base is None:
            t_base = sim.latest("clock").stamp
        self.last_segment_base = t_base
        planned = self.plan(lines, protocol, t_base)
        batches = [planned[i:i + self.batch_lines] for i in range(0, len(planned), self.batch_lines)]
        published = 0
        while published < min(self.batches_ahead, len(batches)):
            queued += self._send_plan(batches[published], protocol)
            published += 1
        if self.pause or reset:
            sim.deliver(queued)
            self.set_paused(False)
        for k, batch in enumerate(batches):
            if k > 0:  # batch k begins: queue the one batches_ahead - 1 further on, a batch ahead of the sim
                sim.advance_to(batch[0].t_traj)
            while published < min(len(batches), k + self.batches_ahead):
                upcoming = batches[published]
                late = self.pause and sim.latest("clock").stamp > upcoming[0].t_traj - self.margin
                if late:  # the driver fell behind: hold the simulation while it catches up
                    self.set_paused(True)
                sent = self._send_plan(upcoming, protocol)
                if late:
                    sim.deliver(self.queued + sent)
                    self.set_paused(False)
                published += 1
            for p in batch:
                sim.advance_to(p.t1)
                if progress is not None:
                    progress(1)
        sim.advance_to(planned[-1].t1 + self.grid)
        return [CommandedLine(line=p.line, trajectory_stamp=p.t_traj, t_start=p.t0, t_end=p.t1,
                              setpoint_stamps=p.setpoints, seed=seed) for p in planned]

    def run_line(self, line: Line, protocol: ControlUncertaintyProtocol) -> CommandedLine:
        """Command one line (from where the arm is) and wait until it is over."""
        return self.run_segment([line], protocol, reset=False)[0]

    def run(self, protocol: ControlUncertaintyProtocol, lines: Sequence[Line] | None = None,
            reset: str = "experiment", progress: Callable[[int, int], None] | None = None,
            seeds: Callable[[Line], int] | None = None) -> list[CommandedLine]:
        """Run ``lines`` (default: all the protocol's, with the IK) and return what was commanded.

        ``seeds``: puma_sim's seed for the segment starting with a line (set before its reset).
        """
        if reset not in RESET_MODES:
            raise ValueError(f"reset={reset!r}: expected one of {', '.join(RESET_MODES)}")
        lines = list(protocol.lines() if lines is None else lines)
        segments: list[list[Line]] = []
        for i, line in enumerate(lines):
            previous = lines[i - 1] if i else None
            new = i == 0 or reset == "line" or (
                reset == "place" and previous.place_index != line.place_index) or (
                reset == "star" and (previous.place_index, previous.repetition) != (line.place_index, line.repetition))
            if new:
                segments.append([])
            segments[-1].append(line)
        done: list[CommandedLine] = []
        count = [0]

        def advance(k: int) -> None:
            count[0] += k
            if progress is not None:
                progress(count[0], len(lines))

        for segment in segments:
            seed = seeds(segment[0]) if seeds is not None and reset != "never" else None
            done += self.run_segment(segment, protocol, reset=reset != "never", seed=seed, progress=advance)
        return done


def commands(lines: Sequence[CommandedLine]) -> tuple[np.ndarray, np.ndarray]:
    """The ``cmd_vel`` the lines sent, as an estimator receives them: (stamps [s], linear velocities
    (n, 3) [m/s]), each line's set-points and its stop, in stamp order."""
    stamps: list[float] = []
    velocities: list[np.ndarray] = []
    for c in lines:
        stamps += [*c.setpoint_stamps, c.t_end]
        velocities += [c.line.velocity] * len(c.setpoint_stamps) + [np.zeros(3)]
    order = np.argsort(stamps, kind="stable")
    return np.asarray(stamps, dtype=float)[order], np.asarray(velocities, dtype=float).reshape(-1, 3)[order]


def save_commanded(lines: Sequence[CommandedLine], path: str | Path) -> None:
    """The commanded lines as JSON."""
    Path(path).write_text(json.dumps([c.to_dict() for c in lines], indent=1))
