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
from std_msgs.msg import Header
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import JointTrajectory

from puma_uncertainty.robot.arms import ArmSpec, resolve_arm
from puma_uncertainty.ros.conversions import to_seconds
from puma_uncertainty.ros.draining import create_draining_subscription
from puma_uncertainty.ros.node_main import run_node
from puma_uncertainty.ros.parameters import Param, ParameterTable
from puma_uncertainty.ros.qos import COMMANDS, LATCHED, SENSOR_STREAM
from puma_uncertainty.ros.raw_messages import RawMessage, stamp_parts
from puma_uncertainty.sim.fixtures import BoxFixture, PrismFixture, notch_polygon, world_layout
from puma_uncertainty.sim.simulation import (NOISE_MODELS, PumaSimulation, SimConfig, home_problem,
                                             home_tool_position, puma_arm)
from puma_uncertainty.transport.stepping import SimStepper, Tick

__all__ = ["PumaSim", "arm_parameter_table", "main", "parameter_table", "resolve_robot"]

# Read-only parameters naming the arm: read before the others, whose defaults depend on it.
ARM_PARAMS = ("robot", "base_link", "flange_link", "tool_link", "sensor_joint")

# Parameters that map 1:1 onto SimConfig fields.
SIM_FIELDS = (
    "physics_rate", "control_rate", "gui", "sigma_c", "sigma_c_orientation", "quantization", "sigma_force",
    "sigma_torque", "sigma_m", "noise_model", "cone_reference_length", "sigma_w0", "sigma_w", "sigma_w_slope",
    "compliant", "admittance", "friction_coefficient", "contact_stiffness", "contact_damping",
    "cmd_vel_timeout", "max_tool_speed", "max_tool_angular_speed", "max_tool_acceleration",
    "max_tool_angular_acceleration", "guard_enabled", "guard_force", "guard_bias_samples", "guard_delay",
    "guard_velocity",
)
# Parameters whose change only takes effect at the next ~/reset (the world is rebuilt then).
AT_RESET = ("home", "sensed_point", "sigma_w0", "sigma_w", "sigma_w_slope", "seed") + tuple(
    f"{f}_{k}" for f in ("table", "block", "hole") for k in ("enabled", "height", "size", "position", "polygon", "yaw"))


def _length(n: int, what: str) -> Any:
    def check(value: Any) -> str | None:
        if len(value) != n:
            return f"expected {n} numbers ({what}), got {len(value)}"
        return None
    return check


def _polygon_check(value: Any) -> str | None:
    if len(value) < 6 or len(value) % 2:
        return f"hole_polygon: expected an even number (>= 6) of coordinates x0, y0, x1, y1, ..., got {len(value)}"
    try:
        PrismFixture("hole", tuple(zip(value[0::2], value[1::2])), 0.1, (0.0, 0.0, 0.0))
    except ValueError as error:
        return str(error)
    return None


def _home_check(spec: ArmSpec) -> Any:
    def check(value: Any) -> str | None:
        return home_problem(spec, value)
    return check


def arm_parameter_table() -> list[Param]:
    """The parameters that choose the arm (read-only: the node is built around it)."""
    return [
        Param("robot", "puma560", "the arm: puma560 (urdf/puma560.urdf), an arm of the example-robot-data "
              "package (ur5, ur10, panda) or a path to a URDF", read_only=True),
        Param("base_link", "", "the URDF's base link, mounted at the origin ('': the arm's own, or the URDF's "
              "root)", read_only=True),
        Param("flange_link", "", "the arm's flange link ('': the arm's own, or link 'flange' of a URDF)",
              read_only=True),
        Param("tool_link", "", "the tool tip link whose pose is tool_pose ('': tool0)", read_only=True),
        Param("sensor_joint", "", "the fixed joint carrying the wrist force/torque sensor ('': ft_sensor_joint; "
              "a URDF without one gets the standard sensor and tool on its flange)", read_only=True),
    ]


def resolve_robot(values: dict[str, Any]) -> ArmSpec:
    """The arm named by the ``robot`` parameters (ValueError / FileNotFoundError naming the problem)."""
    names = {k: (str(values.get(k, "")) or None) for k in ARM_PARAMS[1:]}
    robot = str(values.get("robot", "puma560"))
    if robot == "puma560" and not any(names.values()):
        return puma_arm()
    try:
        return resolve_arm(robot, **names)
    except ValueError as error:
        raise ValueError(f"robot:={robot}: {error}") from None
    except FileNotFoundError as error:
        raise FileNotFoundError(f"robot:={robot}: {error}") from None


def parameter_table(spec: ArmSpec | None = None) -> list[Param]:
    """Every parameter of ``puma_sim`` with its default, description (units) and range.

    The defaults of ``home``, ``sensed_point`` and the fixtures are those of the arm ``spec``
    (None: the PUMA-560, as config/puma_sim.yaml).
    """
    spec = puma_arm() if spec is None else spec
    d = SimConfig()
    notch = [float(x) for xy in notch_polygon() for x in xy]
    tool = home_tool_position(spec)
    world = world_layout(tool)
    fixtures_on = spec.catalogued or spec == puma_arm()
    return arm_parameter_table() + [
        Param("physics_rate", d.physics_rate, "physics steps per simulated second [Hz]", 100.0, 10000.0,
              read_only=True),
        Param("control_rate", d.control_rate, "resolved-rate control and noise steps per second [Hz]; must "
              "divide physics_rate", 10.0, 10000.0, read_only=True),
        Param("publish_rate", 100.0, "rate of tool_pose, wrist_wrench and their ground truth [Hz, sim time]; "
              "must divide physics_rate", 1.0, 10000.0),
        Param("joint_state_rate", 100.0, "rate of joint_states and ground_truth/joint_states [Hz, sim time]; "
              "must divide physics_rate", 1.0, 10000.0),
        Param("clock_rate", 100.0, "rate of /clock [Hz, sim time]; must divide physics_rate", 1.0, 10000.0),
        Param("real_time_factor", 1.0, "simulated seconds per wall second; 0 = as fast as possible", 0.0, 1000.0),
        Param("start_paused", False, "start with the simulation paused (resume with ~/set_paused false)",
              read_only=True),
        Param("gui", False, "open the pybullet GUI instead of DIRECT", read_only=True),
        Param("seed", 0, "random seed (-1: from the OS); same seed + same commands = identical output; "
              "a change restarts the streams at the next ~/reset", -1, 2**31 - 1),
        Param("home", [float(x) for x in spec.home], "home joint configuration [rad] (tool pointing down; "
              "default: the arm's); at the next ~/reset", check=_home_check(spec)),
        Param("base_frame", "base_link", "frame of cmd_vel and tool_pose: the arm's base link (whatever its URDF "
              "calls it, e.g. panda_link0)", read_only=True),
        Param("sigma_c", d.sigma_c, "sensor noise std dev of the measured tool position, per axis [m]", 0.0, 1.0),
        Param("sigma_c_orientation", d.sigma_c_orientation, "sensor noise std dev of the measured tool "
              "orientation, per axis [rad]", 0.0, 1.0),
        Param("quantization", d.quantization, "grid step the measured tool position is rounded to [m] (0: none; "
              "the paper's mouse pad: 1.778e-4)", 0.0, 0.1),
        Param("sigma_force", d.sigma_force, "wrench noise std dev of the forces [N]", 0.0, 100.0),
        Param("sigma_torque", d.sigma_torque, "wrench noise std dev of the torques [N m]", 0.0, 10.0),
        Param("sigma_m", d.sigma_m, "control noise of eq. 1 [m^(1/2)]: variance sigma_m^2 per metre of commanded "
              "path, per axis", 0.0, 1.0),
        Param("noise_model", d.noise_model, "control noise: eq. 1 SDE or the classical uniform velocity cone "
              "with the same second moment at cone_reference_length", choices=NOISE_MODELS),
        Param("cone_reference_length", d.cone_reference_length, "path length where the cone's lateral variance "
              "equals sigma_m^2 L [m]", 1e-4, 10.0),
        Param("sigma_w0", d.sigma_w0, "environment: offset std dev of a fixture at the sensed point [m]; "
              "at the next ~/reset", 0.0, 1.0),
        Param("sigma_w", 0.0, "environment: sigma_w of eq. 5 at the sensed point [m^(1/2)]; at the next ~/reset",
              0.0, 1.0),
        Param("sigma_w_slope", d.sigma_w_slope, "environment: growth of sigma_w per metre from the sensed point "
              "[m^(-1/2)] (0: constant sigma_w); at the next ~/reset", 0.0, 100.0),
        Param("sensed_point", [float(x) for x in tool], "environment: where the world was last sensed [m] "
              "(default: the arm's home tool tip); at the next ~/reset", check=_length(3, "x, y, z [m]")),
        Param("compliant", d.compliant, "generalized damper: the command corrected by the contact force "
              "(admittance), sliding or sticking per the friction cone"),
        Param("admittance", d.admittance, "generalized damper admittance A [m/(N s)]", 1e-6, 1.0),
        Param("friction_coefficient", d.friction_coefficient, "Coulomb friction mu of the fixtures", 0.0, 5.0),
        Param("contact_stiffness", d.contact_stiffness, "contact stiffness per contact point [N/m]", 1e2, 1e8),
        Param("contact_damping", d.contact_damping, "contact damping per contact point [N s/m]", 0.0, 1e5),
        Param("cmd_vel_timeout", d.cmd_vel_timeout, "a cmd_vel holds this long after its stamp [s, sim time]",
              1e-3, 3600.0),
        Param("max_tool_speed", d.max_tool_speed, "tool speed limit; faster commands are scaled down [m/s]",
              1e-4, 2.0),
        Param("max_tool_angular_speed", d.max_tool_angular_speed, "tool angular speed limit [rad/s]", 1e-4, 10.0),
        Param("max_tool_acceleration", d.max_tool_acceleration, "the set-point generator reaches a commanded "
              "velocity with at most this acceleration, so that the arm tracks q^m exactly [m/s^2]", 1e-3, 100.0),
        Param("max_tool_angular_acceleration", d.max_tool_angular_acceleration, "likewise for the angular "
              "velocity [rad/s^2]", 1e-3, 1000.0),
        Param("guard_enabled", d.guard_enabled, "guarded move: react to a contact force in the controller, in "
              "simulation time (re-armed by ~/reset and by any guard_* change; trips once)"),
        Param("guard_force", d.guard_force, "the guard trips on the first wrist_wrench whose measured force.z "
              "(ft_sensor frame) exceeds this plus the bias [N]", -1e4, 1e4),
        Param("guard_bias_samples", d.guard_bias_samples, "the bias: the mean measured force.z of the first "
              "this many wrist_wrench messages after arming (0: none; they cannot trip it)", 0, 100000),
        Param("guard_delay", d.guard_delay, "from the tripping wrench to the reaction [s, sim time]", 0.0, 10.0),
        Param("guard_velocity", [float(x) for x in d.guard_velocity], "tool velocity commanded at the reaction, "
              "base frame [m/s] (queued commands after it are dropped; held like a cmd_vel)",
              check=_length(3, "vx, vy, vz [m/s]")),
        Param("table_enabled", fixtures_on, "the table (at the next ~/reset; fixture defaults follow the arm's "
              "home tool tip, off for a URDF path)"),
        Param("table_height", world["table_height"], "height of the table top [m]", -1.0, 2.0),
        Param("table_size", world["table_size"], "table extents x, y, thickness [m]", check=_length(3, "sx, sy, sz")),
        Param("table_position", world["table_position"], "table centre x, y [m]", check=_length(2, "x, y")),
        Param("block_enabled", fixtures_on, "the block on the table, for impact and pressing (at the next ~/reset)"),
        Param("block_size", world["block_size"], "block extents x, y, height [m] (it stands on the table top)",
              check=_length(3, "sx, sy, sz")),
        Param("block_position", world["block_position"], "block centre x, y [m]", check=_length(2, "x, y")),
        Param("hole_enabled", fixtures_on, "the peg-in-hole fixture: a polygon extruded up from the table top "
              "(at the next ~/reset)"),
        Param("hole_polygon", notch, "peg-in-hole polygon x0, y0, x1, y1, ... in its frame [m] (simple; the "
              "default is a block with a notch opening to -y)", check=_polygon_check),
        Param("hole_height", world["hole_height"], "height of the peg-in-hole fixture above the table top [m]",
              1e-3, 1.0),
        Param("hole_position", world["hole_position"], "origin x, y of the polygon frame [m]",
              check=_length(2, "x, y")),
        Param("hole_yaw", 0.0, "rotation of the polygon frame about z [rad]", -math.pi, math.pi),
    ]


def _fixtures_from(values: dict[str, Any]) -> tuple:
    out = []
    top = float(values["table_height"])
    if values["table_enabled"]:
        tx, ty = values["table_position"]
        out.append(BoxFixture("table", tuple(values["table_size"]), (tx, ty, top)))
    if values["block_enabled"]:
        bx, by = values["block_position"]
        size = tuple(values["block_size"])
        out.append(BoxFixture("block", size, (bx, by, top + size[2])))
    if values["hole_enabled"]:
        poly = values["hole_polygon"]
        hx, hy = values["hole_position"]
        height = float(values["hole_height"])
        out.append(PrismFixture("hole", tuple(zip(poly[0::2], poly[1::2])), height, (hx, hy, top + height),
                                float(values["hole_yaw"])))
    return tuple(out)


def sim_config_from(values: dict[str, Any], spec: ArmSpec | None = None) -> SimConfig:
    """The SimConfig of a full set of parameter values for the arm ``spec`` (None: resolved from
    the ``robot`` parameters; ValueError when inconsistent)."""
    spec = resolve_robot(values) if spec is None else spec
    kwargs = {name: values[name] for name in SIM_FIELDS}
    kwargs["sigma_w"] = float(values["sigma_w"])
    seed = int(values["seed"])
    config = SimConfig(**kwargs, arm=spec, home=tuple(values["home"]), sensed_point=tuple(values["sensed_point"]),
                       fixtures=_fixtures_from(values), seed=None if seed < 0 else seed)
    config.validate()
    for name in ("publish_rate", "joint_state_rate", "clock_rate"):
        ratio = config.physics_rate / float(values[name])
        if abs(ratio - round(ratio)) > 1e-9:
            raise ValueError(f"{name}={values[name]!r}: must divide physics_rate={config.physics_rate!r}")
    return config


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
        overlaps = self.sim.fixture_overlaps()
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
        if not ok:
            self.get_logger().error(text)
        return ok, text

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
