"""Peg-in-hole planning inside a ROS node: parameters, the plan service, closed-loop directions.

``PegInHoleServer(node)`` is composed into the ``planner`` node (or any node).  It declares
``peg_in_hole.*`` parameters, offers ``~/plan_peg_in_hole`` (nav_msgs/srv/GetPlan) and turns
beliefs into direction commands:

* service: ``start`` = the current position estimate (x, y of the pose, in the plan's 2-D
  C-space), ``goal`` = a point on the goal edge (checked; its orientation is ignored).  The
  answer is the nominal waypoints A, B, ..., rest point, each pose oriented along the direction
  of the move that leaves it (the last along the held direction): a yaw quaternion.  The plan
  is ``peg_in_hole.planner``'s: ``executed`` (default, :func:`executed.plan_executed`: the whole
  plan's executed success probability) or ``eq8`` (the paper's per-step eq. 8, the reference).
* topics: ``peg_in_hole/belief`` (PoseWithCovarianceStamped: mean x, y and the xy covariance)
  -> one direction decision at N(mean, sigma_t^2 I) with sigma_t^2 the mean of the x and y
  variances (floored at 1e-12; executed: the first move of the plan re-planned from that belief)
  -> ``peg_in_hole/cmd_vel`` (TwistStamped, speed ``v`` along the chosen direction, frame of the
  belief, stamp of the belief) and ``peg_in_hole/success_probability`` (Float64, that decision's
  Psi: eq. 8's, or the re-planned plan's executed success probability).

Bad input (mu < 0, v or dt <= 0, a self-intersecting polygon, a goal off the obstacles, a
start inside an obstacle or outside the C-space bounds, NaN poses) is logged with its reason (throttled) and answered with an
empty plan, or no command; the node keeps running.  Parameters are validated on set, so a bad
``ros2 param set`` is refused with its reason and the old value stays.

Sigma convention (docs/ARCHITECTURE.md): ``sigma_c`` is the initial position std [m] of a plan
(the paper's sigma = 0.1), ``sigma_m`` [m^(1/2)] adds ``sigma_m^2 v dt`` per move
(the paper's sigma^m = 0.03 is sigma_m = sqrt(0.03)).
"""
from __future__ import annotations

import math
import threading
from typing import Any

import numpy as np
from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped, TwistStamped
from nav_msgs.msg import Path as PathMsg
from nav_msgs.srv import GetPlan
from rclpy.node import Node
from std_msgs.msg import Float64
from visualization_msgs.msg import MarkerArray

from puma_uncertainty.peg_in_hole import executed as ex
from puma_uncertainty.peg_in_hole import optimiser as op
from puma_uncertainty.peg_in_hole import paper_setting as ps
from puma_uncertainty.peg_in_hole.geometry import Scene
from puma_uncertainty.peg_in_hole.success import ESTIMATORS
from puma_uncertainty.peg_in_hole.trials import PegModel
from puma_uncertainty.ros.conversions import all_finite, array_to_quaternion, yaw_quaternion
from puma_uncertainty.ros.markers import peg_in_hole_markers
from puma_uncertainty.ros.parameters import Param, ParameterTable
from puma_uncertainty.ros.qos import COMMANDS, LATCHED

PREFIX = "peg_in_hole."
PLANNERS = ("executed", "eq8")


def _geometry_check(value: Any) -> str | None:
    try:
        load_geometry(str(value))
    except (ValueError, OSError) as error:  # OSError: e.g. a one-line string too long for a file name
        return f"{PREFIX}geometry: {error}"
    return None


def load_geometry(text: str) -> Scene:
    """A named built-in geometry (``notch``, ``pocket``), a YAML string, or a YAML file path."""
    if text in ps.CONFIGS:
        return ps.scene(text)
    return Scene.from_yaml(text)


PARAMS = (
    Param(PREFIX + "geometry", "notch", "obstacles + goal edge: a built-in name (notch, pocket), a YAML "
          "string or the path of a YAML file (see peg_in_hole/geometry.py)", check=_geometry_check),
    Param(PREFIX + "mu", ps.PAPER_MU, "friction coefficient mu [-] of the compliant contact", 0.0, 100.0),
    Param(PREFIX + "v", 1.0, "speed of every move [m/s] (the paper's v = 1)", 1e-9, 1e6),
    Param(PREFIX + "dt", 1.0, "duration of every move [s] (the paper's dt = 1)", 1e-9, 1e6),
    Param(PREFIX + "sigma_c", 0.1, "initial position std sigma_t [m] (the paper's sigma = 0.1)", 1e-9, 1e3),
    Param(PREFIX + "sigma_m", math.sqrt(0.03), "control noise [m^(1/2)]: variance sigma_m^2 v dt per move "
          "(the paper's sigma^m = 0.03 is sqrt(0.03) here)", 0.0, 1e3),
    Param(PREFIX + "n_samples", 10_000, "Monte-Carlo samples per direction decision", 10, 10_000_000),
    Param(PREFIX + "seed", 0, "seed of the common random numbers", 0, 2 ** 31 - 1),
    Param(PREFIX + "estimator", "ring", "Psi estimator (ring: the fast analytic-in-phi sampler; sampling: plain CRN sampler; paper: eq. 13; guarded: whole-guarded-move criterion)", choices=ESTIMATORS),
    Param(PREFIX + "n_grid", 72, "directions of the global grid over [-pi, pi)", 8, 3600),
    Param(PREFIX + "max_steps", 6, "moves of a plan at most", 1, 100),
    Param(PREFIX + "planner", "executed", "plan criterion (executed: the whole plan's executed success "
          "probability, optimised over the directions; eq8: the paper's per-step eq. 8, the reference)",
          choices=PLANNERS),
    Param(PREFIX + "executed_samples", 2000, "trials of the common-random-number estimate of a plan's "
          "executed success probability (planner executed)", 100, 1_000_000),
)


class PegInHoleServer:
    """See the module docstring.  ``update_sigmas(sigma_c, sigma_m)`` follows new estimates."""

    def __init__(self, node: Node) -> None:
        self._node = node
        self._lock = threading.Lock()
        self._table = ParameterTable(node, PARAMS, on_change=self._changed)
        self._scene = load_geometry(self._table[PREFIX + "geometry"])
        self._sigma_c = float(self._table[PREFIX + "sigma_c"])
        self._sigma_m = float(self._table[PREFIX + "sigma_m"])
        self.service = node.create_service(GetPlan, "~/plan_peg_in_hole", self._plan)
        self.cmd_pub = node.create_publisher(TwistStamped, "peg_in_hole/cmd_vel", COMMANDS)
        self.psi_pub = node.create_publisher(Float64, "peg_in_hole/success_probability", LATCHED)
        self.path_pub = node.create_publisher(PathMsg, "peg_in_hole/plan", LATCHED)
        self.marker_pub = node.create_publisher(MarkerArray, "peg_in_hole/markers", LATCHED)
        self.belief_sub = node.create_subscription(PoseWithCovarianceStamped, "peg_in_hole/belief",
                                                   self._belief, 10)
        self.last_decision: op.Decision | None = None

    # ---------------------------------------------------------------- configuration
    def _changed(self, name: str, value: Any) -> None:
        with self._lock:
            if name == PREFIX + "geometry":
                self._scene = load_geometry(str(value))
            elif name == PREFIX + "sigma_c":
                self._sigma_c = float(value)
            elif name == PREFIX + "sigma_m":
                self._sigma_m = float(value)

    def update_sigmas(self, sigma_c: float, sigma_m: float) -> None:
        """New uncertainty estimates (std [m], control noise [m^(1/2)]); bad values are refused."""
        if not all_finite(sigma_c, sigma_m) or sigma_c <= 0 or sigma_m < 0:
            self._warn(f"update_sigmas(sigma_c={sigma_c!r}, sigma_m={sigma_m!r}): need finite sigma_c > 0, "
                       "sigma_m >= 0; keeping the previous values")
            return
        with self._lock:
            self._sigma_c, self._sigma_m = float(sigma_c), float(sigma_m)

    @property
    def scene(self) -> Scene:
        return self._scene

    def model(self) -> PegModel:
        """The current model; ValueError if the parameters make no sense together."""
        v = self._table.values
        with self._lock:
            return PegModel(sigma_0=self._sigma_c, sigma_m=self._sigma_m, v=float(v[PREFIX + "v"]),
                            dt=float(v[PREFIX + "dt"]), mu=float(v[PREFIX + "mu"]))

    def _warn(self, text: str) -> None:
        self._node.get_logger().warning(text, throttle_duration_sec=1.0)

    # ---------------------------------------------------------------- plan service
    def plan(self, start: np.ndarray, goal: np.ndarray | None = None) -> op.Plan:
        """Plan from ``start``; ``goal`` (optional) must lie on the goal edge.  ValueError if bad."""
        scene = self._scene
        q = scene.check_free(start, "start")
        xmin, xmax, ymin, ymax = scene.bounds
        if not (xmin <= q[0] <= xmax and ymin <= q[1] <= ymax):  # far outside, the plan overflows to inf/NaN
            raise ValueError(f"start={q.tolist()}: outside the C-space bounds {list(scene.bounds)}")
        if goal is not None:
            g = np.asarray(goal, dtype=float).reshape(-1)[:2]
            if not all_finite(g):
                raise ValueError(f"goal={g.tolist()!r}: must be finite")
            tol = 1e-6 * max(1.0, scene.diameter)
            if not scene.on_goal(g[None], tol)[0]:
                raise ValueError(f"goal={g.tolist()}: not on the goal edge {scene.goal.tolist()}")
        return self._plan_from(q, None)

    def _plan_from(self, q: np.ndarray, sigma: float | None) -> op.Plan:
        """The selected planner's plan from ``q`` (initial std ``sigma``, default sigma_c)."""
        v = self._table.values
        scene, model = self._scene, self.model()
        plan = op.plan_path(scene, model, q, estimator=str(v[PREFIX + "estimator"]),
                            n_samples=int(v[PREFIX + "n_samples"]), seed=int(v[PREFIX + "seed"]),
                            max_steps=int(v[PREFIX + "max_steps"]), n_grid=int(v[PREFIX + "n_grid"]), sigma_0=sigma)
        if v[PREFIX + "planner"] == "eq8":
            return plan
        return ex.plan_executed(scene, model, q, sigma_0=sigma, n_samples=int(v[PREFIX + "executed_samples"]),
                                seed=int(v[PREFIX + "seed"]), n_grid=int(v[PREFIX + "n_grid"]),
                                max_steps=int(v[PREFIX + "max_steps"]), reference=plan)

    def _plan(self, request: GetPlan.Request, response: GetPlan.Response) -> GetPlan.Response:
        frame = request.start.header.frame_id or "map"
        response.plan.header.frame_id = frame
        response.plan.header.stamp = self._node.get_clock().now().to_msg()
        s, g = request.start.pose.position, request.goal.pose.position
        try:
            if not all_finite(s.x, s.y, s.z, g.x, g.y, g.z):
                raise ValueError(f"start=({s.x}, {s.y}) goal=({g.x}, {g.y}): poses must be finite")
            plan = self.plan(np.array([s.x, s.y]), np.array([g.x, g.y]))
        except ValueError as error:
            self._warn(f"plan_peg_in_hole refused: {error}")
            return response
        yaws = list(plan.directions) + [plan.directions[-1]] * (len(plan.waypoints) - len(plan.directions))
        for point, yaw in zip(plan.waypoints, yaws):
            pose = PoseStamped()
            pose.header = response.plan.header
            pose.pose.position.x, pose.pose.position.y = float(point[0]), float(point[1])
            pose.pose.orientation = array_to_quaternion(yaw_quaternion(float(yaw)))
            response.plan.poses.append(pose)
        self.path_pub.publish(response.plan)
        self.marker_pub.publish(peg_in_hole_markers(plan.waypoints, plan.sigmas, self._scene.goal,
                                                    response.plan.header))
        return response

    # ---------------------------------------------------------------- closed loop
    def decide(self, mean: np.ndarray, variance: float) -> op.Decision:
        """One direction decision at N(mean, variance I); ValueError if bad.  Planner eq8: the
        eq. 8 decision; executed: the first move of the executed-optimal plan re-planned from
        that belief (its Psi: the plan's estimated executed success probability)."""
        if not all_finite(mean, variance) or variance < 0:
            raise ValueError(f"belief mean={np.asarray(mean).tolist()} variance={variance!r}: must be finite, "
                             "variance >= 0")
        v = self._table.values
        q, sigma = np.asarray(mean, dtype=float), math.sqrt(max(variance, 1e-12))
        if v[PREFIX + "planner"] == "executed":
            plan = self._plan_from(self._scene.check_free(q, "belief mean"), sigma)
            return op.Decision(float(plan.directions[0]), plan.psi, plan.se, np.zeros(0), np.zeros(0), np.zeros(0))
        return op.decide(self._scene, self.model(), q, sigma,
                         estimator=str(v[PREFIX + "estimator"]), n_samples=int(v[PREFIX + "n_samples"]),
                         seed=int(v[PREFIX + "seed"]), n_grid=int(v[PREFIX + "n_grid"]))

    def _belief(self, msg: PoseWithCovarianceStamped) -> None:
        p = msg.pose.pose.position
        cov = np.asarray(msg.pose.covariance, dtype=float).reshape(6, 6)
        try:
            if not all_finite(p.x, p.y) or not all_finite(cov[0, 0], cov[1, 1]):
                raise ValueError(f"belief ({p.x}, {p.y}) cov ({cov[0, 0]}, {cov[1, 1]}): must be finite")
            d = self.decide(np.array([p.x, p.y]), 0.5 * (cov[0, 0] + cov[1, 1]))
        except ValueError as error:
            self._warn(f"peg_in_hole/belief ignored: {error}")
            return
        self.last_decision = d
        speed = float(self._table[PREFIX + "v"])
        out = TwistStamped()
        out.header = msg.header
        out.twist.linear.x = speed * math.cos(d.phi)
        out.twist.linear.y = speed * math.sin(d.phi)
        self.cmd_pub.publish(out)
        self.psi_pub.publish(Float64(data=float(d.psi)))
