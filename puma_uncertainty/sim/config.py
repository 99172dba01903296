"""What the simulation is built from: :class:`SimConfig`, its defaults the puma_sim rows' (ROS-free)."""
from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from puma_uncertainty.robot.arm_spec import ArmSpec
from puma_uncertainty.sim.arm_world import default_world, home_problem, home_tool_position, puma_arm
from puma_uncertainty.sim.fixtures import BoxFixture, Fixture, PrismFixture
from puma_uncertainty.sim.parameters import GUARD_EVENTS, NOISE_MODELS, SIM_FIELDS, default, resolve_robot
from puma_uncertainty.uncertainty.control_noise import UniformConeModel
from puma_uncertainty.uncertainty.environment import EnvironmentModel


@dataclass
class SimConfig:
    """Everything the simulation is built from (SI units).  See config/puma_sim.yaml for the node.

    ``arm``: which arm (``robot.arms.resolve_arm``; None = the PUMA-560).  ``home``,
    ``sensed_point`` and ``fixtures`` left None take the arm's (:meth:`resolved`): its tool-down
    home, its home tool tip, and its default world: ``default_fixtures()`` for the PUMA,
    :func:`~puma_uncertainty.sim.fixtures.arm_fixtures` (the PUMA's world moved with the home tool
    tip) for the other catalogued arms, none for an arm from a URDF path (its geometry is unknown:
    give the fixtures).  The other defaults, with their units and ranges, are puma_sim's
    parameter rows (:mod:`puma_uncertainty.sim.parameters`).
    """

    physics_rate: float = default("physics_rate")  # [Hz]
    control_rate: float = default("control_rate")  # [Hz], physics_rate / control_rate must be an integer
    gui: bool = default("gui")
    arm: ArmSpec | None = None            # None: the PUMA-560
    home: Sequence[float] | None = None   # [rad], None: the arm's home (HOME for the PUMA)
    # sensor
    sigma_c: float = default("sigma_c")  # [m], std dev per axis of the measured tool position
    sigma_c_orientation: float = default("sigma_c_orientation")
    quantization: float = default("quantization")  # [m], grid step of the measured tool position (0: none)
    sigma_force: float = default("sigma_force")  # [N]
    sigma_torque: float = default("sigma_torque")  # [N m]
    # control
    sigma_m: float = default("sigma_m")  # [m^(1/2)]
    noise_model: str = default("noise_model")  # "sde" | "aimed" | "uniform_cone"
    noise_axes: Sequence[float] = default("noise_axes")  # factor of the control noise per base axis
    cone_reference_length: float = default("cone_reference_length")
    # environment
    sigma_w0: float = default("sigma_w0")  # [m]
    sigma_w: float | Callable[[np.ndarray], float] = default("sigma_w")  # [m^(1/2)]
    sigma_w_slope: float = default("sigma_w_slope")
    sensed_point: Sequence[float] | None = None  # [m], None: the arm's home tool tip
    fixtures: Sequence[Fixture] | None = None    # None: the arm's default world (arm_fixtures)
    # contact and compliance
    compliant: bool = default("compliant")
    admittance: float = default("admittance")  # [m/(N s)]
    friction_coefficient: float = default("friction_coefficient")  # mu
    contact_stiffness: float = default("contact_stiffness")  # [N/m], per contact point
    contact_damping: float = default("contact_damping")  # [N s/m], per contact point
    # command limits
    cmd_vel_timeout: float = default("cmd_vel_timeout")  # [s]
    max_tool_speed: float = default("max_tool_speed")  # [m/s]
    max_tool_angular_speed: float = default("max_tool_angular_speed")  # [rad/s]
    max_tool_acceleration: float = default("max_tool_acceleration")  # [m/s^2], of the set-point generator
    max_tool_angular_acceleration: float = default("max_tool_angular_acceleration")  # [rad/s^2]
    # guarded move: the controller's own reaction to a contact (a force-threshold stop), in
    # simulation time whatever the pace and whoever commands (measure_lists)
    guard_enabled: bool = default("guard_enabled")
    guard_on: str = default("guard_on")   # "force" | "stick"
    guard_stick_time: float = default("guard_stick_time")  # [s]
    guard_force: float = default("guard_force")
    guard_bias_samples: int = default("guard_bias_samples")
    guard_delay: float = default("guard_delay")  # [s], from the tripping reading to the reaction
    guard_velocity: Sequence[float] = default("guard_velocity")  # [m/s], base frame, commanded at the reaction
    dls_damping: float = 0.05
    dls_threshold: float = 0.05
    seed: int | None = default("seed")

    @property
    def spec(self) -> ArmSpec:
        """The arm (the PUMA-560 when :attr:`arm` is None)."""
        return self.arm if self.arm is not None else puma_arm()

    def resolved(self) -> SimConfig:
        """A copy with ``home``, ``sensed_point`` and ``fixtures`` filled in from the arm."""
        if self.home is not None and self.sensed_point is not None and self.fixtures is not None:
            return self
        spec = self.spec
        tool = home_tool_position(spec) if self.sensed_point is None or self.fixtures is None else None
        return replace(self, home=tuple(spec.home) if self.home is None else self.home,
                       sensed_point=tool if self.sensed_point is None else self.sensed_point,
                       fixtures=default_world(spec, tool) if self.fixtures is None else self.fixtures)

    def environment_model(self) -> EnvironmentModel:
        """eq. 5's environment uncertainty: sigma_w constant, growing by ``sigma_w_slope`` per
        metre from :attr:`sensed_point`, or the callable given."""
        sensed = np.asarray(self.sensed_point, dtype=float)
        if callable(self.sigma_w):
            sigma_w: Any = self.sigma_w
        elif self.sigma_w_slope > 0.0:
            base, slope = float(self.sigma_w), float(self.sigma_w_slope)
            sigma_w = lambda q: base + slope * float(np.linalg.norm(np.asarray(q) - sensed))  # noqa: E731
        else:
            sigma_w = float(self.sigma_w)
        constant_zero = not callable(sigma_w) and sigma_w == 0.0
        return EnvironmentModel(self.sigma_w0, sigma_w, None if constant_zero else sensed)

    def validate(self) -> None:
        """Raise ValueError naming the first bad field."""
        def positive(name: str) -> None:
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name}={value!r}: must be a positive finite number")

        def non_negative(name: str) -> None:
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"{name}={value!r}: must be a finite number >= 0")

        for name in ("physics_rate", "control_rate", "cone_reference_length", "admittance",
                     "contact_stiffness", "cmd_vel_timeout", "max_tool_speed", "max_tool_angular_speed",
                     "max_tool_acceleration", "max_tool_angular_acceleration", "dls_threshold"):
            positive(name)
        for name in ("sigma_c", "sigma_c_orientation", "quantization", "sigma_force", "sigma_torque",
                     "sigma_m", "sigma_w0", "sigma_w_slope", "friction_coefficient", "contact_damping",
                     "dls_damping", "guard_delay"):
            non_negative(name)
        if not (isinstance(self.guard_force, (int, float)) and math.isfinite(self.guard_force)):
            raise ValueError(f"guard_force={self.guard_force!r}: must be a finite number [N]")
        n_bias = self.guard_bias_samples
        if isinstance(n_bias, bool) or not isinstance(n_bias, int) or not 0 <= n_bias <= 100_000:
            raise ValueError(f"guard_bias_samples={n_bias!r}: must be an integer in 0..100000")
        axes = np.asarray(self.noise_axes, dtype=float)
        if axes.shape != (3,) or not np.all((axes >= 0.0) & (axes <= 1.0)):
            raise ValueError(f"noise_axes={self.noise_axes!r}: must be 3 factors in 0 .. 1")
        gv = np.asarray(self.guard_velocity, dtype=float)
        if gv.shape != (3,) or not np.all(np.isfinite(gv)):
            raise ValueError(f"guard_velocity={self.guard_velocity!r}: must be 3 finite numbers [m/s]")
        if not callable(self.sigma_w):
            non_negative("sigma_w")
        ratio = self.physics_rate / self.control_rate
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError(f"control_rate={self.control_rate!r}: must divide physics_rate={self.physics_rate!r}")
        if self.compliant:
            # The admittance loop against the soft contact is a 2nd-order discrete system:
            # a = T A k, b = A c summed over up to 4 contact points; stable iff b < 1, a + 2 b < 2.
            a = 4.0 * self.admittance * self.contact_stiffness / self.control_rate
            b = 4.0 * self.admittance * self.contact_damping
            if b >= 0.8 or a + 2.0 * b >= 1.6:
                raise ValueError(f"admittance={self.admittance!r}: the compliant loop would be unstable with "
                                 f"contact_stiffness={self.contact_stiffness!r}, contact_damping="
                                 f"{self.contact_damping!r} at control_rate={self.control_rate!r} "
                                 f"(need 4 A c < 0.8 and 4 A k / rate + 8 A c < 1.6)")
        if self.guard_on not in GUARD_EVENTS:
            raise ValueError(f"guard_on={self.guard_on!r}: expected one of {', '.join(GUARD_EVENTS)}")
        positive("guard_stick_time")
        if self.noise_model not in NOISE_MODELS:
            raise ValueError(f"noise_model={self.noise_model!r}: expected one of {', '.join(NOISE_MODELS)}")
        if self.noise_model == "uniform_cone":
            UniformConeModel.matched(self.sigma_m, self.cone_reference_length)  # epsilon < 1
        if self.arm is not None and not isinstance(self.arm, ArmSpec):
            raise ValueError(f"arm={self.arm!r}: must be an ArmSpec (robot.arms.resolve_arm) or None")
        spec = self.spec
        if self.home is not None:
            reason = home_problem(spec, self.home)
            if reason is not None:
                raise ValueError(reason)
        if self.sensed_point is not None:
            sp = np.asarray(self.sensed_point, dtype=float)
            if sp.shape != (3,) or not np.all(np.isfinite(sp)):
                raise ValueError(f"sensed_point={self.sensed_point!r}: must be 3 finite numbers [m]")
        if self.fixtures is not None:
            names = [f.name for f in self.fixtures]
            if len(set(names)) != len(names):
                raise ValueError(f"fixtures: duplicate names {names!r}")
        if self.seed is not None and (isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0):
            raise ValueError(f"seed={self.seed!r}: must be a non-negative integer or None")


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
