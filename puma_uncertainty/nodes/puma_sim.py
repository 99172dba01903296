"""``puma_sim``: the simulated PUMA-560 (``sim.simulation.PumaSimulation``) behind ROS 2 topics.

Any arm: the read-only ``robot`` parameter names it (``puma560``, the default; an arm of the
example-robot-data package: ``ur5``, ``ur10``, ``panda``; or a path to a URDF), ``base_link``,
``flange_link``, ``tool_link`` and ``sensor_joint`` override its frames (``robot.arms.resolve_arm``).
The arm-dependent defaults follow the arm: ``home`` (its tool-down home), ``sensed_point`` (its home
tool tip) and the fixtures (the PUMA's world moved with the home tool tip,
``sim.fixtures.world_layout``; for a URDF path they are disabled by default).  config/puma_sim.yaml
holds the PUMA's values: with another robot, leave those out of the parameter file.  A robot, link
or joint that does not exist, or a fixture inside the arm at home, stops the node at start-up with
the reason (exit status 1).  ``joint_states`` carry the arm's joint names, ``wrist_wrench`` the
sensor link's frame.

Publishes (relative names, REP 103 units): ``joint_states`` (measured), ``wrist_wrench``
(measured, frame ``ft_sensor``), ``tool_pose`` (measured, PoseWithCovarianceStamped, frame
``base_link``), ``ground_truth/joint_states``, ``ground_truth/tool_pose`` (PoseStamped),
``ground_truth/wrist_wrench``, ``/clock``, and ``~/status`` (DiagnosticArray, latched: the state as
typed key values, ``protocols.simulator.SimStatus``; on each reset, pause, guard trip and, while
paused, each arrival of commands).  Subscribes ``cmd_vel`` (TwistStamped, tool
velocity in the base frame) and ``joint_trajectory`` (JointTrajectory).  Services ``~/reset``
(Trigger) and ``~/set_paused`` (SetBool).  Parameters: config/puma_sim.yaml.

Threads: the executor (run_node) serves callbacks, a simulation thread steps the physics,
publishes and paces (real time x ``real_time_factor``, or as fast as possible when it is 0).
Callbacks only validate and hand over; the simulation thread applies commands, parameter
changes, resets and pauses between batches of physics steps, so pybullet is only ever touched
from that thread.  Timing contract (docs/ARCHITECTURE.md): a command stamped in the simulation's
future takes effect at that simulation time (rounded up to the next control step), stamp zero
means now and drops the queued commands; a ``cmd_vel`` stays in force until the next one or
``cmd_vel_timeout`` after its own stamp.

Bad input (non-finite values, a frame other than ``base_frame``, unknown joint names, mismatched
lengths, positions outside the joint limits, non-increasing times) is rejected with a throttled
warning that gives the reason, and the arm holds still; speeds above the limits are scaled down
to them with a warning.
"""
from __future__ import annotations

import array
import collections
import math
import sys
import threading
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped, TwistStamped, WrenchStamped
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Header, String
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import MarkerArray

from puma_uncertainty.ros.conversions import to_seconds, to_time
from puma_uncertainty.ros.draining import create_draining_subscription
from puma_uncertainty.ros.node_main import run_node
from puma_uncertainty.ros.parameters import Param, ParameterTable
from puma_uncertainty.ros.markers import fixture_markers
from puma_uncertainty.ros.qos import COMMANDS, LATCHED, SENSOR_STREAM
from puma_uncertainty.ros.raw_messages import RawMessage, stamp_parts
from puma_uncertainty.ros.robot_description import robot_description
from puma_uncertainty.sim.config import sim_config_from
from puma_uncertainty.sim.parameters import (ARM_PARAMS, AT_RESET, SIM_FIELDS, arm_parameter_table, parameter_table,
                                             resolve_robot)
from puma_uncertainty.sim.simulation import PumaSimulation
from puma_uncertainty.transport.stepping import SimStepper, Tick, arm_overlaps

__all__ = ["PumaSim", "arm_parameter_table", "main", "parameter_table", "resolve_robot"]


class PumaSim(Node):
    """The ``puma_sim`` node (module docstring).  ``close()`` stops the simulation thread."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("puma_sim", **kwargs)
        self._declared = False
        # The arm first: the other parameters' defaults (home, fixtures) are the arm's.
        arm_values = ParameterTable(self, arm_parameter_table()).values
        self.spec = resolve_robot(arm_values)
        table = parameter_table(self.spec)[len(ARM_PARAMS):]
        rows = [Param(r.name, r.default, r.description, r.low, r.high, r.choices, r.read_only,
                      self._cross_check(r), r.dynamic_typing) for r in table]
        self.params = ParameterTable(self, rows, on_change=self._on_param)
        self.params.values.update(arm_values)
        self._declared = True
        self.sim = PumaSimulation(sim_config_from(self.params.values, self.spec))
        overlaps = arm_overlaps(self.sim)
        if overlaps:
            self.sim.close()
            fixture, link = overlaps[0]
            raise ValueError(f"fixture {fixture!r} intersects link {link!r} of {self.spec.name} at home: move it "
                             f"({fixture}_position, table_height) or disable it ({fixture}_enabled:=false)")
        self.rejections: collections.deque[str] = collections.deque(maxlen=100)
        self._inbox: collections.deque[tuple] = collections.deque()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._paused = bool(self.params["start_paused"])
        self._base_frame = str(self.params["base_frame"])
        self.stepper = SimStepper(self.sim, lambda values: sim_config_from(values, self.spec),
                                  set(SIM_FIELDS) - set(AT_RESET), self._rate_values())
        # publishers
        self.pub_joint_states = self.create_publisher(JointState, "joint_states", SENSOR_STREAM)
        self.pub_wrench = self.create_publisher(WrenchStamped, "wrist_wrench", SENSOR_STREAM)
        self.pub_tool_pose = self.create_publisher(PoseWithCovarianceStamped, "tool_pose", SENSOR_STREAM)
        self.pub_true_joint_states = self.create_publisher(JointState, "ground_truth/joint_states", SENSOR_STREAM)
        self.pub_true_tool_pose = self.create_publisher(PoseStamped, "ground_truth/tool_pose", SENSOR_STREAM)
        self.pub_true_wrench = self.create_publisher(WrenchStamped, "ground_truth/wrist_wrench", SENSOR_STREAM)
        self.pub_clock = self.create_publisher(Clock, "/clock", QoSProfile(depth=10,
                                                                            reliability=ReliabilityPolicy.RELIABLE))
        # what RViz / Foxglove draw: the arm's URDF and the fixtures as drawn at the last reset (latched)
        self.pub_robot_description = self.create_publisher(String, "robot_description", LATCHED)
        self.pub_robot_description.publish(String(data=robot_description(self.spec, self._base_frame)))
        self.pub_fixture_markers = self.create_publisher(MarkerArray, "fixture_markers", LATCHED)
        self._publish_fixture_markers()
        # a queued plan arrives as a burst: taken in one callback (ros.draining)
        create_draining_subscription(self, TwistStamped, "cmd_vel", self._on_cmd_vel, COMMANDS)
        create_draining_subscription(self, JointTrajectory, "joint_trajectory", self._on_trajectory, COMMANDS)
        self.create_service(Trigger, "~/reset", self._on_reset)
        self.create_service(SetBool, "~/set_paused", self._on_set_paused)
        # the state as data (sim time, paused, queue, resets, guard), published when it changes
        self.pub_status = self.create_publisher(DiagnosticArray, "~/status", LATCHED)
        self._build_messages()
        self.steps_done = 0
        self._logged_trip: tuple[float, float] | None = None
        self.get_logger().info(
            f"puma_sim: physics {self.sim.config.physics_rate:g} Hz, control {self.sim.config.control_rate:g} Hz, "
            f"real_time_factor {self.params['real_time_factor']:g}, noise {self.sim.config.noise_model}, "
            f"seed {self.params['seed']}{', paused' if self._paused else ''}")
        self._thread = threading.Thread(target=self._run, name="puma_sim", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------ parameters

    def _cross_check(self, row: Param) -> Any:
        own = row.check

        def check(value: Any) -> str | None:
            if own is not None:
                reason = own(value)
                if reason is not None:
                    return reason
            if not self._declared:
                return None
            values = dict(self.params.values)
            values[row.name] = value
            try:
                sim_config_from(values, self.spec)
            except ValueError as error:
                return str(error)
            return None
        return check

    def _on_param(self, name: str, value: Any) -> None:
        self._inbox.append(("param", name, value))

    def _rate_values(self) -> tuple[float, float, float]:
        return tuple(float(self.params[name]) for name in ("publish_rate", "joint_state_rate", "clock_rate"))

    def _publish_status(self) -> None:
        status = self.stepper.status(self._paused)
        msg = DiagnosticArray(status=[DiagnosticStatus(
            level=DiagnosticStatus.OK, name="puma_sim", hardware_id=self.spec.name,
            message=f"{'paused' if status.paused else 'running'} at t = {status.sim_time:.6f} s",
            values=[KeyValue(key=k, value=v) for k, v in status.key_values()])])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.pub_status.publish(msg)

    # ------------------------------------------------------------------ callbacks (executor thread)

    def _reject(self, what: str, reason: str, from_callback: bool = True) -> None:
        text = f"rejected {what}: {reason}; the arm holds still"
        self.rejections.append(text)
        self.get_logger().warning(text, throttle_duration_sec=1.0)
        if from_callback:
            self._inbox.append(("stop",))
        else:
            self.sim.stop()

    def _on_cmd_vel(self, msg: TwistStamped) -> None:
        frame = msg.header.frame_id
        if frame not in (self._base_frame, ""):
            self._reject("cmd_vel", f"frame_id {frame!r}, expected {self._base_frame!r}")
            return
        lin = (msg.twist.linear.x, msg.twist.linear.y, msg.twist.linear.z)
        ang = (msg.twist.angular.x, msg.twist.angular.y, msg.twist.angular.z)
        if not all(math.isfinite(x) for x in lin + ang):
            self._reject("cmd_vel", f"non-finite values linear={lin!r} angular={ang!r}")
            return
        self._inbox.append(("velocity", lin, ang, to_seconds(msg.header.stamp)))

    def _on_trajectory(self, msg: JointTrajectory) -> None:
        names = list(msg.joint_names)
        unknown = [n for n in names if n not in self.spec.joint_names]
        if unknown or not names:
            self._reject("joint_trajectory", f"unknown joint names {unknown!r}" if unknown else "no joint names")
            return
        if not msg.points:
            self._reject("joint_trajectory", "no points")
            return
        positions, times = [], []
        for k, point in enumerate(msg.points):
            if len(point.positions) != len(names):
                self._reject("joint_trajectory", f"point {k} has {len(point.positions)} positions for "
                             f"{len(names)} joint names")
                return
            if len(point.velocities) not in (0, len(names)):
                self._reject("joint_trajectory", f"point {k} has {len(point.velocities)} velocities for "
                             f"{len(names)} joint names")
                return
            positions.append(list(point.positions))
            times.append(to_seconds(point.time_from_start))
        self._inbox.append(("trajectory", names, positions, times, to_seconds(msg.header.stamp)))

    def _wait(self, request: tuple, timeout: float = 10.0) -> tuple[bool, str]:
        done = threading.Event()
        result: list[Any] = [False, "timed out"]
        if not self._thread.is_alive():  # nobody would answer: say why instead of timing out
            return False, f"the simulation thread has stopped: {getattr(self, '_failure', 'unknown reason')}"
        self._inbox.append(request + (done, result))
        done.wait(timeout)
        return bool(result[0]), str(result[1])

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        response.success, response.message = self._wait(("reset",))
        return response

    def _on_set_paused(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        response.success, response.message = self._wait(("pause", bool(request.data)))
        return response

    # ------------------------------------------------------------------ simulation thread

    def _drain(self) -> None:
        sim = self.sim
        commands = False
        while self._inbox:
            item = self._inbox.popleft()
            kind = item[0]
            if kind in ("reset", "pause"):
                done, result = item[-2], item[-1]
                try:
                    result[0], result[1] = self._reset() if kind == "reset" else self._pause(item[1])
                except ValueError as error:
                    result[0], result[1] = False, str(error)
                finally:
                    self._publish_status()   # before the answer: a client waiting on it finds the state
                    done.set()
                continue
            commands = commands or kind in ("velocity", "trajectory")
            try:
                if kind == "velocity":
                    _, lin, ang, stamp = item
                    if self.stepper.command_twist(lin, ang, stamp):
                        text = (f"cmd_vel {lin!r} {ang!r} above max_tool_speed {sim.config.max_tool_speed:g} m/s "
                                f"or max_tool_angular_speed {sim.config.max_tool_angular_speed:g} rad/s: "
                                "clamped to the limits")
                        self.rejections.append(text)
                        self.get_logger().warning(text, throttle_duration_sec=1.0)
                elif kind == "trajectory":
                    _, names, positions, times, stamp = item
                    if self.stepper.command_trajectory(names, positions, times, stamp):
                        self.get_logger().warning("joint_trajectory faster than the joint velocity limits: "
                                                  "executed at the limits", throttle_duration_sec=1.0)
                elif kind == "stop":
                    sim.stop()
                elif kind == "param":
                    self._apply_param(item[1], item[2])
            except ValueError as error:
                if kind in ("velocity", "trajectory"):
                    self._reject("cmd_vel" if kind == "velocity" else "joint_trajectory", str(error),
                                 from_callback=False)
                else:
                    self.get_logger().warning(f"{kind}: {error}", throttle_duration_sec=1.0)
        if commands and self._paused:
            self._publish_status()   # the queue while paused: a client sees its plan has all arrived

    def _reset(self) -> tuple[bool, str]:
        ok, text = self.stepper.reset(self.params.values)
        self._anchor = None
        self._publish_fixture_markers()   # the world drawn now, or the previous one a refusal kept
        if not ok:
            self.get_logger().error(text)
        return ok, text

    def _publish_fixture_markers(self) -> None:
        header = Header(frame_id=self._base_frame, stamp=to_time(self.sim.time))
        self.pub_fixture_markers.publish(fixture_markers(self.sim.fixtures(), header))

    def _pause(self, paused: bool) -> tuple[bool, str]:
        self._paused = paused
        self.stepper.requests += 1
        self._anchor = None
        # the queue's length: a client that queued a plan while paused sees it has all arrived
        return True, (("paused" if paused else "running") + f" at t = {self.sim.time:.6f} s, "
                      f"{self.sim.pending_commands} commands queued")

    def _apply_param(self, name: str, value: Any) -> None:
        if name in ("publish_rate", "joint_state_rate", "clock_rate"):
            self.stepper.set_rates(*self._rate_values())
        elif name == "real_time_factor":
            self._anchor = None
        else:
            self.stepper.configure(name, value)

    def _run(self) -> None:
        sim = self.sim
        self._anchor: tuple[float, float] | None = None
        try:
            self._publish(self.stepper.now())
            self._publish_status()
            while not self._stop.is_set():
                if self._inbox:
                    self._drain()
                if self._paused:
                    time.sleep(0.002)
                    continue
                tick = self.stepper.advance()
                self.steps_done += tick.steps
                self._publish(tick)
                rtf = self.params["real_time_factor"]
                if rtf > 0.0:
                    wall = time.perf_counter()
                    if self._anchor is None:
                        self._anchor = (wall, sim.time)
                    ahead = (sim.time - self._anchor[1]) / rtf - (wall - self._anchor[0])
                    if ahead > 0.0:
                        time.sleep(ahead)
                    elif ahead < -0.5:
                        self._anchor = None  # fell behind: do not try to catch up in a burst
                # As fast as possible: no yield here (under load a sleep(0) hands the core to other
                # processes); the interpreter's GIL switch interval lets the executor in.
        except Exception as error:  # noqa: BLE001 - say why the physics stopped
            if self._stop.is_set() or not self.context.ok():
                return  # shutting down (Ctrl-C shuts the context down before close())
            self._failure = repr(error)
            self.get_logger().error(f"simulation thread stopped: {error!r}")
            raise

    def _build_messages(self) -> None:
        # Every stream is published as serialized bytes filled in place (ros.raw_messages): the
        # per-field conversion of message objects cost more than a physics step.
        base, sensor = self._base_frame, self.spec.sensor_link
        n = self.spec.n_joints
        names = list(self.spec.joint_names)

        def joint_state(msg: JointState, v: Any) -> None:
            msg.position = array.array("d", v[:n])
            msg.velocity = array.array("d", v[n:2 * n])
            msg.effort = array.array("d", v[2 * n:])

        def wrench(msg: WrenchStamped, v: Any) -> None:
            f, t = msg.wrench.force, msg.wrench.torque
            f.x, f.y, f.z, t.x, t.y, t.z = v

        def stamp(msg: Any) -> Any:
            return msg.header.stamp

        self._raw_js = RawMessage(JointState(name=names), 3 * n, joint_state, stamp)
        self._raw_true_js = RawMessage(JointState(name=names), 3 * n, joint_state, stamp)
        self._raw_true_pose = RawMessage(PoseStamped(header=Header(frame_id=base)), 7,
                                         lambda msg, v: _set_pose(msg.pose, v), stamp)
        self._raw_wrench = RawMessage(WrenchStamped(header=Header(frame_id=sensor)), 6, wrench, stamp)
        self._raw_true_wrench = RawMessage(WrenchStamped(header=Header(frame_id=sensor)), 6, wrench, stamp)
        self._raw_clock = RawMessage(Clock(), 0, lambda msg, v: None, lambda msg: msg.clock)
        if self._raw_js.runs != (n, n, n) or self._raw_wrench.runs != (6,) or self._raw_true_pose.runs != (7,):
            raise RuntimeError("unexpected serialized layout of JointState / WrenchStamped / PoseStamped")
        self._raw_pose: RawMessage | None = None
        self._cov_key: tuple | None = None
        # Publisher.publish(bytes) is publish_raw behind a use count of the handle; close() stops
        # this thread before the node is destroyed, so it calls the handle directly.
        self._out = {name: getattr(self, name).handle.publish_raw for name in (
            "pub_clock", "pub_joint_states", "pub_true_joint_states", "pub_tool_pose", "pub_true_tool_pose",
            "pub_wrench", "pub_true_wrench")}

    def _pose_template(self) -> RawMessage:
        """tool_pose's serialized template: its covariance changes with the sensor parameters only."""
        c = self.sim.config
        key = (c.sigma_c, c.quantization, c.sigma_c_orientation)
        if key != self._cov_key or self._raw_pose is None:
            msg = PoseWithCovarianceStamped(header=Header(frame_id=self._base_frame))
            msg.pose.covariance = self.sim.tool_covariance().reshape(-1).tolist()
            self._raw_pose = RawMessage(msg, 7, lambda m, v: _set_pose(m.pose.pose, v), lambda m: m.header.stamp)
            self._cov_key = key
        return self._raw_pose

    def _publish(self, tick: Tick) -> None:
        sim = self.sim
        out = self._out
        pub, js = tick.pub, tick.js
        sec, nsec = stamp_parts(tick.time)
        if tick.clock:
            out["pub_clock"](self._raw_clock.pack(sec, nsec, ()))
        if not (pub or js):
            return
        m, truth = tick.measured, tick.truth
        if sim.guard_trip is not None and sim.guard_trip is not self._logged_trip:
            self._logged_trip = sim.guard_trip
            if sim.config.guard_on == "stick":
                self.get_logger().info(f"guard tripped at t = {sim.guard_trip[0]:.6f} s: the damper stuck for "
                                       f"{sim.config.guard_stick_time:g} s")
            else:
                self.get_logger().info(f"guard tripped at t = {sim.guard_trip[0]:.6f} s: force.z "
                                       f"{sim.guard_trip[1]:.3f} N > {sim.guard_threshold:.6g} N (bias "
                                       f"{sim.guard_bias:.6g} + guard_force {sim.config.guard_force:g})")
            self._publish_status()
        if js:
            out["pub_joint_states"](self._raw_js.pack_runs(sec, nsec, m[:3]))
            out["pub_true_joint_states"](self._raw_true_js.pack_runs(sec, nsec, truth[:3]))
        if pub:
            out["pub_tool_pose"](self._pose_template().pack_runs(sec, nsec, (m[3] + m[4],)))
            out["pub_true_tool_pose"](self._raw_true_pose.pack_runs(sec, nsec, (truth[3] + truth[4],)))
            out["pub_wrench"](self._raw_wrench.pack_runs(sec, nsec, (m[5],)))
            out["pub_true_wrench"](self._raw_true_wrench.pack_runs(sec, nsec, (truth[5],)))

    # ------------------------------------------------------------------ shutdown

    def close(self) -> None:
        """Stop the simulation thread and pybullet (idempotent)."""
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout=10.0)
        with self._lock:
            self.sim.close()


def _set_pose(pose: Any, values: Any) -> None:
    """Position x, y, z [m] and quaternion x, y, z, w of a geometry_msgs/Pose from 7 numbers."""
    pp, o = pose.position, pose.orientation
    pp.x, pp.y, pp.z, o.x, o.y, o.z, o.w = values


# The simulation thread holds the GIL but for its C calls; every time the executor thread waits
# (rcl_wait, a syscall) it needs it back and waits up to the switch interval: at CPython's 5 ms a
# service call took ~80 ms, and the logger's caller lookup (thousands of lstat) 30 s at start-up.
GIL_SWITCH_INTERVAL = 5e-4   # [s]


def main(args: list[str] | None = None) -> int:
    sys.setswitchinterval(GIL_SWITCH_INTERVAL)
    return run_node(PumaSim, args)


if __name__ == "__main__":
    raise SystemExit(main())
