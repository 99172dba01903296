"""The ROS driver of the velocity-profile experiment (its trial: ``protocols.velocity_profile.run_trial``).

Per series: ask the planner (``/planner/plan_velocity_profile``, nav_msgs/GetPlan) for the profile
from the tool's start pose (``tool_pose``) to the nominal contact point; its latched
``/planner/success_probability`` (std_msgs/Float64) after that answer is the predicted Psi{S}.
Per series (the first trial of a direction): pause the sim and arm puma_sim's guarded move
(:meth:`~puma_uncertainty.protocols.velocity_profile.GuardedApproach.guard_parameters`).  Between
trials the sim stays paused: nothing runs, nothing floods the recorder.  Each trial runs the
protocol on :class:`~puma_uncertainty.transport.ros.PumaSimClient`; the guard's reaction is in
simulation time, the same at any ``real_time_factor`` whatever the client's latency.
:meth:`VelocityProfileClient.finish` (and ``close``) disarm the guard and leave the sim paused or
running as the first trial found it.
puma_sim must run in ``compliant`` mode.

For the suite: :func:`run_trials` (plan once, n trials, the predicted Psi, per-trial records with
their force and position traces); :meth:`VelocityProfileClient.trial` is what
``protocols.velocity_profile.measure_impacts`` calibrates the impact model through.
"""
from __future__ import annotations

import contextlib
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from geometry_msgs.msg import PoseStamped
from nav_msgs.srv import GetPlan
from rclpy.node import Node
from std_msgs.msg import Float64

from puma_uncertainty.transport.factory import open_simulator
from puma_uncertainty.protocols.velocity_profile import (REACTION_DELAY, GuardedApproach, TrialProtocol, TrialRecord,
                                                         TrialSummary, free_force, run_trial, summarize)
from puma_uncertainty.ros.conversions import pose_to_arrays, to_seconds, to_time
from puma_uncertainty.ros.qos import LATCHED
from puma_uncertainty.ros.service_call import call_service
from puma_uncertainty.sim.parameters import ARM_PARAMS, resolve_robot
from puma_uncertainty.velocity_profile.model import VelocityProfile

__all__ = ["TrialSeries", "VelocityProfileClient", "run_trials"]


class VelocityProfileClient:
    """Drives trials through ROS on ``node`` (spun by the caller's executor in another thread).

    ``admittance`` [m/(N s)]: puma_sim's; ``lead``, ``baseline_samples``, ``reaction_delay``: the
    trial's :class:`~puma_uncertainty.protocols.velocity_profile.GuardedApproach`; ``timeout``
    [s wall]: for every wait.  :attr:`sim` is the puma_sim client the trials run on.  The free
    tool's reading (the start-in-contact check) is its weight, from puma_sim's ``robot``.
    """

    def __init__(self, node: Node, protocol: TrialProtocol, admittance: float, planner: str = "/planner",
                 sim: str = "/puma_sim", lead: float = 0.02, baseline_samples: int = 10,
                 reaction_delay: float = REACTION_DELAY, timeout: float = 60.0) -> None:
        self.approach = GuardedApproach(float(admittance), float(lead), int(baseline_samples), float(reaction_delay))
        self.node, self.protocol, self.timeout = node, protocol, float(timeout)
        self.sim = open_simulator(node=node, name=sim, streams=("wrist_wrench", "tool_pose"), timeout=timeout)
        self._plan_cli = node.create_client(GetPlan, f"{planner}/plan_velocity_profile")
        self._wrench_period: float | None = None   # [s sim], 1 / puma_sim's publish_rate
        self._holding = False                      # the sim is paused by this client between trials
        self._resume = False                       # ... and was running before the first
        self._armed: tuple | None = None           # the guard's settings this client armed
        self._cond = threading.Condition()
        self._psi: float | None = None
        self._psi_count = 0
        self._psi_sub = node.create_subscription(Float64, f"{planner}/success_probability", self._on_psi, LATCHED)

    def finish(self) -> None:
        """Disarm the guard and leave the sim paused or running, as the first trial found it
        (whatever runs next on puma_sim, another step's contacts say, must not trip it)."""
        if self._armed is not None:
            self._armed = None
            self.sim.set_parameters({"guard_enabled": False})
        self._release()

    def close(self) -> None:
        """:meth:`finish` (if puma_sim answers), then destroy this client's subscriptions,
        publishers and service clients on ``node``."""
        try:
            self.finish()
        except RuntimeError as error:   # closing must not fail because the sim is gone
            self.node.get_logger().warning(f"velocity-profile client: {error}")
        self.sim.close()
        self.node.destroy_subscription(self._psi_sub)
        self.node.destroy_client(self._plan_cli)

    def _on_psi(self, msg: Float64) -> None:
        with self._cond:
            self._psi = float(msg.data)
            self._psi_count += 1
            self._cond.notify_all()

    def start_pose(self) -> PoseStamped:
        """The latest measured tool pose (tool_pose) as a PoseStamped."""
        latest = self.sim.latest("tool_pose")
        out = PoseStamped()
        out.header.frame_id = "base_link"
        out.header.stamp = to_time(latest.stamp)
        p, o = out.pose.position, out.pose.orientation
        p.x, p.y, p.z, o.x, o.y, o.z, o.w = latest.values
        return out

    def home_pose(self) -> PoseStamped:
        """Reset puma_sim and return the first measured tool pose after it: where every trial starts."""
        self._release()
        self.sim.reset()
        self.sim.set_paused(False)
        return self.start_pose()

    @property
    def predicted(self) -> float | None:
        """The planner's latest Psi{S} (``~/success_probability``), None before the first."""
        with self._cond:
            return self._psi

    def plan(self, goal: np.ndarray, start: PoseStamped | None = None) -> tuple[VelocityProfile, np.ndarray]:
        """The planner's profile from ``start`` (default: the current tool pose) to ``goal`` [m],
        and the unit direction of the approach (base frame).  :attr:`predicted` is its Psi{S}
        once this returns."""
        req = GetPlan.Request()
        req.start = self.start_pose() if start is None else start
        req.goal = PoseStamped(header=req.start.header)
        req.goal.pose.position.x, req.goal.pose.position.y, req.goal.pose.position.z = map(float, goal)
        with self._cond:
            seen = self._psi_count
        poses = call_service(self._plan_cli, req, self.timeout).plan.poses
        if not poses:
            raise RuntimeError("the planner returned an empty plan (see its log for the reason)")
        # the latched Psi{S} is published right after the answer
        with self._cond:
            if not self._cond.wait_for(lambda: self._psi_count > seen, timeout=self.timeout):
                raise RuntimeError(f"no success_probability after the plan within {self.timeout} s")
        pts = np.array([pose_to_arrays(p.pose)[0] for p in poses])
        t = np.array([to_seconds(p.header.stamp) for p in poses])
        direction = (pts[-1] - pts[0]) / np.linalg.norm(pts[-1] - pts[0])
        s = (pts - pts[0]) @ direction
        h = float(np.median(np.diff(s)))
        # node speeds back from the times: 2 h / (v_i + v_{i+1}) = dt_i, v_0 = 0
        v = np.zeros(len(s))
        for i, dt in enumerate(np.diff(t)):
            v[i + 1] = max(2.0 * h / dt - v[i], 0.0)
        return VelocityProfile(h, v), direction

    def _prepare(self, direction: np.ndarray) -> None:
        """Hold the sim paused, and arm puma_sim's guarded move for ``direction`` (when it changed)."""
        if not self._holding:
            self._resume = not self.sim.status().paused   # as it was found, after the series
            self.sim.set_paused(True)
            self._holding = True
        if self._wrench_period is None:
            self._wrench_period = 1.0 / float(self.sim.get_parameters(["publish_rate"])["publish_rate"])
            spec = resolve_robot(self.sim.get_parameters(list(ARM_PARAMS)))
            self.approach = replace(self.approach, free_force=free_force(spec.tool_mass))
        settings = self.approach.guard_parameters(self.protocol, direction)
        key = tuple((k, tuple(v) if isinstance(v, list) else v) for k, v in settings.items())
        if key != self._armed:
            self.sim.set_parameters(settings)
            self._armed = key

    def _release(self) -> None:
        if self._holding:
            self._holding = False
            if self._resume:
                self.sim.set_paused(False)

    def trial(self, profile: VelocityProfile, direction: np.ndarray, seed: int | None = None) -> TrialRecord:
        """One trial of ``profile`` along the unit ``direction`` (:func:`~puma_uncertainty.protocols.
        velocity_profile.run_trial`; ``seed``: puma_sim's for it, None: its streams continue);
        puma_sim is left paused, guard armed, for the next (:meth:`finish` lets it go)."""
        d = np.asarray(direction, dtype=float) / np.linalg.norm(direction)
        self._prepare(d)
        try:
            return run_trial(self.sim, profile, d, self.protocol, self.approach, self._wrench_period, seed)
        except BaseException:
            with contextlib.suppress(RuntimeError):   # hold it still for whoever looks next
                self.sim.set_paused(True)
            raise

    def run(self, goal: np.ndarray, trials: int | None = None) -> list[TrialRecord]:
        """Plan once from the current pose, then ``trials`` (default: the protocol's) trials."""
        profile, direction = self.plan(goal)
        return [self.trial(profile, direction) for _ in range(self.protocol.trials if trials is None else trials)]


# -------------------------------------------------------------------- what the suite calls


@dataclass
class TrialSeries:
    """A planned profile, its predicted Psi{S} and its trials through ROS.

    ``records``: one :class:`TrialRecord` per trial (contact, contact_time [s], contact_position
    [m], impact_velocity [m/s], peak_force [N], success; trace_time/trace_force: the measured
    force along the approach minus the baseline [N] at the wrench stamps [s from the profile's
    start]; trace_position_time/trace_position: the measured tool position along the approach
    [m from the start]).  ``example``: the index of the trial to show in Fig. 7 (the first with
    a contact, else 0).
    """

    profile: VelocityProfile
    direction: np.ndarray
    predicted: float
    records: list[TrialRecord]
    summary: TrialSummary
    example: int = 0
    extras: dict = field(default_factory=dict)

    @property
    def example_record(self) -> TrialRecord:
        return self.records[self.example]


def run_trials(node: Node, goal: Sequence[float], protocol: TrialProtocol, admittance: float,
               trials: int | None = None, start: PoseStamped | None = None,
               progress: Callable[[int, TrialRecord], None] | None = None, keep_traces: bool | int = True,
               client: VelocityProfileClient | None = None, **client_options) -> TrialSeries:
    """Plan once from ``start`` (default: the home pose, after a reset) to ``goal`` [m, base frame], then run
    ``trials`` (default ``protocol.trials``) trials through puma_sim on ``node`` (connected,
    spun by the caller's executor in another thread).

    ``progress(i, record)`` is called after each trial; ``keep_traces``: True keeps every
    trial's force and position traces, False none, an int k the first k (the example always).
    ``client``: reuse one (else one is made with ``client_options``, see
    :class:`VelocityProfileClient`, and closed at the end); either way puma_sim is let go
    (:meth:`~VelocityProfileClient.finish`) at the end.  Raises RuntimeError when a service
    or the wrench stream does not answer, ValueError for bad arguments.
    """
    n = protocol.trials if trials is None else int(trials)
    if n < 1:
        raise ValueError(f"trials={trials!r}: must be >= 1")
    own = client is None
    cli = VelocityProfileClient(node, protocol, admittance, **client_options) if own else client
    try:
        profile, direction = cli.plan(np.asarray(goal, dtype=float), cli.home_pose() if start is None else start)
        predicted = cli.predicted
        records = []
        for i in range(n):
            rec = cli.trial(profile, direction)
            records.append(rec)
            if progress is not None:
                progress(i, rec)
    finally:
        if own:
            cli.close()
        else:
            cli.finish()
    example = next((i for i, r in enumerate(records) if r.contact), 0)
    keep = n if keep_traces is True else (0 if keep_traces is False else int(keep_traces))
    for i, r in enumerate(records):
        if i >= keep and i != example:
            r.trace_time = r.trace_force = r.trace_position_time = r.trace_position = np.zeros(0)
    return TrialSeries(profile, direction, float(predicted), records, summarize(records, float(predicted)),
                       example)
