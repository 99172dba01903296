"""Peg-in-hole trials in ``puma_sim`` through ROS (the thin client of protocols/peg_in_hole.py).

**The 2-D plan on the fixture.**  :class:`PlaneMap` maps the plan's C-space onto a horizontal
plane of the sim: ``xy = origin + scale q`` [m] (q in plan units; default (0.6, 0.25) + 0.05 q).
The fixture (``hole_polygon``, ``hole_position = origin``, ``hole_yaw = 0``) is the plan's single
obstacle shrunk by the tool's radius (``puma560.TOOL.radius`` = 10 mm, a mitred inward offset)
and scaled, so that the C-obstacle of the tool's axis is the plan's obstacle (exactly along edges
and at concave corners; convex corners are rounded with the tool radius, 0.2 plan units).  It is
extruded ``hole_height`` = 0.1 m up from the table top and the tool tip moves at
``tip_height`` = 0.05 m above the table: its side touches the walls, its tip clears the table,
and the wider F/T sensor above the tool clears the fixture's top, each by 5 cm (the control
noise also acts along z).  The model maps as lengths do: ``sigma_0 -> scale sigma_0`` [m],
``v -> scale v`` [m/s], ``dt`` unchanged, and ``sigma_m -> sqrt(scale) sigma_m`` [m^(1/2)]
(variance per metre of path: ``(sqrt(s) sigma_m)^2 (s L) = s^2 sigma_m^2 L``).

**Strategy: the plan's directions, open loop.**  The planner's plan (``~/plan_peg_in_hole``
from the nominal start A) is executed as its direction sequence, each direction at ``v`` for
``dt``, the last one held for ``hold_moves`` more moves, as future-stamped ``cmd_vel``: exactly
the strategy whose success :func:`~puma_uncertainty.peg_in_hole.optimiser.predict_plan_success`
computes, so the predicted Psi refers to what runs.  Why not the closed loop (the planner's
``peg_in_hole/cmd_vel`` from a ``peg_in_hole/belief`` made of ``tool_pose``): its success is a
different number (each decision sees the sensor's sigma_c, 0.004 plan units, not the plan's
open-loop sigma_t), no cheap prediction of it exists to compare with, and a decision per move
would tie the simulation clock to the client's wall clock instead of the timing contract.

**A trial.**  Pause the sim, ``~/reset`` (its answer gives the sim time t_r), draw the start
offset from N(0, sigma_0^2 I) with the client's seeded RNG (the paper's start drawn from
N(q_t, sigma_t^2)), queue a ``joint_trajectory`` (IK, tool pointing down) through a point
12 cm above the start to the start, ``settle`` s to come to rest there (the arm lags the
linear joint-space path by up to ~0.1 s: 0.1 s left 2 of 300 starts more than 1 mm off, 0.2 s
none more than 1 um), then the moves' ``cmd_vel`` (each re-sent every
``resend`` s of sim time, shorter than ``cmd_vel_timeout``), all stamped after t_r; resume.  The
trial ends at the first *stick*, the guarded move's termination predicate of the 2-D model:
the ground-truth tool axis stays within ``stuck_eps`` plan units for ``stuck_window`` s of sim
time; or after the last move.  It **succeeds when it ended stuck on the goal edge** (within
``goal_tol`` plan units of it, judged from ``ground_truth/tool_pose`` mapped back to the plan).
What follows the first stick is dropped (``cmd_vel`` stamped zero clears the queue).  The
client sets puma_sim's parameters (compliant, the plan's mu, sigma_m, the fixture, no
environment noise) and the planner's (geometry, mu, v, dt, sigma_c = sigma_0, sigma_m), and
restores puma_sim's at the end.
Any real_time_factor works (0 = as fast as possible): nothing depends on the client's timing, and
puma_sim's ``seed`` is set per trial (from the client's seed and the trial's index; restored at
the end), so a run is reproducible whatever the latencies.
"""
from __future__ import annotations

import json
import math
import threading
import time
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from puma_uncertainty.peg_in_hole.geometry import Scene
from puma_uncertainty.peg_in_hole.trials import PegModel
from puma_uncertainty.robot import puma560
from puma_uncertainty.ros.sim_answers import answer_time

__all__ = ["PlaneMap", "SimTrials", "TrialRecord", "PegInHoleSimClient", "run_sim_trials", "run_trials",
           "binomial_agreement"]

TOOL_DOWN = np.diag([-1.0, 1.0, -1.0])
"""tool0 pointing straight down (base frame), as puma_sim's home."""
AGREEMENT_ALPHA = 0.0027
"""Two-sided level of "within 3 standard errors"."""


@dataclass(frozen=True)
class PlaneMap:
    """Plan units <-> the fixture plane [m]; see the module docstring."""

    origin: tuple[float, float] = (0.6, 0.25)
    scale: float = 0.05
    tool_radius: float = puma560.TOOL.radius
    table_height: float = 0.3679
    hole_height: float = 0.1
    tip_height: float = 0.05

    def __post_init__(self) -> None:
        if not (math.isfinite(self.scale) and self.scale > 0):
            raise ValueError(f"scale={self.scale!r}: must be > 0")
        if not (math.isfinite(self.tool_radius) and self.tool_radius >= 0):
            raise ValueError(f"tool_radius={self.tool_radius!r}: must be >= 0")
        if not (0 < self.tip_height < self.hole_height):
            raise ValueError(f"tip_height={self.tip_height!r}: must lie in (0, hole_height={self.hole_height!r})")

    @property
    def z(self) -> float:
        """Height of the tool tip during the task [m]."""
        return self.table_height + self.tip_height

    def to_sim(self, q: np.ndarray) -> np.ndarray:
        return np.asarray(self.origin) + self.scale * np.asarray(q, dtype=float)

    def to_plan(self, xy: np.ndarray) -> np.ndarray:
        return (np.asarray(xy, dtype=float)[..., :2] - np.asarray(self.origin)) / self.scale

    def sim_model(self, model: PegModel) -> dict[str, float]:
        return {"sigma_0": self.scale * model.sigma_0, "sigma_m": math.sqrt(self.scale) * model.sigma_m,
                "v": self.scale * model.v, "dt": model.dt}

    def fixture_polygon(self, scene: Scene) -> list[float]:
        """``hole_polygon`` (x0, y0, x1, y1, ... [m], in the frame at ``origin``) of the single obstacle."""
        if len(scene.obstacles) != 1:
            raise ValueError(f"geometry {scene.name!r}: the sim's fixture is one polygon, got {len(scene.obstacles)}")
        v = scene.obstacles[0].vertices
        if self.tool_radius > 0:
            from shapely.geometry import Polygon as ShapelyPolygon

            shrunk = ShapelyPolygon(v).buffer(-self.tool_radius / self.scale, join_style="mitre")
            if shrunk.is_empty or shrunk.geom_type != "Polygon":
                raise ValueError(f"tool_radius={self.tool_radius}: the fixture vanishes or splits when shrunk")
            v = np.asarray(shrunk.exterior.coords)[:-1]
        return [float(c) for c in (self.scale * v).ravel()]

    def sim_parameters(self, scene: Scene, model: PegModel) -> dict[str, Any]:
        """puma_sim parameters of the task (the fixture at the next ~/reset, the rest at once).

        The fixtures stay where they are put (no environment noise): the 2-D model's uncertainty
        is the start's and the control's only, and a fixture scattered by another step's sigma_w0
        (1 cm in the suite's velocity-profile world, 0.2 plan units) is a task it does not plan for.
        """
        return {"compliant": True, "friction_coefficient": float(model.mu),
                "sigma_m": float(self.sim_model(model)["sigma_m"]), "table_height": float(self.table_height),
                "sigma_w0": 0.0, "sigma_w": 0.0, "sigma_w_slope": 0.0,
                "hole_enabled": True, "hole_polygon": self.fixture_polygon(scene),
                "hole_position": [float(c) for c in self.origin], "hole_height": float(self.hole_height),
                "hole_yaw": 0.0}


@dataclass
class TrialRecord:
    """One pybullet trial (plan units unless ``_sim``: metres, base frame; times: sim s after the first move)."""

    index: int
    start: list[float]            # drawn start q_0 ~ N(A, sigma_0^2 I)
    start_sim: list[float]        # where the tool was at the first move [m] (x, y, z)
    final: list[float]            # where the trial ended
    final_sim: list[float]
    stuck: bool                   # ended by sticking (else: all moves done, still moving)
    success: bool                 # stuck on the goal edge
    end_time: float
    moves: int                    # moves begun before the end
    start_in_obstacle: bool = False


@dataclass
class SimTrials:
    """N trials of one plan in puma_sim against the plan's predicted success (Monte Carlo, 2-D model)."""

    successes: int
    trials: int
    finals: list[list[float]]
    records: list[TrialRecord] = field(default_factory=list)
    predicted: float = float("nan")
    predicted_se: float = float("nan")
    directions: list[float] = field(default_factory=list)
    waypoints: list[list[float]] = field(default_factory=list)

    @property
    def rate(self) -> float:
        return self.successes / self.trials if self.trials else float("nan")

    @property
    def se(self) -> float:
        p = self.rate
        return math.sqrt(max(p * (1 - p), 1.0 / self.trials) / self.trials)

    @property
    def p_value(self) -> float:
        """Exact two-sided binomial test of the successes against ``predicted``."""
        return binomial_agreement(self.successes, self.trials, self.predicted)

    @property
    def agrees(self) -> bool:
        """Within 3 standard errors: the exact binomial test's p-value above 0.0027."""
        return self.p_value > AGREEMENT_ALPHA

    def as_dict(self) -> dict[str, Any]:
        return {"successes": self.successes, "trials": self.trials, "rate": self.rate, "se": self.se,
                "predicted": self.predicted, "predicted_se": self.predicted_se, "p_value": self.p_value,
                "agrees": self.agrees, "directions": self.directions, "waypoints": self.waypoints,
                "finals": self.finals, "records": [asdict(r) for r in self.records]}


def binomial_agreement(successes: int, trials: int, p: float) -> float:
    """p-value of the exact two-sided binomial test of ``successes`` / ``trials`` against ``p``."""
    from scipy.stats import binomtest

    if trials < 1 or not (0.0 <= p <= 1.0):
        return float("nan")
    return float(binomtest(int(successes), int(trials), float(p)).pvalue)


class PegInHoleSimClient:
    """Drives the trials through ROS on ``node`` (spun by the caller's executor in another thread)."""

    def __init__(self, node: Any, plane: PlaneMap | None = None, sim: str = "/puma_sim", planner: str = "/planner",
                 hold_moves: int = 10, stuck_window: float = 0.2, stuck_eps: float = 0.01, goal_tol: float = 0.05,
                 lead: float = 0.2, approach_time: float = 1.0, settle: float = 0.25, resend: float = 0.25,
                 timeout: float = 60.0) -> None:
        from geometry_msgs.msg import PoseStamped, TwistStamped
        from nav_msgs.srv import GetPlan
        from rcl_interfaces.srv import GetParameters, SetParameters
        from std_srvs.srv import SetBool, Trigger
        from trajectory_msgs.msg import JointTrajectory

        from puma_uncertainty.ros.draining import create_draining_subscription
        from puma_uncertainty.ros.qos import COMMANDS, SENSOR_STREAM

        self.node, self.plane = node, plane or PlaneMap()
        self.hold_moves, self.stuck_window, self.stuck_eps = int(hold_moves), float(stuck_window), float(stuck_eps)
        self.goal_tol, self.lead, self.approach_time = float(goal_tol), float(lead), float(approach_time)
        self.settle, self.resend, self.timeout = float(settle), float(resend), float(timeout)
        self._sim, self._planner = sim, planner
        self._lock = threading.Lock()
        self._poses: list[tuple[float, float, float, float]] = []
        self._cmd = node.create_publisher(TwistStamped, "cmd_vel", COMMANDS)
        self._traj = node.create_publisher(JointTrajectory, "joint_trajectory", COMMANDS)
        self._sub = create_draining_subscription(node, PoseStamped, "ground_truth/tool_pose", self._on_pose,
                                                 SENSOR_STREAM)
        self._reset_cli = node.create_client(Trigger, f"{sim}/reset")
        self._pause_cli = node.create_client(SetBool, f"{sim}/set_paused")
        self._sim_set = node.create_client(SetParameters, f"{sim}/set_parameters")
        self._sim_get = node.create_client(GetParameters, f"{sim}/get_parameters")
        self._planner_set = node.create_client(SetParameters, f"{planner}/set_parameters")
        self._plan_cli = node.create_client(GetPlan, f"{planner}/plan_peg_in_hole")

    # ---------------------------------------------------------------- plumbing
    def _on_pose(self, msg: Any) -> None:
        p, st = msg.pose.position, msg.header.stamp
        with self._lock:
            self._poses.append((st.sec + 1e-9 * st.nanosec, p.x, p.y, p.z))

    def _call(self, client: Any, request: Any) -> Any:
        from puma_uncertainty.ros.service_call import call_service

        return call_service(client, request, self.timeout)

    def _set(self, client: Any, values: dict[str, Any]) -> None:
        from puma_uncertainty.ros.parameter_client import refusals, set_parameters_request

        refused = refusals(values, self._call(client, set_parameters_request(values)))
        if refused:
            raise RuntimeError(f"{client.srv_name} refused {refused}")

    def _get_sim(self, names: list[str]) -> dict[str, Any]:
        from rcl_interfaces.srv import GetParameters
        from rclpy.parameter import parameter_value_to_python

        result = self._call(self._sim_get, GetParameters.Request(names=names))
        return {n: parameter_value_to_python(v) for n, v in zip(names, result.values)}

    def _pause(self, paused: bool) -> None:
        from std_srvs.srv import SetBool

        result = self._call(self._pause_cli, SetBool.Request(data=paused))
        if not result.success:
            raise RuntimeError(f"{self._sim}/set_paused({paused}): {result.message}")

    def _send(self, vxy: tuple[float, float], stamp: float) -> None:
        from geometry_msgs.msg import TwistStamped

        from puma_uncertainty.ros.conversions import to_time

        m = TwistStamped()
        m.header.frame_id = "base_link"
        m.header.stamp = to_time(stamp)
        m.twist.linear.x, m.twist.linear.y = float(vxy[0]), float(vxy[1])
        self._cmd.publish(m)

    # ---------------------------------------------------------------- the experiment
    def configure(self, scene: Scene, model: PegModel) -> dict[str, Any]:
        """Set puma_sim's and the planner's parameters for the task; returns puma_sim's old values."""
        sim_values = self.plane.sim_parameters(scene, model)
        old = self._get_sim(list(sim_values) + ["seed"])
        self._set(self._sim_set, sim_values)
        self._set(self._planner_set, {
            "peg_in_hole.geometry": json.dumps(scene.to_config()), "peg_in_hole.mu": float(model.mu),
            "peg_in_hole.v": float(model.v), "peg_in_hole.dt": float(model.dt),
            "peg_in_hole.sigma_c": float(max(model.sigma_0, 1e-9)), "peg_in_hole.sigma_m": float(model.sigma_m)})
        return old

    def restore(self, old: dict[str, Any]) -> None:
        if old:
            self._set(self._sim_set, old)

    def plan(self, scene: Scene) -> tuple[np.ndarray, np.ndarray]:
        """(waypoints (k+1, 2), directions (k,)) of the planner's plan from ``scene.start``."""
        from nav_msgs.srv import GetPlan

        req = GetPlan.Request()
        req.start.pose.position.x, req.start.pose.position.y = (float(c) for c in scene.start)
        req.goal.pose.position.x, req.goal.pose.position.y = (float(c) for c in scene.goal_midpoint)
        poses = self._call(self._plan_cli, req).plan.poses
        if len(poses) < 2:
            raise RuntimeError("the planner returned an empty plan (see its log)")
        waypoints = np.array([[p.pose.position.x, p.pose.position.y] for p in poses])
        directions = np.array([2 * math.atan2(p.pose.orientation.z, p.pose.orientation.w) for p in poses[:-1]])
        return waypoints, directions

    def run(self, scene: Scene, model: PegModel, n_trials: int = 30, seed: int = 0, n_predict: int = 20_000,
            progress: Any = None) -> SimTrials:
        """Plan, predict and run ``n_trials`` trials (module docstring); ``progress(record)`` after each."""
        from puma_uncertainty.peg_in_hole import optimiser as op
        from puma_uncertainty.ros.matching import wait_for_subscribers

        if scene.start is None:
            raise ValueError(f"geometry {scene.name!r}: needs a start")
        if n_trials < 1:
            raise ValueError(f"n_trials={n_trials!r}: must be >= 1")
        old = self.configure(scene, model)
        try:
            waypoints, directions = self.plan(scene)
            wait_for_subscribers(self.node, (self._cmd, self._traj))  # the recorder gets every command
            pred = op.predict_plan_success(scene, model, directions, n=n_predict, seed=seed + 1,
                                           hold_moves=self.hold_moves, start=scene.start)
            rng = np.random.default_rng(seed)
            records = []
            for i in range(n_trials):
                q0 = scene.start + model.sigma_0 * rng.standard_normal(2)
                # the sim's noise streams restarted per trial: a trial's noise does not depend on
                # how long the sim ran on after the previous one ended (the client's latency)
                self._set(self._sim_set, {"seed": int((1_000_003 * seed + 7919 * i + 1) % (2 ** 31 - 1))})
                records.append(self.trial(i, scene, model, q0, directions))
                if progress is not None:
                    progress(records[-1])
        finally:
            try:
                self._pause(False)
            finally:
                self.restore(old)
        wins = sum(r.success for r in records)
        return SimTrials(wins, len(records), [r.final for r in records], records, pred.rate, pred.se,
                         directions.tolist(), waypoints.tolist())

    def trial(self, index: int, scene: Scene, model: PegModel, q0: np.ndarray, directions: np.ndarray) -> TrialRecord:
        """One trial from the drawn start ``q0`` (plan units); see the module docstring."""
        from std_srvs.srv import Trigger
        from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

        from puma_uncertainty.robot.kinematics import inverse_kinematics
        from puma_uncertainty.ros.conversions import to_time
        from puma_uncertainty.sim.simulation import HOME, JOINT_NAMES

        plane, sim_model = self.plane, self.plane.sim_model(model)
        if bool(scene.inside(q0[None])[0]):  # the 2-D model counts it a failure without moving
            return TrialRecord(index, q0.tolist(), [], q0.tolist(), [], False, False, 0.0, 0, True)
        xy = plane.to_sim(q0)
        p_start = np.array([xy[0], xy[1], plane.z])
        q_start = inverse_kinematics(p_start, TOOL_DOWN, q0=np.array(HOME), restarts=0)
        q_via = inverse_kinematics(p_start + np.array([0.0, 0.0, 0.12]), TOOL_DOWN, q0=np.array(HOME), restarts=0)
        if not (q_start.success and q_via.success):
            raise RuntimeError(f"start {p_start.round(4).tolist()} m not reachable with the tool pointing down")
        self._pause(True)
        result = self._call(self._reset_cli, Trigger.Request())
        t_r = answer_time(result.message)
        if not result.success or t_r is None:
            raise RuntimeError(f"{self._sim}/reset failed: {result.message}")
        with self._lock:
            self._poses = []
        traj = JointTrajectory(joint_names=list(JOINT_NAMES))
        traj.header.stamp = to_time(t_r + self.lead)
        traj.points = [JointTrajectoryPoint(positions=[float(x) for x in q.q], time_from_start=to_time(t))
                       for q, t in ((q_via, 0.6 * self.approach_time), (q_start, self.approach_time))]
        self._traj.publish(traj)
        t0 = t_r + self.lead + self.approach_time + self.settle
        schedule = list(directions) + [directions[-1]] * self.hold_moves
        v, dt = sim_model["v"], model.dt
        per_move = max(1, math.ceil(dt / self.resend - 1e-9))
        for k, phi in enumerate(schedule):
            for j in range(per_move):
                self._send((v * math.cos(phi), v * math.sin(phi)), t0 + k * dt + j * dt / per_move)
        t_end = t0 + len(schedule) * dt
        self._send((0.0, 0.0), t_end)
        self._pause(False)
        stuck, end = self._watch(t0, t_end)
        self._send((0.0, 0.0), 0.0)  # now: drop what is still queued
        t_s, x, y, z = end
        first = self._last_until(t0)
        if first is None or np.hypot(first[1] - p_start[0], first[2] - p_start[1]) > 1e-3:
            raise RuntimeError(f"trial {index}: the tool was not at the start {p_start.round(4).tolist()} m when the "
                               f"moves began (got {None if first is None else np.round(first[1:], 4).tolist()}): "
                               "commands arrived late, or the approach had not settled?")
        q_end = plane.to_plan(np.array([x, y]))
        success = stuck and bool(scene.on_goal(q_end[None], self.goal_tol)[0])
        moves = min(len(schedule), int((t_s - t0) // dt) + 1)
        return TrialRecord(index, q0.tolist(), list(first[1:]), q_end.tolist(), [x, y, z], stuck, success,
                           t_s - t0, moves)

    def _last_until(self, t0: float) -> tuple[float, float, float, float] | None:
        """The last pose stamped at or before ``t0``: where the tool was when the moves began (the
        next one may lie up to a publishing period into the first move)."""
        with self._lock:
            return next((pose for pose in reversed(self._poses) if pose[0] <= t0 + 1e-9), None)

    def _watch(self, t0: float, t_end: float) -> tuple[bool, tuple[float, float, float, float]]:
        """Wait for the first stick after t0 (or t_end + window): (stuck, the pose that ended it)."""
        window, eps = self.stuck_window, self.stuck_eps * self.plane.scale
        seen = 0
        deadline = time.monotonic() + self.timeout
        while True:
            with self._lock:
                poses = [p for p in self._poses[seen:] if p[0] >= t0]
                new = len(self._poses)
            for k, pose in enumerate(poses):
                # the window ending at this pose: every pose within it stays within eps of it
                start = pose[0] - window
                if start < t0 - 1e-9:
                    continue
                with self._lock:
                    inside = [p for p in self._poses if start - 1e-9 <= p[0] <= pose[0]]
                covered = inside and inside[0][0] <= start + 0.05 * window + 1e-9
                if covered and all(math.hypot(p[1] - pose[1], p[2] - pose[2]) <= eps for p in inside):
                    return True, pose
                if pose[0] >= t_end + window:
                    return False, pose
            seen = new
            if time.monotonic() > deadline:
                raise RuntimeError(f"no ground_truth/tool_pose up to sim time {t_end:.2f} s within {self.timeout:.0f} s")
            time.sleep(0.005)

    def close(self) -> None:
        for thing in (self._sub,):
            self.node.destroy_subscription(thing)
        for pub in (self._cmd, self._traj):
            self.node.destroy_publisher(pub)
        for cli in (self._reset_cli, self._pause_cli, self._sim_set, self._sim_get, self._planner_set, self._plan_cli):
            self.node.destroy_client(cli)


def run_sim_trials(node: Any, scene: Scene, model: PegModel, n_trials: int = 30, seed: int = 0,
                   plane: PlaneMap | None = None, n_predict: int = 20_000, progress: Any = None,
                   **client_options: Any) -> SimTrials:
    """The suite's entry: ``n_trials`` pybullet trials through ROS on ``node`` (spun by the caller
    in another thread; puma_sim and planner running), with the plan's predicted success.

    Returns :class:`SimTrials`: ``records`` (one :class:`TrialRecord` per trial), ``successes``,
    ``trials``, ``rate``, ``predicted`` (+ ``predicted_se``), ``p_value`` / ``agrees`` (exact
    binomial test at 3 standard errors), ``directions``, ``waypoints``; ``as_dict()`` for JSON.
    """
    client = PegInHoleSimClient(node, plane, **client_options)
    try:
        return client.run(scene, model, n_trials, seed, n_predict, progress)
    finally:
        client.close()


def run_trials(scene: Scene, model: PegModel, n_trials: int = 30, plane: PlaneMap | None = None, seed: int = 0,
               **options: Any) -> SimTrials:
    """:func:`run_sim_trials` on a node of its own (rclpy's default context, initialised if needed)."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from puma_uncertainty.ros.spinning import spin_in_thread

    owns = not rclpy.ok()
    if owns:
        from puma_uncertainty.ros.dds import apply_dds_profile

        apply_dds_profile()
        rclpy.init()
    node = rclpy.create_node(f"peg_in_hole_client_{int(time.time() * 1e3) % 100000}")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    thread = spin_in_thread(executor)
    try:
        return run_sim_trials(node, scene, model, n_trials, seed, plane, **options)
    finally:
        executor.shutdown(timeout_sec=5.0)
        thread.join(timeout=10.0)
        node.destroy_node()
        if owns:
            rclpy.try_shutdown()
