"""Velocity-profile planning inside a ROS node: parameters, the plan service, the latched results.

``VelocityProfileServer(node)`` is composed into the ``planner`` node (or any node).  It
declares ``velocity_profile.*`` parameters (table below, validated on set), offers
``~/plan_velocity_profile`` (nav_msgs/srv/GetPlan) and publishes, after every successful plan:

* ``velocity_profile`` (trajectory_msgs/MultiDOFJointTrajectory, LATCHED): joint ``tool0``, one
  point per grid node: the tool's nominal pose (transform in ``frame_id``), its velocity (linear
  twist along the approach, base frame), ``time_from_start``;
* ``~/success_probability`` (std_msgs/Float64, LATCHED): the plan's Psi{S};
* ``~/success_map`` (sensor_msgs/Image, 32FC1, LATCHED): the map of Fig. 6
  (:mod:`puma_uncertainty.velocity_profile.success_map`): **rows = velocity bins** (row 0 = the
  lowest speed, uniform bins over [0, v_max]), **columns = position bins** (column 0 at the start,
  uniform over [0, path length] along the approach), each pixel Psi{S} in [0, 1];
  ``header.frame_id`` = ``"velocity_profile_map s:<s0>:<s1> v:<v0>:<v1>"``, the bin edges [m],
  [m/s] (``success_map.parse_frame_id`` reads it back).

Service request: ``start`` = the tool's start pose, ``goal`` = the nominal contact point; the
approach runs along the straight line from start to goal (its direction), and past the goal by
``overshoot_sigmas`` contact standard deviations so that a late contact is still met; the tool
keeps the start orientation.  The answer's poses are the grid nodes, each ``header.stamp`` = its
time from the start (not a wall-clock time) and ``header.frame_id`` = ``frame_id``.

Uncertainty: the obstacle position along the approach has variance
``sigma_w0^2 + sigma_w^2 * sensed_distance`` (``sensed_distance`` < 0: sensed from the start pose,
i.e. the start-goal distance); the robot's ``sigma_c`` [m] / ``sigma_m`` [m^(1/2)] come from
:meth:`update_sigmas` (the estimator's ``uncertainty/estimate``), initially from the parameters.
Impact model: ``F_peak = impact_gain * v + impact_offset`` (+ N(0, (impact_noise + impact_noise_slope v)^2)), by
default the one calibrated against puma_sim (``velocity_profile.impact.calibrate``; config/planner.yaml says how).

Bad input -- NaN poses, start == goal, a frame other than ``frame_id`` (an empty frame means
``frame_id``), limits that make no sense together (target force >= f_max) -- is answered with an
empty plan and a throttled warning naming the reason (also in :attr:`last_reason`); tau_max or
f_max <= 0 are refused when set (the old value stays).  When the best Psi{S} is ~0 (tau_max too
short, no safe speed) the plan is returned, Psi is published and the reason is logged.
"""
from __future__ import annotations

import queue
import threading
from collections.abc import Mapping
from typing import Any

import numpy as np
from geometry_msgs.msg import PoseStamped, Transform, Twist
from nav_msgs.srv import GetPlan
from rclpy.node import Node
from sensor_msgs.msg import Image
from std_msgs.msg import Float64
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint
from visualization_msgs.msg import MarkerArray

from puma_uncertainty.ros.conversions import (all_finite, array_to_quaternion, array_to_vector3, pose_to_arrays,
                                              to_duration)
from puma_uncertainty.ros.markers import velocity_profile_markers
from puma_uncertainty.ros.parameters import Param, ParameterTable
from puma_uncertainty.ros.qos import LATCHED
from puma_uncertainty.ros.raw_messages import stamp_parts
from puma_uncertainty.velocity_profile.impact import ImpactModel
from puma_uncertainty.velocity_profile.model import ApproachModel
from puma_uncertainty.velocity_profile.optimiser import plan_optimised
from puma_uncertainty.velocity_profile.planner import NEGLIGIBLE, PlanningProblem, ProfilePlan, plan_step_by_step
from puma_uncertainty.velocity_profile.success_map import SuccessMap, success_map

__all__ = ["PARAMS", "PREFIX", "VelocityProfileServer", "planning_problem"]

PREFIX = "velocity_profile."
METHODS = ("optimised", "step_by_step")


def _positive(value: Any) -> str | None:
    return None if value > 0 else f"{value!r}: must be > 0"


PARAMS = [
    Param(PREFIX + "tau_max", 6.0, "largest time from the start to the contact [s]", 0.0, 1e4, check=_positive),
    Param(PREFIX + "f_max", 20.0, "largest allowed peak contact force [N]", 0.0, 1e5, check=_positive),
    Param(PREFIX + "target_force", 5.0, "force held after the contact [N] (< f_max)", 0.0, 1e5),
    Param(PREFIX + "v_max", 0.25, "largest tool speed along the approach [m/s]", 1e-4, 10.0),
    Param(PREFIX + "a_max", 1.0, "largest tool acceleration along the approach [m/s^2]", 1e-3, 100.0),
    Param(PREFIX + "resolution", 1e-3, "position step of the plan [m]", 1e-5, 0.1),
    Param(PREFIX + "overshoot_sigmas", 5.0, "the path runs this many contact std devs past the goal [-]", 0.0, 20.0),
    Param(PREFIX + "sigma_w0", 0.01, "environment: std dev of the obstacle position where it was sensed [m]",
          0.0, 10.0),
    Param(PREFIX + "sigma_w", 0.0, "environment: noise growth [m^(1/2)], variance += sigma_w^2 per m", 0.0, 10.0),
    Param(PREFIX + "sensed_distance", -1.0, "distance from where the obstacle was sensed to the goal [m]; "
          "< 0: sensed from the start pose", -1.0, 100.0),
    Param(PREFIX + "sigma_c", 0.0, "robot: start-pose std dev [m] until an estimate arrives", 0.0, 1.0),
    Param(PREFIX + "sigma_m", 0.0, "robot: control noise [m^(1/2)] until an estimate arrives", 0.0, 1.0),
    # The impact model calibrated on puma_sim (how: nodes.parameter_files.COMMENTS, config/planner.yaml).
    Param(PREFIX + "impact_gain", 757.4, "impact model: peak force per impact speed [N s/m] (sqrt(k m_eff))",
          1e-6, 1e7),
    Param(PREFIX + "impact_offset", -0.07, "impact model: peak force at zero speed [N]", -1e4, 1e4),
    Param(PREFIX + "impact_noise", 0.0, "impact model: std dev of the peak force at zero speed [N]", 0.0, 1e4),
    Param(PREFIX + "impact_noise_slope", 38.8, "impact model: growth of that std dev with speed [N s/m]", 0.0, 1e7),
    Param(PREFIX + "method", "optimised", "planner: optimised (search with an upper bound) or step_by_step "
          "(the paper's rule)", choices=METHODS),
    Param(PREFIX + "frame_id", "base_link", "the frame of requests and plans"),
    Param(PREFIX + "map_columns", 200, "success map: position bins", 1, 4000),
    Param(PREFIX + "map_rows", 100, "success map: velocity bins", 1, 4000),
]


def planning_problem(v: Mapping[str, Any], distance: float, sigma_c: float, sigma_m: float) -> PlanningProblem:
    """The problem the planner solves for an approach of ``distance`` [m] with its parameter values
    ``v`` (:data:`PARAMS`) and the robot's ``sigma_c`` [m], ``sigma_m`` [m^(1/2)]; ValueError when
    inconsistent."""
    if v[PREFIX + "target_force"] >= v[PREFIX + "f_max"]:
        raise ValueError(f"target_force={v[PREFIX + 'target_force']!r} N must be below "
                         f"f_max={v[PREFIX + 'f_max']!r} N")
    sensed = float(v[PREFIX + "sensed_distance"])
    model = ApproachModel(distance, sigma_w0=float(v[PREFIX + "sigma_w0"]), sigma_w=float(v[PREFIX + "sigma_w"]),
                          sensed_distance=distance if sensed < 0 else sensed, sigma_c=sigma_c, sigma_m=sigma_m)
    impact = ImpactModel(float(v[PREFIX + "impact_gain"]), float(v[PREFIX + "impact_offset"]),
                         float(v[PREFIX + "impact_noise"]), float(v[PREFIX + "impact_noise_slope"]))
    return PlanningProblem(model, impact, tau_max=float(v[PREFIX + "tau_max"]), f_max=float(v[PREFIX + "f_max"]),
                           v_max=float(v[PREFIX + "v_max"]), a_max=float(v[PREFIX + "a_max"]),
                           resolution=float(v[PREFIX + "resolution"]),
                           overshoot_sigmas=float(v[PREFIX + "overshoot_sigmas"]))


def _poses(profile: Any, p0: np.ndarray, q0: np.ndarray, direction: np.ndarray, frame: str) -> list[PoseStamped]:
    """The answer's poses: every grid node along ``direction`` from ``p0`` at its planned time, the
    start orientation (fields set in plain floats: the message classes' constructors are the cost)."""
    positions = (p0[None, :] + profile.s[:, None] * direction[None, :]).tolist()
    qx, qy, qz, qw = (float(c) for c in q0)
    out = []
    for (x, y, z), t in zip(positions, profile.t.tolist()):
        msg = PoseStamped()
        msg.header.frame_id = frame
        msg.header.stamp.sec, msg.header.stamp.nanosec = stamp_parts(t)
        position, orientation = msg.pose.position, msg.pose.orientation
        position.x, position.y, position.z = x, y, z
        orientation.x, orientation.y, orientation.z, orientation.w = qx, qy, qz, qw
        out.append(msg)
    return out


class VelocityProfileServer:
    """See the module docstring.  ``update_sigmas(sigma_c, sigma_m)`` follows new estimates."""

    def __init__(self, node: Node) -> None:
        self._node = node
        self._lock = threading.Lock()
        self._table = ParameterTable(node, PARAMS)
        self._sigma_c = float(self._table[PREFIX + "sigma_c"])
        self._sigma_m = float(self._table[PREFIX + "sigma_m"])
        self.service = node.create_service(GetPlan, "~/plan_velocity_profile", self._plan)
        self.trajectory_pub = node.create_publisher(MultiDOFJointTrajectory, "velocity_profile", LATCHED)
        self.psi_pub = node.create_publisher(Float64, "~/success_probability", LATCHED)
        self.map_pub = node.create_publisher(Image, "~/success_map", LATCHED)
        self.marker_pub = node.create_publisher(MarkerArray, "velocity_profile/markers", LATCHED)
        self.last_plan: ProfilePlan | None = None
        self.last_map: SuccessMap | None = None
        self.last_reason = ""
        self._publishing: queue.Queue = queue.Queue()
        threading.Thread(target=self._publish_queued, name="velocity-profile-publish", daemon=True).start()

    # ---------------------------------------------------------------- configuration
    def update_sigmas(self, sigma_c: float, sigma_m: float) -> None:
        """New robot uncertainty (sigma_c std [m], sigma_m [m^(1/2)]); non-finite or negative refused."""
        if not all_finite(sigma_c, sigma_m) or sigma_c < 0 or sigma_m < 0:
            self._warn(f"update_sigmas(sigma_c={sigma_c!r}, sigma_m={sigma_m!r}): need finite values >= 0; "
                       "keeping the previous ones")
            return
        with self._lock:
            self._sigma_c, self._sigma_m = float(sigma_c), float(sigma_m)

    @property
    def sigmas(self) -> tuple[float, float]:
        with self._lock:
            return self._sigma_c, self._sigma_m

    def problem(self, distance: float) -> PlanningProblem:
        """The planning problem for an approach of ``distance`` [m]; ValueError when inconsistent."""
        return planning_problem(self._table.values, distance, *self.sigmas)

    def _warn(self, text: str) -> None:
        self._node.get_logger().warning(text, throttle_duration_sec=1.0)

    # ---------------------------------------------------------------- planning
    def plan(self, start: np.ndarray, goal: np.ndarray) -> ProfilePlan:
        """Plan the approach from ``start`` to ``goal`` (positions [m]); ValueError for bad input."""
        if not all_finite(start, goal):
            raise ValueError(f"start {np.asarray(start).tolist()} / goal {np.asarray(goal).tolist()}: not finite")
        distance = float(np.linalg.norm(np.asarray(goal) - np.asarray(start)))
        if distance < 1e-9:
            raise ValueError(f"start == goal ({np.asarray(start).tolist()}): no direction of approach")
        problem = self.problem(distance)
        method = self._table[PREFIX + "method"]
        plan = plan_optimised(problem) if method == "optimised" else plan_step_by_step(problem)
        plan.extras["problem"] = problem
        return plan

    def _frame_ok(self, frame: str) -> bool:
        return frame in ("", self._table[PREFIX + "frame_id"])

    def _plan(self, request: GetPlan.Request, response: GetPlan.Response) -> GetPlan.Response:
        frame = self._table[PREFIX + "frame_id"]
        response.plan.header.frame_id = frame
        response.plan.header.stamp = self._node.get_clock().now().to_msg()
        try:
            for name, pose in (("start", request.start), ("goal", request.goal)):
                if not self._frame_ok(pose.header.frame_id):
                    raise ValueError(f"{name} frame {pose.header.frame_id!r}: this planner uses {frame!r}")
            p0, q0 = pose_to_arrays(request.start.pose)
            p1, _ = pose_to_arrays(request.goal.pose)
            if not all_finite(q0) or np.linalg.norm(q0) < 1e-9:
                raise ValueError(f"start orientation {q0.tolist()}: not a finite quaternion")
            plan = self.plan(p0, p1)
            q0 = q0 / np.linalg.norm(q0)
        except ValueError as error:
            self.last_reason = f"no velocity profile: {error}"
            self._warn(self.last_reason)
            return response
        direction = (p1 - p0) / np.linalg.norm(p1 - p0)
        response.plan.poses = _poses(plan.profile, p0, q0, direction, frame)
        with self._lock:
            self.last_plan = plan
        self.last_reason = plan.reason
        if plan.success < NEGLIGIBLE:
            self._warn(f"velocity profile: Psi{{S}} = {plan.success:.2e} ~ 0: {plan.reason}")
        # the latched trajectory, markers, Psi{S} and map after the answer (its caller waits for nothing
        # else), in the order of the requests
        self._publishing.put((plan, p0, q0, direction))
        return response

    def _publish_queued(self) -> None:
        """The publications of the answered plans, one after the other (a daemon thread: a node that
        shuts down does not wait for them)."""
        while True:
            args = self._publishing.get()
            try:
                self._publish(*args)
            except Exception as error:  # noqa: BLE001 - the context may be gone; the next plan is published
                self._warn(f"velocity profile: not published: {error}")

    def _publish(self, plan: ProfilePlan, p0: np.ndarray, q0: np.ndarray, direction: np.ndarray) -> None:
        problem_frame = self._table[PREFIX + "frame_id"]
        prof = plan.profile
        traj = MultiDOFJointTrajectory()
        traj.header.frame_id = problem_frame
        traj.header.stamp = self._node.get_clock().now().to_msg()
        traj.joint_names = ["tool0"]
        rotation = array_to_quaternion(q0)
        for s, v, t in zip(prof.s, prof.v, prof.t):
            pt = MultiDOFJointTrajectoryPoint()
            pt.transforms = [Transform(translation=array_to_vector3(p0 + s * direction), rotation=rotation)]
            pt.velocities = [Twist(linear=array_to_vector3(v * direction))]
            pt.time_from_start = to_duration(float(t))
            traj.points.append(pt)
        self.trajectory_pub.publish(traj)
        contact = plan.extras["problem"].model.contact()
        self.marker_pub.publish(velocity_profile_markers(p0, direction, prof.s, prof.v, contact.mean, contact.std,
                                                         float(self._table[PREFIX + "v_max"]), traj.header))
        self.psi_pub.publish(Float64(data=float(plan.success)))
        smap = success_map(plan.extras["problem"], plan, columns=int(self._table[PREFIX + "map_columns"]),
                           rows=int(self._table[PREFIX + "map_rows"]))
        with self._lock:   # before its message: whoever received that finds it
            self.last_map = smap
        img = Image()
        img.header.stamp = traj.header.stamp
        img.header.frame_id = smap.frame_id_text
        img.height, img.width = smap.values.shape
        img.encoding = "32FC1"
        img.is_bigendian = 0
        img.step = 4 * img.width
        img.data = np.ascontiguousarray(smap.values, dtype="<f4").tobytes()
        self.map_pub.publish(img)
