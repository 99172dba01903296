"""puma_sim's parameters as rows (ROS-free): the one source of their names, defaults, ranges and units.

The node declares them (``nodes.puma_sim``), :class:`~puma_uncertainty.sim.config.SimConfig` takes
its defaults from them (:func:`default`), and ``python -m puma_uncertainty.nodes.parameter_files``
writes config/puma_sim.yaml and the README's table from them.  The defaults of ``home``,
``sensed_point`` and the fixtures follow the arm (:func:`parameter_table`).
"""
from __future__ import annotations

import math
from typing import Any

from puma_uncertainty.params import Param
from puma_uncertainty.robot.arm_spec import ArmSpec
from puma_uncertainty.robot.arms import resolve_arm
from puma_uncertainty.sim.arm_world import home_problem, home_tool_position, puma_arm
from puma_uncertainty.sim.fixtures import PrismFixture, notch_polygon, world_layout

NOISE_MODELS = ("sde", "aimed", "uniform_cone")
GUARD_EVENTS = ("force", "stick")

# Read-only parameters naming the arm: read before the others, whose defaults depend on it.
ARM_PARAMS = ("robot", "base_link", "flange_link", "tool_link", "sensor_joint")

# Parameters that map 1:1 onto SimConfig fields.
SIM_FIELDS = (
    "physics_rate", "control_rate", "gui", "sigma_c", "sigma_c_orientation", "quantization", "sigma_force",
    "sigma_torque", "sigma_m", "noise_model", "noise_axes", "cone_reference_length", "sigma_w0", "sigma_w",
    "sigma_w_slope",
    "compliant", "admittance", "friction_coefficient", "contact_stiffness", "contact_damping",
    "cmd_vel_timeout", "max_tool_speed", "max_tool_angular_speed", "max_tool_acceleration",
    "max_tool_angular_acceleration", "guard_enabled", "guard_on", "guard_force", "guard_bias_samples",
    "guard_stick_time", "guard_delay", "guard_velocity",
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


def _unit_factors(value: Any) -> str | None:
    if len(value) != 3:
        return f"expected 3 factors (x, y, z), got {len(value)}"
    if not all(0.0 <= float(v) <= 1.0 for v in value):
        return f"each factor must lie in 0 .. 1, got {list(value)}"
    return None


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


_TIMING: tuple[Param, ...] = (
    Param("physics_rate", 1000.0, "physics steps per simulated second [Hz]", 100.0, 10000.0,
          read_only=True),
    Param("control_rate", 250.0, "resolved-rate control and noise steps per second [Hz]; must "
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
)

_SENSING: tuple[Param, ...] = (
    Param("base_frame", "base_link", "frame of cmd_vel and tool_pose: the arm's base link (whatever its URDF "
          "calls it, e.g. panda_link0)", read_only=True),
    Param("sigma_c", 2e-4, "sensor noise std dev of the measured tool position, per axis [m]", 0.0, 1.0),
    Param("sigma_c_orientation", 0.0, "sensor noise std dev of the measured tool "
          "orientation, per axis [rad]", 0.0, 1.0),
    Param("quantization", 0.0, "grid step the measured tool position is rounded to [m] (0: none; "
          "the paper's mouse pad: 1.778e-4)", 0.0, 0.1),
    Param("sigma_force", 0.1, "wrench noise std dev of the forces [N]", 0.0, 100.0),
    Param("sigma_torque", 0.005, "wrench noise std dev of the torques [N m]", 0.0, 10.0),
    Param("sigma_m", 3e-3, "control noise of eq. 1 [m^(1/2)]: variance sigma_m^2 per metre of commanded "
          "path, per axis", 0.0, 1.0),
    Param("noise_model", "sde", "control noise: eq. 1 SDE (a Brownian path in the commanded path length), "
          "aimed (eq. 7: each cmd_vel runs with an error drawn when it takes effect, the same variance at its "
          "end; the compliant damper acts on it) or the classical uniform velocity cone with the same second "
          "moment at cone_reference_length", choices=NOISE_MODELS),
    Param("noise_axes", [1.0, 1.0, 1.0], "factor of the control noise along each base-frame axis x, y, z "
          "(0 .. 1; [1, 1, 0]: a planar task's motion keeps to its plane, as its 2-D model's does)",
          check=_unit_factors),
    Param("cone_reference_length", 0.127, "path length where the cone's lateral variance "
          "equals sigma_m^2 L [m]", 1e-4, 10.0),
    Param("sigma_w0", 0.0, "environment: offset std dev of a fixture at the sensed point [m]; "
          "at the next ~/reset", 0.0, 1.0),
    Param("sigma_w", 0.0, "environment: sigma_w of eq. 5 at the sensed point [m^(1/2)]; at the next ~/reset",
          0.0, 1.0),
    Param("sigma_w_slope", 0.0, "environment: growth of sigma_w per metre from the sensed point "
          "[m^(-1/2)] (0: constant sigma_w); at the next ~/reset", 0.0, 100.0),
)

_CONTACT: tuple[Param, ...] = (
    Param("compliant", False, "generalized damper: the command corrected by the contact force "
          "(admittance), sliding or sticking per the friction cone"),
    Param("admittance", 1e-3, "generalized damper admittance A [m/(N s)]", 1e-6, 1.0),
    Param("friction_coefficient", 0.3, "Coulomb friction mu of the fixtures", 0.0, 5.0),
    Param("contact_stiffness", 5e4, "contact stiffness per contact point [N/m]", 1e2, 1e8),
    Param("contact_damping", 50.0, "contact damping per contact point [N s/m]", 0.0, 1e5),
    Param("cmd_vel_timeout", 0.5, "a cmd_vel holds this long after its stamp [s, sim time]",
          1e-3, 3600.0),
    Param("max_tool_speed", 0.5, "tool speed limit; faster commands are scaled down [m/s]",
          1e-4, 2.0),
    Param("max_tool_angular_speed", 1.0, "tool angular speed limit [rad/s]", 1e-4, 10.0),
    Param("max_tool_acceleration", 5.0, "the set-point generator reaches a commanded "
          "velocity with at most this acceleration, so that the arm tracks q^m exactly [m/s^2]", 1e-3, 100.0),
    Param("max_tool_angular_acceleration", 20.0, "likewise for the angular "
          "velocity [rad/s^2]", 1e-3, 1000.0),
    Param("guard_enabled", False, "guarded move: react to a contact in the controller, in "
          "simulation time (re-armed by ~/reset and by any guard_* change; trips once)"),
    Param("guard_on", "force", "what trips the guard: force (a wrist_wrench over guard_force) or stick (compliant: "
          "the damper holding the tool stuck in the friction cone for guard_stick_time, the guarded compliant "
          "move's termination)", choices=GUARD_EVENTS),
    Param("guard_stick_time", 0.02, "guard_on stick: how long the damper must stick [s, sim time]", 1e-3, 10.0),
    Param("guard_force", 0.0, "the guard trips on the first wrist_wrench whose measured force.z "
          "(ft_sensor frame) exceeds this plus the bias [N]", -1e4, 1e4),
    Param("guard_bias_samples", 0, "the bias: the mean measured force.z of the first "
          "this many wrist_wrench messages after arming (0: none; they cannot trip it)", 0, 100000),
    Param("guard_delay", 0.02, "from the tripping wrench to the reaction [s, sim time]", 0.0, 10.0),
    Param("guard_velocity", [0.0, 0.0, 0.0], "tool velocity commanded at the reaction, "
          "base frame [m/s] (queued commands after it are dropped; held like a cmd_vel)",
          check=_length(3, "vx, vy, vz [m/s]")),
)

_HOLE_YAW = Param("hole_yaw", 0.0, "rotation of the polygon frame about z [rad]", -math.pi, math.pi)


_STATIC = {row.name: row for row in (*_TIMING, *_SENSING, *_CONTACT, _HOLE_YAW)}


def default(name: str) -> Any:
    """The default of the arm-independent parameter ``name`` (a list default as a tuple)."""
    value = _STATIC[name].default
    return tuple(value) if isinstance(value, list) else value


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
    notch = [float(x) for xy in notch_polygon() for x in xy]
    tool = home_tool_position(spec)
    world = world_layout(tool)
    fixtures_on = spec.catalogued or spec == puma_arm()
    return arm_parameter_table() + [
        *_TIMING,
        Param("home", [float(x) for x in spec.home], "home joint configuration [rad] (tool pointing down; "
              "default: the arm's); at the next ~/reset", check=_home_check(spec)),
        *_SENSING,
        Param("sensed_point", [float(x) for x in tool], "environment: where the world was last sensed [m] "
              "(default: the arm's home tool tip); at the next ~/reset", check=_length(3, "x, y, z [m]")),
        *_CONTACT,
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
        _HOLE_YAW,
    ]
