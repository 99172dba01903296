"""The ROS driver of the velocity-profile experiment (protocol: :mod:`puma_uncertainty.protocols.velocity_profile`).

Per series: ask the planner (``/planner/plan_velocity_profile``, nav_msgs/GetPlan) for the profile
from the tool's start pose (``tool_pose``) to the nominal contact point; its latched
``/planner/success_probability`` (std_msgs/Float64) after that answer is the predicted Psi{S}.
Per series (the first trial of a direction): pause the sim (``/puma_sim/set_paused``,
std_srvs/SetBool) and arm puma_sim's guarded move (``/puma_sim/set_parameters``:
``guard_enabled``, ``guard_force`` = ``contact_threshold``, ``guard_bias_samples`` =
``baseline_samples``, ``guard_delay`` = ``reaction_delay``, ``guard_velocity`` = ``admittance *
target_force`` along the approach).  Between trials the sim stays paused: nothing runs, nothing
floods the recorder.  Per trial:

1. ``/puma_sim/reset`` (std_srvs/Trigger), paused: back home at sim time t_r (from its answer),
   the surface re-drawn from its uncertainty, the guard armed again;
2. queue the whole profile on ``cmd_vel`` (TwistStamped, base frame) at once, future-stamped:
   node i's command, stamped t0 + t_i with t0 = t_r + ``baseline_samples`` wrench periods +
   ``lead`` [s sim], is the cell's mean speed (s_{i+1} - s_i) / (t_{i+1} - t_i) along the
   approach, so that the commanded path passes every node at its planned time (the timing
   contract: a command takes effect at its stamp and holds until the next); then wait until
   every subscriber has acknowledged the burst and puma_sim says (its set_paused answer) that
   it holds all of them, and resume.  No late start whatever the load;
3. the baseline: the mean of the first ``baseline_samples`` ``wrist_wrench`` messages (measured,
   frame ft_sensor, at rest) after t_r, the same readings, summed in the same order, as the
   guard's bias;
4. contact = the first later wrench whose measured force along the approach (F_z of the
   ft_sensor frame, the tool pointing down the approach) exceeds the baseline by
   ``contact_threshold``: the reading that trips the guard, so puma_sim itself drops the rest of
   the profile and holds the target force (the generalized damper's equilibrium)
   ``reaction_delay`` [s sim] after it.  The reaction is in simulation time: the same at any
   ``real_time_factor`` (0, as fast as possible, included) whatever the client's latency;
   until then the set-point keeps pushing, at most one wrench period plus the delay after the
   real contact: the impact model calibrated through this same client (:func:`measure_impacts`)
   describes the resulting peak;
5. watch the force for ``hold_time``: peak = its largest value after contact; pause.

:meth:`VelocityProfileClient.finish` (and ``close``) disarm the guard and resume the sim.

A trial succeeds when contact happens within tau_max and the peak stays <= f_max.  puma_sim must
run in ``compliant`` mode; any ``real_time_factor`` works.

For the suite: :func:`run_trials` (plan once, n trials, the predicted Psi, per-trial records with
their force and position traces) and :func:`measure_impacts` (impacts at given speeds, for
calibrating the impact model through the node).
"""
from __future__ import annotations

import contextlib
import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped, TwistStamped, WrenchStamped
from nav_msgs.srv import GetPlan
from rclpy.node import Node
from rclpy.parameter import parameter_value_to_python
from std_msgs.msg import Float64
from rcl_interfaces.srv import GetParameters, SetParameters
from std_srvs.srv import SetBool, Trigger

from puma_uncertainty.protocols.velocity_profile import (TrialProtocol, TrialRecord, TrialSummary, impact_profile,
                                                           summarize)
from puma_uncertainty.ros.conversions import array_to_vector3, pose_to_arrays, to_seconds, to_time
from puma_uncertainty.ros.draining import create_draining_subscription
from puma_uncertainty.ros.matching import wait_for_subscribers
from puma_uncertainty.ros.parameter_client import refusals, set_parameters_request
from puma_uncertainty.ros.qos import COMMANDS, LATCHED, SENSOR_STREAM
from puma_uncertainty.ros.service_call import call_service
from puma_uncertainty.ros.sim_answers import answer_time, wait_queued
from puma_uncertainty.velocity_profile.model import VelocityProfile

__all__ = ["TrialSeries", "VelocityProfileClient", "measure_impacts", "run_trials"]

# The robot's reaction delay [s sim] from the wrench sample that shows the contact to the hold
# command taking effect (the paper's "internal delays"): puma_sim's guard_delay.
REACTION_DELAY = 0.02


class VelocityProfileClient:
    """Drives trials through ROS on ``node`` (spun by the caller's executor in another thread).

    ``admittance`` [m/(N s)]: puma_sim's; ``lead`` [s sim]: rest after the baseline before the
    profile starts; ``baseline_samples``: wrench messages averaged at rest (the guard's bias);
    ``timeout`` [s wall]: for every wait.
    """

    def __init__(self, node: Node, protocol: TrialProtocol, admittance: float, planner: str = "/planner",
                 sim: str = "/puma_sim", lead: float = 0.02, baseline_samples: int = 10,
                 reaction_delay: float = REACTION_DELAY, timeout: float = 60.0) -> None:
        if not (math.isfinite(lead) and lead > 0):
            raise ValueError(f"lead={lead!r}: must be > 0 [s]")
        if baseline_samples < 1:
            raise ValueError(f"baseline_samples={baseline_samples!r}: must be >= 1")
        self.node, self.protocol, self.admittance = node, protocol, float(admittance)
        if not (math.isfinite(reaction_delay) and reaction_delay >= 0):
            raise ValueError(f"reaction_delay={reaction_delay!r}: must be >= 0 [s]")
        self.lead, self.baseline_samples, self.timeout = float(lead), int(baseline_samples), float(timeout)
        self.reaction_delay = float(reaction_delay)
        self._pause_cli = node.create_client(SetBool, f"{sim}/set_paused")
        self._plan_cli = node.create_client(GetPlan, f"{planner}/plan_velocity_profile")
        self._reset_cli = node.create_client(Trigger, f"{sim}/reset")
        self._param_cli = node.create_client(SetParameters, f"{sim}/set_parameters")
        self._get_param_cli = node.create_client(GetParameters, f"{sim}/get_parameters")
        self._wrench_period: float | None = None   # [s sim], 1 / puma_sim's publish_rate
        self._holding = False                      # the sim is paused by this client between trials
        self._armed: tuple | None = None           # the guard's settings this client armed
        self._cmd = node.create_publisher(TwistStamped, "cmd_vel", COMMANDS)
        self._matched = False  # cmd_vel waited for its subscribers (the recorder gets every command)
        self._lock = threading.Lock()
        self._cond = threading.Condition(self._lock)
        self._wrenches: list[tuple[float, float]] = []
        self._positions: list[tuple[float, np.ndarray]] = []
        self._pose: PoseWithCovarianceStamped | None = None
        self._psi: float | None = None
        self._psi_count = 0
        self._since = -math.inf          # stamps at or before this (the last reset) are ignored
        self._subs = [
            create_draining_subscription(node, WrenchStamped, "wrist_wrench", self._on_wrench, SENSOR_STREAM),
            create_draining_subscription(node, PoseWithCovarianceStamped, "tool_pose", self._on_pose, SENSOR_STREAM),
            node.create_subscription(Float64, f"{planner}/success_probability", self._on_psi, LATCHED),
        ]

    def finish(self) -> None:
        """Disarm the guard and resume the sim (whatever runs next on puma_sim, another step's
        contacts say, must not trip it, nor find it paused)."""
        if self._armed is not None:
            self._armed = None
            self._set_sim({"guard_enabled": False})
        self._release()

    def close(self) -> None:
        """:meth:`finish` (if puma_sim answers), then destroy this client's subscriptions,
        publisher and service clients on ``node``."""
        try:
            self.finish()
        except RuntimeError as error:   # closing must not fail because the sim is gone
            self.node.get_logger().warning(f"velocity-profile client: {error}")
        for sub in self._subs:
            self.node.destroy_subscription(sub)
        self.node.destroy_publisher(self._cmd)
        self.node.destroy_client(self._plan_cli)
        self.node.destroy_client(self._reset_cli)
        self.node.destroy_client(self._pause_cli)
        self.node.destroy_client(self._param_cli)
        self.node.destroy_client(self._get_param_cli)
        self._subs = []

    # ---------------------------------------------------------------- callbacks
    def _on_wrench(self, msg: WrenchStamped) -> None:
        stamp = to_seconds(msg.header.stamp)
        with self._cond:
            if stamp > self._since:
                self._wrenches.append((stamp, float(msg.wrench.force.z)))
                self._cond.notify_all()

    def _on_pose(self, msg: PoseWithCovarianceStamped) -> None:
        stamp = to_seconds(msg.header.stamp)
        p = msg.pose.pose.position
        with self._cond:
            if stamp > self._since:
                self._pose = msg
                self._positions.append((stamp, np.array([p.x, p.y, p.z])))
                self._cond.notify_all()

    def _on_psi(self, msg: Float64) -> None:
        with self._cond:
            self._psi = float(msg.data)
            self._psi_count += 1
            self._cond.notify_all()

    # ---------------------------------------------------------------- helpers
    def _call(self, client, request):
        return call_service(client, request, self.timeout)

    def _wait(self, predicate: Callable[[], bool], what: str) -> None:
        with self._cond:
            ok = self._cond.wait_for(predicate, timeout=self.timeout)
        if not ok:
            raise RuntimeError(f"no {what} within {self.timeout} s")

    def start_pose(self) -> PoseStamped:
        """The latest measured tool pose (tool_pose) as a PoseStamped."""
        deadline = time.monotonic() + self.timeout
        while self._pose is None and time.monotonic() < deadline:
            time.sleep(0.01)
        if self._pose is None:
            raise RuntimeError("no tool_pose message")
        with self._lock:
            out = PoseStamped(header=self._pose.header)
            out.pose = self._pose.pose.pose
        return out

    def home_pose(self) -> PoseStamped:
        """Reset puma_sim and return the first measured tool pose after it: where every trial starts."""
        self._release()
        self._reset()
        self._wait(lambda: bool(self._positions), "tool_pose after the reset")
        return self.start_pose()

    @property
    def predicted(self) -> float | None:
        """The planner's latest Psi{S} (``~/success_probability``), None before the first."""
        with self._lock:
            return self._psi

    def plan(self, goal: np.ndarray, start: PoseStamped | None = None) -> tuple[VelocityProfile, np.ndarray]:
        """The planner's profile from ``start`` (default: the current tool pose) to ``goal`` [m],
        and the unit direction of the approach (base frame).  :attr:`predicted` is its Psi{S}
        once this returns."""
        req = GetPlan.Request()
        req.start = self.start_pose() if start is None else start
        req.goal = PoseStamped(header=req.start.header)
        req.goal.pose.position.x, req.goal.pose.position.y, req.goal.pose.position.z = map(float, goal)
        with self._lock:
            seen = self._psi_count
        poses = self._call(self._plan_cli, req).plan.poses
        if not poses:
            raise RuntimeError("the planner returned an empty plan (see its log for the reason)")
        # the latched Psi{S} is published right after the answer
        self._wait(lambda: self._psi_count > seen, "success_probability after the plan")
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

    def _send(self, stamp: float, velocity: np.ndarray) -> None:
        msg = TwistStamped()
        msg.header.frame_id = "base_link"
        msg.header.stamp = to_time(max(stamp, 0.0))
        msg.twist.linear = array_to_vector3(velocity)
        self._cmd.publish(msg)

    def _prepare(self, direction: np.ndarray) -> None:
        """Hold the sim paused, and arm puma_sim's guarded move for ``direction``: bias on the first
        ``baseline_samples`` readings, trip ``contact_threshold`` above it, react ``reaction_delay``
        later with the target force's admittance velocity along the approach."""
        if not self._holding:
            self._set_paused(True)
            self._holding = True
        if self._wrench_period is None:
            self._wrench_period = 1.0 / float(self._get_sim("publish_rate"))
        p = self.protocol
        settings = {"guard_enabled": True, "guard_force": float(p.contact_threshold),
                    "guard_bias_samples": self.baseline_samples, "guard_delay": self.reaction_delay,
                    "guard_velocity": [float(x) for x in self.admittance * p.target_force * direction]}
        key = tuple((k, tuple(v) if isinstance(v, list) else v) for k, v in settings.items())
        if key != self._armed:
            self._set_sim(settings)
            self._armed = key

    def _release(self) -> None:
        if self._holding:
            self._holding = False
            self._set_paused(False)

    def _get_sim(self, name: str) -> float:
        values = self._call(self._get_param_cli, GetParameters.Request(names=[name])).values
        value = parameter_value_to_python(values[0]) if len(values) == 1 else None
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise RuntimeError(f"puma_sim has no numeric parameter {name!r} (got {value!r})")
        return float(value)

    def _set_sim(self, values: dict) -> None:
        refused = refusals(values, self._call(self._param_cli, set_parameters_request(values)))
        if refused:
            raise RuntimeError(f"puma_sim refused {values}: {refused}")

    def _set_paused(self, paused: bool) -> str:
        """Pause or resume puma_sim; its answer (ros.sim_answers reads it)."""
        res = self._call(self._pause_cli, SetBool.Request(data=paused))
        if not res.success:
            raise RuntimeError(f"puma_sim set_paused({paused}) failed: {res.message}")
        return res.message

    def _delivered(self, count: int) -> None:
        """Until every subscriber acknowledged the commands and the paused puma_sim holds ``count``
        of them (its callbacks queue them after the acknowledgement), bounded by the timeout."""
        from rclpy.duration import Duration
        self._cmd.wait_for_all_acked(timeout=Duration(seconds=self.timeout))
        wait_queued(lambda: self._set_paused(True), count, self.timeout)

    def _reset(self) -> float:
        """Reset puma_sim; the sim time [s] of the reset (stamps up to it are ignored from now on)."""
        res = self._call(self._reset_cli, Trigger.Request())
        if not res.success:
            raise RuntimeError(f"puma_sim reset failed: {res.message}")
        t_reset = answer_time(res.message)
        if t_reset is None:
            raise RuntimeError(f"puma_sim reset: no time in its answer {res.message!r}")
        with self._lock:
            self._wrenches.clear()
            self._positions.clear()
            # messages from before the reset may still be on their way: ignore them
            self._since = t_reset
        return self._since

    # ---------------------------------------------------------------- one trial
    def trial(self, profile: VelocityProfile, direction: np.ndarray) -> TrialRecord:
        """One trial of ``profile`` along the unit ``direction`` (module docstring, steps 1-5);
        puma_sim is left paused, guard armed, for the next (:meth:`finish` lets it go)."""
        if not self._matched:
            self._matched = True
            wait_for_subscribers(self.node, (self._cmd,))
        d = np.asarray(direction, dtype=float) / np.linalg.norm(direction)
        self._prepare(d)
        try:
            return self._trial(profile, d)
        except BaseException:
            with contextlib.suppress(RuntimeError):   # hold it still for whoever looks next
                self._set_paused(True)
            raise

    def _trial(self, profile: VelocityProfile, d: np.ndarray) -> TrialRecord:
        p = self.protocol
        n = self.baseline_samples
        t_reset = self._reset()   # paused: the clock stands still until the profile is queued
        t0 = t_reset + n * self._wrench_period + self.lead
        finite = np.isfinite(profile.t)
        t_nodes, s_nodes = profile.t[finite], profile.s[finite]
        cell_v = np.diff(s_nodes) / np.diff(t_nodes)
        for i, speed in enumerate(cell_v):
            self._send(t0 + t_nodes[i], speed * d)
        self._send(t0 + t_nodes[-1], np.zeros(3))     # the end of the path: hold still
        self._delivered(len(cell_v) + 1)
        self._set_paused(False)
        baseline = trip = math.nan
        seen, done, contact_t, peak = 0, 0, math.nan, 0.0
        times, forces = [], []
        end = t0 + float(t_nodes[-1])
        deadline = time.monotonic() + self.timeout
        while time.monotonic() < deadline:
            with self._cond:
                self._cond.wait_for(lambda: len(self._wrenches) > seen, timeout=0.05)
                seen = len(self._wrenches)
                readings = self._wrenches[done:seen]
                now = self._wrenches[-1][0] if self._wrenches else t_reset
            if math.isnan(baseline):
                if seen < n:
                    continue
                # the guard's bias, in its arithmetic: a sum in reading order over n
                baseline = sum(f for _, f in readings[:n]) / n
                trip = baseline + p.contact_threshold
                if readings[n - 1][0] >= t0:
                    raise RuntimeError(f"the baseline's {n} wrenches ended at t = {readings[n - 1][0]} s, after "
                                       f"the profile's start {t0} s: puma_sim publishes slower than publish_rate")
            for k, (stamp, fz) in enumerate(readings, start=done):
                f = fz - baseline
                times.append(stamp - t0)
                forces.append(f)
                if math.isnan(contact_t) and k >= n and fz > trip:  # the reading that trips the guard
                    contact_t = stamp - t0
                if not math.isnan(contact_t):
                    peak = max(peak, f)
            done = seen
            if not math.isnan(contact_t):
                if now - t0 - contact_t >= p.hold_time:
                    break
            elif now > end + 0.2:
                break
        else:
            raise RuntimeError(f"trial: no end within {self.timeout} s (wrist_wrench stopped?)")
        self._set_paused(True)
        with self._lock:
            pos = list(self._positions)
        pt = np.array([ts - t0 for ts, _ in pos])
        px = np.array([(x - pos[0][1]) @ d for _, x in pos]) if pos else np.zeros(0)
        traces = dict(trace_time=np.array(times), trace_force=np.array(forces), trace_position_time=pt,
                      trace_position=px)
        if math.isnan(contact_t):
            return TrialRecord(False, math.nan, math.nan, 0.0, 0.0, False, **traces)
        s_c = float(np.interp(contact_t, t_nodes, s_nodes))
        ok = bool(contact_t <= p.tau_max and peak <= p.f_max)
        return TrialRecord(True, contact_t, s_c, float(profile.velocity_at(s_c)), peak, ok, **traces)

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


def measure_impacts(client: VelocityProfileClient, speeds: Sequence[float], repetitions: int, distance: float,
                    direction: Sequence[float] = (0.0, 0.0, -1.0), a_max: float = 1.0, fast: float = 0.25,
                    slow_margin: float = 0.01) -> np.ndarray:
    """Impacts through ROS for calibrating the impact model: for each speed (in turn,
    ``repetitions`` rounds) one trial of :func:`~puma_uncertainty.protocols.velocity_profile.impact_profile` (fast to
    ``distance - slow_margin``, then the constant speed into the surface ``distance`` [m] ahead
    along ``direction``).  Returns rows (speed [m/s], peak force [N], contact time [s]) of the
    trials with a contact (a trial without one is dropped)."""
    d = np.asarray(direction, dtype=float)
    out = []
    for _ in range(int(repetitions)):
        for v in speeds:
            profile = impact_profile(float(v), distance, a_max, fast=fast, slow_from=max(distance - slow_margin, 0.0))
            rec = client.trial(profile, d)
            if rec.contact:
                out.append((float(v), rec.peak_force, rec.contact_time))
    return np.array(out).reshape(-1, 3)
