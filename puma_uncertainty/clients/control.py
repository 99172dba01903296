"""Runs the control-uncertainty protocol on puma_sim through its public interface only.

Per line (:mod:`puma_uncertainty.protocols.control` gives the timeline): a ``joint_trajectory``
(trajectory_msgs/JointTrajectory) to the line's start pose, reached after ``move_time`` (the first
line after a reset, from home: ``first_move_time``); after ``settle + hold`` the line itself as
future-stamped ``cmd_vel`` set-points (geometry_msgs/TwistStamped, base frame, tool velocity) every
``setpoint_period`` s — shorter than puma_sim's ``cmd_vel_timeout`` so the motion never lapses —
and a zero command at its end.

Synchronised to SIMULATION time only, so the sim may run as fast as it can (``real_time_factor``
0): the whole timeline is computed in advance, every stamp on the ``grid`` (0.02 s: a multiple of
the control period, so a line starts exactly at its stamp).  At the start of a *segment* (the
lines between two resets) the client pauses the sim with ``<sim>/set_paused`` (std_srvs/SetBool;
its answer says the exact time it stopped at), publishes the first ``batches_ahead`` batches of
``batch_lines`` lines, waits until the subscribers have them and puma_sim's answer says it
holds them all (``N commands queued``), and resumes it.  From then on it
never pauses: whenever the clock (``/clock``, rosgraph_msgs/Clock) passes the start of a batch it
publishes the batch ``batches_ahead`` further on, a whole batch ahead of the simulation; only if
the simulation ever came within ``margin`` s of a stamp not yet published (a stalled client) does
it pause while publishing.  So every command reaches puma_sim before its stamp, whatever the
speeds, and what happens in the simulation does not depend on the client's or the middleware's
timing.

``<sim>/reset`` (std_srvs/Trigger) is called as ``reset`` asks: ``"experiment"`` (once before the
first line, default), ``"place"`` (before each place), ``"line"`` (before every line), ``"star"``
(before each star: one place and repetition) or ``"never"``; before a reset the client may set
puma_sim's ``seed`` (``seeds``: a function of the segment's first line), so that a segment's noise
is the same whichever simulator ran it and whatever ran before (the reset happens while paused, at
a time the answer gives, and the segment's timeline is relative to it).

Everything commanded is returned (and can be written to JSON) as :class:`CommandedLine` records:
the line, its start and end stamps [s, sim] and the stamps of the set-points.

The client does not spin on its own thread: it calls ``spin(timeout)`` while it waits; the default
spins its node once (``rclpy.spin_once``).  When the node is already spun by an executor on another
thread, pass ``spin=time.sleep``.
"""
from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from geometry_msgs.msg import TwistStamped
from rcl_interfaces.srv import SetParameters
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from puma_uncertainty.protocols.control import ControlUncertaintyProtocol, Line
from puma_uncertainty.robot.puma560 import JOINT_NAMES
from puma_uncertainty.ros.conversions import array_to_vector3, to_duration, to_time
from puma_uncertainty.ros.matching import wait_for_subscribers
from puma_uncertainty.ros.parameter_client import refusals, set_parameters_request
from puma_uncertainty.ros.qos import COMMANDS
from puma_uncertainty.ros.service_call import call_service
from puma_uncertainty.ros.sim_answers import answer_queued, answer_time, wait_queued

RESET_MODES = ("experiment", "place", "star", "line", "never")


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


class ControlUncertaintyClient:
    """Drives puma_sim through one protocol (module docstring)."""

    def __init__(self, node: Node, sim_name: str = "puma_sim", cmd_vel_topic: str = "cmd_vel",
                 trajectory_topic: str = "joint_trajectory", clock_topic: str = "/clock",
                 spin: Callable[[float], None] | None = None, lead: float = 0.2, setpoint_period: float = 0.4,
                 wall_timeout: float = 60.0, pause: bool = True,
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
        self.node = node
        self.lead = lead
        self.setpoint_period = setpoint_period
        self.wall_timeout = wall_timeout
        self.batch_lines = int(batch_lines)
        self.batches_ahead = int(batches_ahead)
        self.grid = grid
        self.first_move_time = first_move_time
        self.margin = margin
        self._spin = spin or (lambda t: __import__("rclpy").spin_once(node, timeout_sec=t))
        self._sim_time: float | None = None
        self.cmd_vel = node.create_publisher(TwistStamped, cmd_vel_topic, COMMANDS)
        self.trajectory = node.create_publisher(JointTrajectory, trajectory_topic, COMMANDS)
        # Best effort is compatible with either kind of /clock publisher.
        self._clock_sub = node.create_subscription(Clock, clock_topic, self._on_clock,
                                                   QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
        sim = "/" + sim_name.strip("/")
        self.reset_client = node.create_client(Trigger, f"{sim}/reset")
        self.pause = pause
        self.queued: int | None = None
        """how many commands puma_sim held queued at the last pause or resume (from its answer)"""
        self.pause_client = node.create_client(SetBool, f"{sim}/set_paused")
        self.param_client = node.create_client(SetParameters, f"{sim}/set_parameters")
        self.pauses = 0
        self.last_segment_base: float | None = None
        """the simulation time [s] the last segment's timeline is relative to (its reset)"""
        """how many times the client paused the simulation (a measure of its round trips)"""

    def close(self) -> None:
        """Destroy the client's publishers, subscription and service clients."""
        for pub in (self.cmd_vel, self.trajectory):
            self.node.destroy_publisher(pub)
        self.node.destroy_subscription(self._clock_sub)
        for cli in (self.reset_client, self.pause_client, self.param_client):
            self.node.destroy_client(cli)

    def _on_clock(self, msg: Clock) -> None:
        t = msg.clock.sec + msg.clock.nanosec * 1e-9
        if self._sim_time is None or t > self._sim_time:
            self._sim_time = t

    # ------------------------------------------------------------------ waiting
    def sim_time(self) -> float:
        """The latest simulation time seen on /clock (waits for the first)."""
        deadline = time.monotonic() + self.wall_timeout
        while self._sim_time is None:
            if time.monotonic() > deadline:
                raise TimeoutError(f"no /clock from the simulation within {self.wall_timeout} s")
            self._spin(0.01)
        return self._sim_time

    def wait_until(self, t: float) -> None:
        """Until the simulation time reaches ``t`` [s]; TimeoutError if it stops advancing."""
        last, last_change = self.sim_time(), time.monotonic()
        while self._sim_time is None or self._sim_time < t:
            self._spin(0.02)   # (batches are published a whole batch ahead: no hurry)
            if self._sim_time != last:
                last, last_change = self._sim_time, time.monotonic()
            elif time.monotonic() - last_change > self.wall_timeout:
                raise TimeoutError(f"simulation time stuck at {last:.3f} s, waiting for {t:.3f} s")

    def _call(self, client, request):
        """Call and wait, spinning with ``spin`` (ros.service_call: asked again without an answer)."""
        return call_service(client, request, self.wall_timeout, wait=self._spin)

    def _checked(self, client, request):
        result = self._call(client, request)
        if not result.success:
            raise RuntimeError(f"{client.srv_name} failed: {result.message}")
        return result

    def reset_sim(self) -> str:
        result = self._checked(self.reset_client, Trigger.Request())
        t = answer_time(result.message)
        self._sim_time = t  # the reset's own time (the clock is kept); None: the next /clock tells
        return result.message

    def set_paused(self, paused: bool) -> float | None:
        """Pause or resume; the simulation time it happened at (from the answer), if given
        (:attr:`queued` is updated from it too)."""
        result = self._checked(self.pause_client, SetBool.Request(data=paused))
        if paused:
            self.pauses += 1
        self.queued = answer_queued(result.message)
        return answer_time(result.message)

    def set_seed(self, seed: int) -> None:
        """puma_sim's ``seed`` parameter (takes effect at the next reset)."""
        values = {"seed": int(seed)}
        refused = refusals(values, self._call(self.param_client, set_parameters_request(values)))
        if refused:
            raise RuntimeError(f"puma_sim refused seed={seed}: {refused}")

    def _delivered(self, expected: int) -> None:
        """Until every subscriber has acknowledged what was published and the paused puma_sim says
        it holds ``expected`` commands (its callbacks queue them after the acknowledgement), bounded."""
        for pub in (self.cmd_vel, self.trajectory):
            pub.wait_for_all_acked(timeout=__import__("rclpy").duration.Duration(seconds=self.wall_timeout))
        wait_queued(lambda: self._checked(self.pause_client, SetBool.Request(data=True)).message, expected,
                    self.wall_timeout, self._spin)

    # ------------------------------------------------------------------ commanding
    def _publish_trajectory(self, q: np.ndarray, stamp: float, move_time: float,
                            joint_names: Sequence[str] = JOINT_NAMES) -> None:
        msg = JointTrajectory(joint_names=list(joint_names))
        msg.header.stamp = to_time(stamp)
        msg.points = [JointTrajectoryPoint(positions=[float(x) for x in q],
                                           time_from_start=to_duration(move_time))]
        self.trajectory.publish(msg)

    def _publish_twist(self, velocity: np.ndarray, stamp: float) -> None:
        msg = TwistStamped()
        msg.header.stamp = to_time(stamp)
        msg.header.frame_id = "base_link"
        msg.twist.linear = array_to_vector3(velocity)
        self.cmd_vel.publish(msg)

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

    def _publish_plan(self, planned: Sequence[_Planned], protocol: ControlUncertaintyProtocol) -> int:
        """Publish the lines' commands; how many (each a queued command in puma_sim)."""
        for p in planned:
            self._publish_trajectory(p.line.q_start, p.t_traj, p.move_time, protocol.joint_names)
            for stamp in p.setpoints:
                self._publish_twist(p.line.velocity, stamp)
            self._publish_twist(np.zeros(3), p.t1)
        return sum(len(p.setpoints) + 2 for p in planned)

    def run_segment(self, lines: Sequence[Line], protocol: ControlUncertaintyProtocol, reset: bool = True,
                    seed: int | None = None,
                    progress: Callable[[int], None] | None = None) -> list[CommandedLine]:
        """Lines from one reset (or from where the arm is, ``reset=False``), pipelined (module docstring)."""
        if not lines:
            return []
        paused = False
        t_base: float | None = None
        if self.pause:
            t_base = self.set_paused(True)
            paused = True
        if seed is not None:
            self.set_seed(seed)
        queued = self.queued or 0   # (what the pause found queued; a reset clears it)
        if reset:
            message = self.reset_sim()
            t_base = answer_time(message)
            queued = 0
        if t_base is None:
            t_base = self.sim_time()
        self.last_segment_base = t_base
        wait_for_subscribers(self.node, (self.cmd_vel, self.trajectory))
        planned = self.plan(lines, protocol, t_base)
        batches = [planned[i:i + self.batch_lines] for i in range(0, len(planned), self.batch_lines)]
        published = 0
        while published < min(self.batches_ahead, len(batches)):
            queued += self._publish_plan(batches[published], protocol)
            published += 1
        if paused:
            self._delivered(queued)
            self.set_paused(False)
        for k, batch in enumerate(batches):
            if k > 0:  # batch k begins: queue the one batches_ahead - 1 further on, a batch ahead of the sim
                self.wait_until(batch[0].t_traj)
            while published < min(len(batches), k + self.batches_ahead):
                upcoming = batches[published]
                late = self.pause and self.sim_time() > upcoming[0].t_traj - self.margin
                if late:  # the client fell behind: hold the simulation while it catches up
                    self.set_paused(True)
                sent = self._publish_plan(upcoming, protocol)
                if late:
                    self._delivered((self.queued or 0) + sent)
                    self.set_paused(False)
                published += 1
            for p in batch:
                self.wait_until(p.t1)
                if progress is not None:
                    progress(1)
        self.wait_until(planned[-1].t1 + self.grid)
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


def save_commanded(lines: Sequence[CommandedLine], path: str | Path) -> None:
    """The commanded lines as JSON."""
    Path(path).write_text(json.dumps([c.to_dict() for c in lines], indent=1))


__all__ = ["CommandedLine", "ControlUncertaintyClient", "RESET_MODES", "save_commanded"]
