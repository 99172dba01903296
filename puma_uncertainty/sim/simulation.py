"""The pybullet PUMA-560 (or any arm) with the paper's three uncertainties injected (ROS-free).

The arm is ``SimConfig.arm``, an :class:`~puma_uncertainty.robot.arms.ArmSpec` (``resolve_arm``:
the PUMA-560 by default, an example-robot-data arm such as ``ur5`` or ``panda``, or any URDF):
its URDF, joint names (any number of revolute joints), base, tool and F/T-sensor frames, home
and tool mass; what follows says PUMA and ``tool0`` but holds for every arm alike.

How the noise enters (docs/ARCHITECTURE.md conventions, SI units, base frame = pybullet world):

* **Control** (eq. 1): the simulation keeps a Cartesian set-point of the tool position, q^m.
  Every control period T the commanded displacement dq^c = v^c T is perturbed by
  ``uncertainty.control.ControlModel.perturb`` (``noise_model="sde"``: + sigma_m sqrt(|dq^c|)
  N(0, I)), or by the classical velocity cone ``UniformConeModel.matched(sigma_m, L_ref)`` (same
  lateral second moment at the path length L_ref), and added to q^m.  A dead-beat resolved-rate
  controller with damped least squares (``sim.control``) drives the joints (pybullet velocity
  motors with the URDF's effort limits) so that the true ``tool0`` reaches q^m at the end of each
  period: the tracking error is orders of magnitude below sigma_m sqrt(s) (linearisation and
  solver errors, ~1e-7 m).  So the true tool position accumulates variance sigma_m^2 per metre of
  commanded path, per axis.  The orientation set-point is held (tool pointing down at home) or
  turned by the commanded angular velocity, without noise.  The noise-free commanded position
  q^c is kept beside q^m (:attr:`commanded_position`).
* **Sensor**: :meth:`measure` draws measured = true + N(0, sigma_c^2 I) on the tool position
  (``SensorModel``, optional rounding to the ``quantization`` grid), N(0, sigma_c_orientation^2 I)
  [rad] as a rotation vector on its orientation, and the joint positions consistent with it:
  q_meas = q_true + J^+(q_true) [dp; dtheta] (the noisy joints whose forward kinematics give the
  noisy pose to first order; exact inverse away from singularities).  Joint velocities and
  efforts are reported noise-free.  The wrench gets N(0, sigma_force^2 I) and
  N(0, sigma_torque^2 I).
* **Environment** (eq. 5): on every reset each fixture's real position is its nominal one plus
  ``EnvironmentModel(sigma_w0, sigma_w, sensed_point).sample_offset(nominal)``: variance per
  axis sigma_w0^2 + integral of sigma_w^2 along the segment from the sensed point to the
  fixture's reference point.  sigma_w is a constant, ``sigma_w + sigma_w_slope * distance to the
  sensed point``, or any callable given to :class:`SimConfig`.

Random numbers: one ``numpy.random.SeedSequence(seed)`` spawns three Generators (control,
sensor, environment), each drawn in a fixed order (control: per control step while moving;
sensor: per :meth:`measure`; environment: per reset, fixtures in order), so that the same seed
and the same calls give bit-identical results, and measuring more often does not change the
motion.  :meth:`reset` rebuilds the pybullet world from scratch for the same reason.

Timing: physics steps of 1/physics_rate; control every physics_rate/control_rate steps.
Commands carry a start time [s, sim]: they are queued and take effect at the first control step
at or after it (``None`` = now).  A velocity command stays in force until the next command takes
effect or ``timeout`` after its own start time, then the arm holds still.  The set-point
generator reaches a commanded velocity with at most ``max_tool_acceleration`` (the commanded
path stays a straight line; only its speed profile is ramped), so that the arm's dynamics, with
the URDF's effort limits, can follow q^m exactly; path lengths s are those of this ramped
command (:attr:`path_length`, :attr:`commanded_position`).

Guarded move (``guard_*``, like a force-threshold stop in the robot's own controller): when
enabled, the first wrench reading (:meth:`measure` / :meth:`measure_lists`) whose measured F_z
exceeds the threshold trips it; ``guard_delay`` later the queued commands from then on are
dropped and ``guard_velocity`` is commanded (zero: stop; along the approach under ``compliant``:
hold the force v / admittance).  The threshold is ``guard_force``, plus, with
``guard_bias_samples`` N > 0, the sensor's bias: the mean measured F_z of the first N readings
after arming (what a wrist sensor is biased with at rest before a guarded move; they cannot trip
it).  The reaction is in simulation time, so it is the same at any pace and whatever the latency
of whoever watches the force.  The guard trips once; :meth:`reset` and a change of a ``guard_*``
field arm it again; :attr:`guard_trip` says when it tripped, :attr:`guard_bias` the bias taken.

Wrench convention: ``wrench()`` is the wrench the arm side of the F/T sensor exerts on everything
beyond it (the tool), expressed in the ``ft_sensor`` frame, torque about that frame's origin.  At
rest without contact it holds the tool's weight: |F| = m_tool g, pointing up.  In quasi-static
contact it equals the force the tool exerts on the environment minus the tool's weight, so that
pressing on the table with a normal force N reads F_z = N - m_tool g along the sensor's z (tool
pointing down: z into the table).  pybullet reports the joint reaction about the child's centre
of mass; it is moved to the sensor origin here.

The sensor is sampled at the control-period boundaries, as a controller reads its wrist sensor
at its servo tick before computing the command: a reading between two ticks is the sample of
the latest one (at most one control period old).  Bullet's velocity motors reach each tick's new
joint velocities within one physics step, and in that step and the next the sensor carries the
tool's inertial force: up to 13 N with the control noise at 0.2 m/s (0.01 N three and four steps
after the tick).  A reading there tripped the velocity-profile guard far from any contact.
"""
from __future__ import annotations

import functools
import heapq
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import pybullet as p

from puma_uncertainty.robot import puma560
from puma_uncertainty.robot.arms import ArmSpec, resolve_arm
from puma_uncertainty.sim.control import ContactPatch, ResolvedRateController, damper_velocity, quaternion_error
from puma_uncertainty.sim.fixtures import PUMA_HOME_TOOL, Fixture, arm_fixtures, default_fixtures
from puma_uncertainty.uncertainty.control import ControlModel, UniformConeModel
from puma_uncertainty.uncertainty.environment import EnvironmentModel
from puma_uncertainty.uncertainty.sensor import SensorModel

__all__ = ["HOME", "ContactState", "FixtureState", "Measurement", "PumaSimulation", "SimConfig"]

HOME = (0.0, math.pi / 4, -math.pi, 0.0, -math.pi / 4, 0.0)
"""Home configuration [rad]: qn with the wrist pitched so the tool points straight down
(tool0 at about (0.596, -0.150, 0.468) m, orientation Ry(pi))."""

JOINT_NAMES = puma560.JOINT_NAMES
"""The PUMA-560's joints; another arm's are :attr:`ArmSpec.joint_names` (``PumaSimulation.joint_names``)."""
NOISE_MODELS = ("sde", "uniform_cone")
MESH_MARGIN = 0.0


@functools.lru_cache(maxsize=1)
def puma_arm() -> ArmSpec:
    """The PUMA-560's :class:`ArmSpec` (urdf/puma560.urdf), the default arm."""
    return resolve_arm("puma560")


@dataclass
class SimConfig:
    """Everything the simulation is built from (SI units).  See config/puma_sim.yaml for the node.

    ``arm``: which arm (``robot.arms.resolve_arm``; None = the PUMA-560).  ``home``,
    ``sensed_point`` and ``fixtures`` left None take the arm's (:meth:`resolved`): its tool-down
    home, its home tool tip, and its default world: ``default_fixtures()`` for the PUMA,
    :func:`~puma_uncertainty.sim.fixtures.arm_fixtures` (the PUMA's world moved with the home tool
    tip) for the other catalogued arms, none for an arm from a URDF path (its geometry is unknown:
    give the fixtures).
    """

    physics_rate: float = 1000.0          # [Hz]
    control_rate: float = 250.0           # [Hz], physics_rate / control_rate must be an integer
    gui: bool = False
    arm: ArmSpec | None = None            # None: the PUMA-560
    home: Sequence[float] | None = None   # [rad], None: the arm's home (HOME for the PUMA)
    # sensor
    sigma_c: float = 2e-4                 # [m], std dev per axis of the measured tool position
    sigma_c_orientation: float = 0.0      # [rad], std dev per axis of the measured orientation
    quantization: float = 0.0             # [m], grid step of the measured tool position (0: none)
    sigma_force: float = 0.1              # [N]
    sigma_torque: float = 0.005           # [N m]
    # control
    sigma_m: float = 3e-3                 # [m^(1/2)]
    noise_model: str = "sde"              # "sde" | "uniform_cone"
    cone_reference_length: float = 0.127  # [m], where the cone's lateral variance equals sigma_m^2 L
    # environment
    sigma_w0: float = 0.0                 # [m]
    sigma_w: float | Callable[[np.ndarray], float] = 0.0   # [m^(1/2)]
    sigma_w_slope: float = 0.0            # [m^(-1/2)]: sigma_w grows by this per metre from sensed_point
    sensed_point: Sequence[float] | None = None  # [m], None: the arm's home tool tip
    fixtures: Sequence[Fixture] | None = None    # None: the arm's default world (arm_fixtures)
    # contact and compliance
    compliant: bool = False
    admittance: float = 1e-3              # [m/(N s)]
    friction_coefficient: float = 0.3     # mu
    contact_stiffness: float = 5e4        # [N/m], per contact point
    contact_damping: float = 50.0         # [N s/m], per contact point
    # command limits
    cmd_vel_timeout: float = 0.5          # [s]
    max_tool_speed: float = 0.5           # [m/s]
    max_tool_angular_speed: float = 1.0   # [rad/s]
    max_tool_acceleration: float = 5.0    # [m/s^2], of the set-point generator
    max_tool_angular_acceleration: float = 20.0  # [rad/s^2]
    # guarded move: the controller's own reaction to a contact (a force-threshold stop), in
    # simulation time whatever the pace and whoever commands (measure_lists)
    guard_enabled: bool = False
    guard_force: float = 0.0              # [N], a measured F_z (sensor frame) above it (+ bias) trips the guard
    guard_bias_samples: int = 0           # readings averaged into the bias after arming (0: no bias)
    guard_delay: float = 0.02             # [s], from the tripping reading to the reaction
    guard_velocity: Sequence[float] = (0.0, 0.0, 0.0)  # [m/s], base frame, commanded at the reaction
    dls_damping: float = 0.05
    dls_threshold: float = 0.05
    seed: int | None = 0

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


def home_tool_position(spec: ArmSpec) -> tuple[float, float, float]:
    """The arm's tool tip at its home [m] (for the PUMA the rounded :data:`PUMA_HOME_TOOL`)."""
    if spec == puma_arm():
        return PUMA_HOME_TOOL
    from puma_uncertainty.robot.arm_kinematics import ArmKinematics

    with ArmKinematics(spec) as kin:
        return tuple(float(v) for v in kin.fk(spec.home_array)[:3, 3])  # type: ignore[return-value]


def default_world(spec: ArmSpec, tool_home: Sequence[float] | None = None) -> tuple[Fixture, ...]:
    """The fixtures an arm gets by default (:class:`SimConfig`): the PUMA's world, moved with the
    home tool tip for the other catalogued arms; none for an arm from a URDF path."""
    if spec == puma_arm():
        return default_fixtures()
    if not spec.catalogued:
        return ()
    return arm_fixtures(home_tool_position(spec) if tool_home is None else tool_home)


def home_problem(spec: ArmSpec, home: Sequence[float]) -> str | None:
    """Why ``home`` [rad] is no home configuration of ``spec`` (None when it is one)."""
    n = spec.n_joints
    try:
        q = np.asarray(home, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        return f"home={home!r}: must be {n} finite joint angles [rad]"
    if q.shape != (n,):
        return (f"home: expected {n} joint angles [rad] for {spec.name} "
                f"({', '.join(spec.joint_names)}), got {len(q)}")
    if not np.all(np.isfinite(q)):
        return f"home={list(home)!r}: must be finite [rad]"
    if np.any(q <= spec.lower_array) or np.any(q >= spec.upper_array):
        return f"home={list(home)!r}: outside the joint limits of {spec.name}"
    return None


@dataclass(frozen=True)
class Measurement:
    """One noisy reading at ``time`` [s]: joints [rad, rad/s, N m], tool pose [m, xyzw], wrench."""

    time: float
    joint_positions: np.ndarray
    joint_velocities: np.ndarray
    joint_efforts: np.ndarray
    tool_position: np.ndarray
    tool_orientation: np.ndarray
    wrench: np.ndarray


@dataclass(frozen=True)
class ContactState:
    """Contacts of the arm with the fixtures after the last physics step.

    ``force``: total contact force on the arm [N] (base frame); ``normal_force``: sum of the
    normal forces [N]; ``patches``: per common normal; ``fixtures``: names touched.
    """

    in_contact: bool
    normal_force: float
    force: np.ndarray
    patches: tuple[ContactPatch, ...]
    fixtures: tuple[str, ...]
    points: int


@dataclass(frozen=True)
class FixtureState:
    name: str
    nominal: Fixture
    true: Fixture
    offset: np.ndarray


@dataclass(order=True)
class _Command:
    step: int
    seq: int
    kind: str = field(compare=False)
    payload: Any = field(compare=False)


def _quat_multiply(a: Sequence[float], b: Sequence[float]) -> tuple[float, float, float, float]:
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz)


def _rotvec_quat(w: Sequence[float]) -> tuple[float, float, float, float]:
    angle = math.sqrt(w[0] ** 2 + w[1] ** 2 + w[2] ** 2)
    if angle < 1e-15:
        return (0.5 * w[0], 0.5 * w[1], 0.5 * w[2], 1.0)
    s = math.sin(angle / 2.0) / angle
    return (w[0] * s, w[1] * s, w[2] * s, math.cos(angle / 2.0))


def _normalize(q: Sequence[float]) -> tuple[float, float, float, float]:
    n = math.sqrt(sum(x * x for x in q))
    return tuple(x / n for x in q)  # type: ignore[return-value]


class PumaSimulation:
    """The simulated PUMA-560 on a table with fixtures; see the module docstring.

    Typical use::

        sim = PumaSimulation(SimConfig(seed=1))
        sim.set_tool_velocity([0.05, 0, 0], start_time=sim.time + 0.01, timeout=1.0)
        sim.step(1000)
        pos, quat = sim.tool_pose()
        sim.close()
    """

    def __init__(self, config: SimConfig | None = None) -> None:
        self.config = config if config is not None else SimConfig()
        self.config.validate()
        self._cid = p.connect(p.GUI if self.config.gui else p.DIRECT)
        if self._cid < 0:
            raise RuntimeError("pybullet: cannot connect (GUI requested without a display?)")
        try:
            self._step = 0
            self._seq = 0
            self._rngs: list[np.random.Generator] = []
            self._seed_streams(self.config.seed)
            self.reset(keep_time=True)
        except BaseException:
            self.close()  # a failed start leaves no physics server behind
            raise

    # ------------------------------------------------------------------ set-up

    def _seed_streams(self, seed: int | None) -> None:
        children = np.random.SeedSequence(seed).spawn(3)
        self._rngs = [np.random.default_rng(s) for s in children]

    @property
    def rng_control(self) -> np.random.Generator:
        return self._rngs[0]

    @property
    def rng_sensor(self) -> np.random.Generator:
        return self._rngs[1]

    @property
    def rng_environment(self) -> np.random.Generator:
        return self._rngs[2]

    def _build_models(self) -> None:
        c = self.config
        self._sensor = SensorModel(c.sigma_c, c.quantization)
        self._sigma_c = float(self._sensor.sigma_c)   # measure_lists: the sensor's noise in plain floats
        if c.noise_model == "sde":
            self._noise: ControlModel | UniformConeModel = ControlModel(c.sigma_m)
        else:
            self._noise = UniformConeModel.matched(c.sigma_m, c.cone_reference_length, dim=3)
        self._noise_on = c.sigma_m > 0.0
        # The scalar SDE noise is applied inline in the control step (hot path).
        self._sde_sigma = float(c.sigma_m) if (self._noise_on and c.noise_model == "sde") else None

    def environment_model(self) -> EnvironmentModel:
        c = self.config
        sensed = np.asarray(c.sensed_point, dtype=float)
        if callable(c.sigma_w):
            sigma_w: Any = c.sigma_w
        elif c.sigma_w_slope > 0.0:
            base, slope = float(c.sigma_w), float(c.sigma_w_slope)
            sigma_w = lambda q: base + slope * float(np.linalg.norm(np.asarray(q) - sensed))  # noqa: E731
        else:
            sigma_w = float(c.sigma_w)
        constant_zero = not callable(sigma_w) and sigma_w == 0.0
        return EnvironmentModel(c.sigma_w0, sigma_w, None if constant_zero else sensed)

    def reset(self, seed: int | None = None, keep_time: bool = False) -> None:
        """Back to ``home`` with the fixtures re-drawn from their uncertainty; the queue cleared.

        ``seed``: restart the random streams from it (``None``: continue them, so that fixtures are
        drawn anew).  ``keep_time``: continue the simulation clock (the node keeps /clock
        monotonic), else restart it at 0.  The pybullet world is rebuilt from scratch.
        """
        self.config = self.config.resolved()
        c = self.config
        c.validate()
        self._joint_cache: tuple[int, Any] | None = None
        self._link_cache: tuple[int, Any] | None = None
        self._ft_sample: tuple[int, Any] | None = None
        self._last_truth: Measurement | tuple | None = None
        self._arm_guard()
        if seed is not None:
            c.seed = seed
            self._seed_streams(seed)
        if not keep_time:
            self._step = 0
        self._build_models()
        self._dt = 1.0 / c.physics_rate
        self._decimation = int(round(c.physics_rate / c.control_rate))
        self._period = self._dt * self._decimation
        cid = self._cid
        p.resetSimulation(physicsClientId=cid)
        p.setPhysicsEngineParameter(fixedTimeStep=self._dt, numSubSteps=0, deterministicOverlappingPairs=1,
                                    physicsClientId=cid)
        p.setGravity(0.0, 0.0, float(puma560.GRAVITY[2]), physicsClientId=cid)
        if c.gui:
            p.configureDebugVisualizer(p.COV_ENABLE_GUI, 0, physicsClientId=cid)
        spec = self.spec = c.spec
        try:
            self._robot = p.loadURDF(str(spec.urdf), useFixedBase=True,
                                     flags=p.URDF_USE_INERTIA_FROM_FILE | p.URDF_USE_IMPLICIT_CYLINDER,
                                     physicsClientId=cid)
        except p.error as error:
            raise ValueError(f"robot {spec.name!r}: pybullet cannot load {spec.urdf} ({error})") from None
        self._index: dict[str, int] = {}
        self._link_index: dict[str, int] = {spec.base_link: -1}
        movable: list[int] = []
        for j in range(p.getNumJoints(self._robot, physicsClientId=cid)):
            info = p.getJointInfo(self._robot, j, physicsClientId=cid)
            self._index[info[1].decode()] = j
            self._link_index[info[12].decode()] = j
            if info[2] != p.JOINT_FIXED:
                movable.append(j)
        missing = [n for n in spec.joint_names + (spec.sensor_joint,) if n not in self._index]
        missing += [n for n in (spec.tool_link, spec.sensor_link) if n not in self._link_index]
        if missing:
            raise ValueError(f"robot {spec.name!r}: {', '.join(map(repr, missing))} not found in {spec.urdf}")
        self.joint_names: tuple[str, ...] = tuple(spec.joint_names)
        self.n_joints = len(self.joint_names)
        self._joints = [self._index[name] for name in self.joint_names]
        if sorted(movable) != sorted(self._joints):
            raise ValueError(f"robot {spec.name!r}: movable joints off the chain {list(self.joint_names)} in "
                             f"{spec.urdf}")
        # pybullet's Jacobian columns follow its own order of the movable joints.
        self._dofs = sorted(movable)
        self._column = [self._dofs.index(j) for j in self._joints]
        self._columns_in_order = self._column == list(range(self.n_joints))
        self._tool = self._link_index[spec.tool_link]
        self._ft_joint = self._index[spec.sensor_joint]
        self._ft_link = self._ft_joint   # pybullet: a joint's child link has the joint's index
        infos = [p.getJointInfo(self._robot, j, physicsClientId=cid) for j in self._joints]
        # A continuous joint (pybullet: lower > upper) has no limits.
        self.joint_lower = np.array([i[8] if i[8] <= i[9] else -math.inf for i in infos])
        self.joint_upper = np.array([i[9] if i[8] <= i[9] else math.inf for i in infos])
        self.effort_limit = np.array([i[10] for i in infos])
        self.velocity_limit = np.array([i[11] for i in infos])
        self._forces = self.effort_limit.tolist()
        p.enableJointForceTorqueSensor(self._robot, self._ft_joint, True, physicsClientId=cid)
        dyn = p.getDynamicsInfo(self._robot, self._ft_link, physicsClientId=cid)
        self._ft_com = np.array(dyn[3])
        self._ft_com_rot = np.array(p.getMatrixFromQuaternion(dyn[4])).reshape(3, 3)
        self._ft_com_rot_identity = bool(np.array_equal(self._ft_com_rot, np.eye(3)))
        self._ft_com_list = self._ft_com.tolist()
        for link in range(-1, p.getNumJoints(self._robot, physicsClientId=cid)):
            p.changeDynamics(self._robot, link, linearDamping=0.0, angularDamping=0.0, jointDamping=0.0,
                             physicsClientId=cid)
        # From the URDF's tree: pybullet's link indices need not put the tool after the sensor.
        self.tool_mass_beyond_sensor = float(spec.tool_mass)
        self._controller = ResolvedRateController(self.joint_lower, self.joint_upper, self.velocity_limit,
                                                  damping=c.dls_damping, threshold=c.dls_threshold)
        home = np.asarray(c.home, dtype=float)
        for j, q in zip(self._joints, home):
            p.resetJointState(self._robot, j, float(q), 0.0, physicsClientId=cid)
        p.setJointMotorControlArray(self._robot, self._joints, p.VELOCITY_CONTROL,
                                    targetVelocities=[0.0] * self.n_joints, forces=self._forces, physicsClientId=cid)
        self._build_fixtures()
        self._apply_contact_dynamics()
        # command state
        self._queue: list[_Command] = []
        self._mode = "joints"          # "joints" (hold/trajectory) | "cartesian"
        self._q_hold = home.copy()
        self._trajectory: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._velocity = np.zeros(3)
        self._angular = np.zeros(3)
        self._v_eff = np.zeros(3)     # the ramped command actually applied
        self._w_eff = np.zeros(3)
        self._ramping = False
        self._velocity_until: int | None = None
        self._moving = False
        self._setpoint = [0.0, 0.0, 0.0]     # q^m [m] (plain floats: hot path)
        self._commanded = [0.0, 0.0, 0.0]    # q^c [m]
        self._orientation_setpoint = (0.0, 0.0, 0.0, 1.0)
        self._path_length = 0.0
        self._last_control_step = -1
        self.damper_state = "free"
        self._controller.invalidate()

    def _build_fixtures(self) -> None:
        c, cid = self.config, self._cid
        env = self.environment_model()
        self._fixture_states: list[FixtureState] = []
        self._fixture_bodies: dict[int, str] = {}
        for nominal in c.fixtures:
            offset = env.sample_offset(np.asarray(nominal.position, dtype=float), self.rng_environment)
            true = nominal.moved(offset)
            self._fixture_states.append(FixtureState(nominal.name, nominal, true, offset))
            yaw_q = (0.0, 0.0, math.sin(true.yaw / 2.0), math.cos(true.yaw / 2.0))
            cy, sy = math.cos(true.yaw), math.sin(true.yaw)
            for kind, geometry, centre in true.pieces():
                if kind == "box":
                    shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=list(geometry), physicsClientId=cid)
                    visual = p.createVisualShape(p.GEOM_BOX, halfExtents=list(geometry),
                                                 rgbaColor=[0.6, 0.45, 0.3, 1.0], physicsClientId=cid) if c.gui else -1
                else:
                    verts = np.asarray(geometry).tolist()
                    shape = p.createCollisionShape(p.GEOM_MESH, vertices=verts, physicsClientId=cid)
                    visual = p.createVisualShape(p.GEOM_MESH, vertices=verts, rgbaColor=[0.3, 0.5, 0.7, 1.0],
                                                 physicsClientId=cid) if c.gui else -1
                world = np.asarray(true.position) + np.array([cy * centre[0] - sy * centre[1],
                                                              sy * centre[0] + cy * centre[1], centre[2]])
                body = p.createMultiBody(0.0, shape, visual, basePosition=world.tolist(),
                                         baseOrientation=yaw_q, physicsClientId=cid)
                if kind == "mesh":
                    # Convex hulls get an outward collision margin (~1 mm) by default: the
                    # surface must be where the polygon says.
                    p.changeDynamics(body, -1, collisionMargin=MESH_MARGIN, physicsClientId=cid)
                self._fixture_bodies[body] = nominal.name

    def _apply_contact_dynamics(self) -> None:
        c, cid = self.config, self._cid
        for body in self._fixture_bodies:
            p.changeDynamics(body, -1, lateralFriction=c.friction_coefficient, spinningFriction=0.0,
                             rollingFriction=0.0, contactStiffness=c.contact_stiffness,
                             contactDamping=c.contact_damping, restitution=0.0, physicsClientId=cid)
        # Bullet multiplies the two bodies' friction coefficients: the arm's 1 leaves mu.
        for link in range(-1, p.getNumJoints(self._robot, physicsClientId=cid)):
            p.changeDynamics(self._robot, link, lateralFriction=1.0, restitution=0.0, physicsClientId=cid)

    def configure(self, **changes: Any) -> None:
        """Change fields of the configuration.  Noise, compliance and limits apply at once,
        friction and contact stiffness too; the world (fixtures, home, rates, environment) at
        the next :meth:`reset`.  Raises ValueError (and keeps the old values) for a bad one."""
        for name in changes:
            if not hasattr(self.config, name):
                raise ValueError(f"unknown simulation parameter {name!r}")
        candidate = replace(self.config, **changes)
        candidate.validate()
        for name in ("physics_rate", "control_rate", "gui"):
            if name in changes and changes[name] != getattr(self.config, name):
                if name == "gui":
                    raise ValueError("gui: can only be chosen when the simulation starts")
        self.config = candidate
        if any(name.startswith("guard_") for name in changes):
            self._arm_guard()   # a changed guard is armed again
        self._build_models()
        if {"friction_coefficient", "contact_stiffness", "contact_damping"} & changes.keys():
            self._apply_contact_dynamics()

    def close(self) -> None:
        if self._cid is not None and self._cid >= 0:
            try:
                p.disconnect(physicsClientId=self._cid)
            except p.error:
                pass
            self._cid = -1

    def __enter__(self) -> PumaSimulation:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ time

    @property
    def time(self) -> float:
        """Simulation time [s]."""
        return self._step * self._dt

    @property
    def step_count(self) -> int:
        return self._step

    @property
    def dt(self) -> float:
        return self._dt

    @property
    def control_period(self) -> float:
        return self._period

    def _to_step(self, t: float | None) -> int:
        if t is None or t <= 0.0:
            return self._step
        return max(self._step, int(math.ceil(t / self._dt - 1e-6)))

    # ------------------------------------------------------------------ commands

    def set_tool_velocity(self, linear: Sequence[float], angular: Sequence[float] = (0.0, 0.0, 0.0),
                          start_time: float | None = None, timeout: float | None = None) -> bool:
        """Command the tool velocity [m/s] and angular velocity [rad/s] (base frame) from ``start_time``.

        ``start_time`` [s, sim] ``None`` or <= 0: now; in the future: queued.  ``timeout`` [s]
        after the start time the arm holds still (default ``cmd_vel_timeout``).  Non-finite
        values raise ValueError; speeds above ``max_tool_speed`` / ``max_tool_angular_speed`` are
        scaled down to the limit: the return value says whether that happened.
        """
        v = np.asarray(linear, dtype=float).reshape(-1)
        w = np.asarray(angular, dtype=float).reshape(-1)
        if v.shape != (3,) or w.shape != (3,):
            raise ValueError(f"tool velocity must be 3 + 3 numbers, got {linear!r}, {angular!r}")
        if not (np.all(np.isfinite(v)) and np.all(np.isfinite(w))):
            raise ValueError(f"tool velocity must be finite, got linear={v.tolist()!r} angular={w.tolist()!r}")
        if start_time is not None and not math.isfinite(start_time):
            raise ValueError(f"start_time={start_time!r}: must be finite")
        timeout = self.config.cmd_vel_timeout if timeout is None else float(timeout)
        if not (math.isfinite(timeout) and timeout > 0.0):
            raise ValueError(f"timeout={timeout!r}: must be positive")
        clamped = False
        speed = float(np.linalg.norm(v))
        if speed > self.config.max_tool_speed:
            v = v * (self.config.max_tool_speed / speed)
            clamped = True
        rate = float(np.linalg.norm(w))
        if rate > self.config.max_tool_angular_speed:
            w = w * (self.config.max_tool_angular_speed / rate)
            clamped = True
        start = self._to_step(start_time)
        # The timeout counts from the command's own stamp (a stale command expires at once).
        stamped = start if start_time is None or start_time <= 0.0 else int(math.ceil(start_time / self._dt - 1e-6))
        until = stamped + max(1, int(math.ceil(timeout / self._dt - 1e-6)))
        self._push(start, "velocity", (v, w, until))
        return clamped

    def stop(self, start_time: float | None = None) -> None:
        """Hold still from ``start_time`` (a zero velocity command)."""
        self.set_tool_velocity((0.0, 0.0, 0.0), start_time=start_time)

    def set_joint_targets(self, positions: Sequence[Sequence[float]] | Sequence[float],
                          times: Sequence[float] | float = 2.0, names: Sequence[str] | None = None,
                          start_time: float | None = None) -> bool:
        """A joint-space move through ``positions`` [rad] (k, len(names)) reached at ``times`` [s]
        after ``start_time`` (strictly increasing, > 0), linear in joint space; joints not named
        hold their positions.  Executed without injected noise; afterwards the arm holds the last
        point until a velocity command (whose set-point then starts at the reached tool pose).
        Raises ValueError for unknown names, mismatched lengths, non-finite values, positions
        outside the joint limits or times not increasing.  Returns True when some segment is
        faster than the joint velocity limits (it is then executed at the limits, late).
        """
        joint_names = self.joint_names
        names = list(joint_names) if names is None else list(names)
        unknown = [n for n in names if n not in joint_names]
        if unknown:
            raise ValueError(f"unknown joint names {unknown!r}; expected some of {list(joint_names)!r}")
        if len(set(names)) != len(names):
            raise ValueError(f"duplicate joint names in {names!r}")
        pts = np.asarray(positions, dtype=float)
        if pts.ndim == 1:
            pts = pts.reshape(1, -1)
        if pts.ndim != 2 or pts.shape[1] != len(names):
            raise ValueError(f"positions have shape {pts.shape}, expected (k, {len(names)}) for joints {names!r}")
        t = np.atleast_1d(np.asarray(times, dtype=float))
        if t.shape != (pts.shape[0],):
            raise ValueError(f"{t.shape[0]} times for {pts.shape[0]} trajectory points")
        if not (np.all(np.isfinite(pts)) and np.all(np.isfinite(t))):
            raise ValueError("trajectory positions and times must be finite")
        if t[0] <= 0.0 or np.any(np.diff(t) <= 0.0):
            raise ValueError(f"trajectory times {t.tolist()!r} must be positive and strictly increasing")
        idx = [joint_names.index(n) for n in names]
        lower, upper = self.joint_lower[idx], self.joint_upper[idx]
        bad = np.any((pts < lower) | (pts > upper), axis=0)
        if np.any(bad):
            which = [names[i] for i in np.flatnonzero(bad)]
            raise ValueError(f"trajectory positions outside the joint limits for {which!r}")
        start = self._to_step(start_time)
        self._push(start, "trajectory", (np.array(idx), pts, t))
        # Speed check against the limits (from the previous point; the first from nothing known).
        steps = np.diff(pts, axis=0) / np.diff(t)[:, None] if len(t) > 1 else np.zeros((0, len(idx)))
        return bool(np.any(np.abs(steps) > self.velocity_limit[idx]))

    def _push(self, step: int, kind: str, payload: Any) -> None:
        self._seq += 1
        heapq.heappush(self._queue, _Command(step, self._seq, kind, payload))

    @property
    def guard_trip(self) -> tuple[float, float] | None:
        """(time [s], F_z [N]) of the reading that tripped the guard since it was armed (by
        :meth:`reset` or a change of a ``guard_*`` field), None if it has not tripped."""
        return self._guard_trip

    @property
    def guard_bias(self) -> float | None:
        """The bias [N] the guard took since it was armed (``guard_bias_samples`` readings), 0
        without bias samples, None while it is being taken."""
        n = self.config.guard_bias_samples
        return self._guard_bias_sum / n if self._guard_bias_n >= n > 0 else (0.0 if n == 0 else None)

    @property
    def guard_threshold(self) -> float | None:
        """The F_z [N] above which a reading trips the guard now (None while the bias is taken)."""
        bias = self.guard_bias
        return None if bias is None else bias + self.config.guard_force

    def _arm_guard(self) -> None:
        self._guard_trip: tuple[float, float] | None = None
        self._guard_bias_sum = 0.0
        self._guard_bias_n = 0

    def _guard_reading(self, force_z: float) -> None:
        """One measured F_z for the armed, untripped guard: into the bias, or tested."""
        if self._guard_bias_n < self.config.guard_bias_samples:
            self._guard_bias_sum += force_z   # (in reading order: a client's sum gives the same float)
            self._guard_bias_n += 1
        elif force_z > self.guard_threshold:
            self._trip_guard(force_z)

    def _trip_guard(self, force_z: float) -> None:
        """The guard's reaction: the queued commands from ``guard_delay`` on are dropped (those
        before it still run) and ``guard_velocity`` takes effect then, held like a cmd_vel."""
        self._guard_trip = (self.time, force_z)
        react = self.time + self.config.guard_delay
        step = self._to_step(react)
        self._queue = [cmd for cmd in self._queue if cmd.step < step]
        heapq.heapify(self._queue)
        self.set_tool_velocity(self.config.guard_velocity, start_time=react if react > 0.0 else None)

    def clear_commands(self) -> None:
        """Drop the queued commands and hold still now."""
        self._queue.clear()
        self.stop()

    @property
    def pending_commands(self) -> int:
        return len(self._queue)

    def _activate(self) -> None:
        queue = self._queue
        while queue and queue[0].step <= self._step:
            cmd = heapq.heappop(queue)
            if cmd.kind == "velocity":
                v, w, until = cmd.payload
                if self._mode != "cartesian":
                    self._enter_cartesian()
                was_moving = self._moving
                self._velocity, self._angular, self._velocity_until = v, w, until
                self._moving = bool(np.any(v != 0.0) or np.any(w != 0.0))
                self._ramping = True
                if self._moving and not was_moving and isinstance(self._noise, UniformConeModel):
                    self._noise.begin_move(self.rng_control)
            else:
                idx, pts, t = cmd.payload
                q_now = self.joint_positions()
                full = np.tile(q_now, (len(t) + 1, 1))
                for row in range(len(t)):
                    full[row + 1] = full[row]
                    full[row + 1, idx] = pts[row]
                times = self._step + np.concatenate([[0.0], t]) / self._dt
                self._trajectory = (times, full, np.zeros(0))
                self._mode = "joints"
                self._q_hold = full[-1].copy()
                self._velocity = np.zeros(3)
                self._angular = np.zeros(3)
                self._v_eff = np.zeros(3)
                self._w_eff = np.zeros(3)
                self._ramping = False
                self._moving = False

    def _enter_cartesian(self) -> None:
        pos, quat = self.tool_pose()
        self._setpoint = pos.tolist()
        self._commanded = pos.tolist()
        self._orientation_setpoint = tuple(quat)
        self._mode = "cartesian"
        self._trajectory = None

    # ------------------------------------------------------------------ stepping

    def step(self, n: int = 1) -> None:
        """Advance ``n`` physics steps (control every ``physics_rate / control_rate`` of them)."""
        if n < 0:
            raise ValueError(f"n={n!r}: must be >= 0")
        stepper = p.stepSimulation
        cid = self._cid
        dec = self._decimation
        remaining = int(n)
        while remaining > 0:
            phase = self._step % dec
            if phase == 0 and self._last_control_step != self._step:
                self._control()
                self._last_control_step = self._step
            k = min(remaining, dec - phase)
            for _ in range(k):
                stepper(physicsClientId=cid)
            self._step += k
            remaining -= k

    def _control(self) -> None:
        # The hot path (250 Hz): plain floats, numpy only for the 6 x n products (whose BLAS
        # rounding the results keep).
        self._sensor_sample()   # the wrist sensor's sample of this tick, before the new command
        if self._queue and self._queue[0].step <= self._step:
            self._activate()
        period = self._period
        q = [s[0] for s in self._joint_states()]
        controller = self._controller
        if self._mode == "joints":
            target = self._q_hold
            if self._trajectory is not None:
                times, full, _ = self._trajectory
                nxt = self._step + self._decimation
                if nxt >= times[-1]:
                    self._trajectory = None
                else:
                    target = np.array([np.interp(nxt, times, full[:, j]) for j in range(self.n_joints)])
            inv = 1.0 / period
            qdot = controller.limit(q, [(a - b) * inv for a, b in zip(target.tolist(), q)], period)
        else:
            c = self.config
            if self._velocity_until is not None and self._step >= self._velocity_until:
                self._velocity = np.zeros(3)
                self._angular = np.zeros(3)
                self._velocity_until = None
                self._moving = False
                self._ramping = True
            link = self._tool_link()
            pos, quat = link[4], link[5]
            if self._ramping:
                self._ramp(period)
            v = self._v_eff
            if c.compliant:
                contact = self.contact()
                v, self.damper_state = damper_velocity(v, contact.patches, c.friction_coefficient, c.admittance)
            else:
                self.damper_state = "free"
            if self._ramping or self._moving or c.compliant:
                vx, vy, vz = v.tolist()
                dx, dy, dz = vx * period, vy * period, vz * period
                ds = math.sqrt(dx * dx + dy * dy + dz * dz)
                if ds > 0.0:
                    if self.damper_state == "stick":
                        # Stuck inside the friction cone the tool does not move along the commanded
                        # path (eq. 1's W^m is indexed by that path): the damper's residual is the
                        # pressing-force regulation, whose contact-force chatter must not drive a
                        # random walk that creeps a stuck tool along (or into) the surfaces.
                        mx, my, mz = dx, dy, dz
                    elif self._sde_sigma is not None:
                        # ControlModel.perturb inlined in plain floats (the same operations on the
                        # same draw, bit for bit: see the tests); it is the simulation's hot path.
                        k = self._sde_sigma * math.sqrt(ds)
                        xi = self.rng_control.standard_normal(3).tolist()
                        mx, my, mz = dx + k * xi[0], dy + k * xi[1], dz + k * xi[2]
                    elif self._noise_on:
                        mx, my, mz = self._noise.perturb(np.array([dx, dy, dz]), self.rng_control).tolist()
                    else:
                        mx, my, mz = dx, dy, dz
                    sp, cp = self._setpoint, self._commanded
                    sp[0] += mx
                    sp[1] += my
                    sp[2] += mz
                    cp[0] += dx
                    cp[1] += dy
                    cp[2] += dz
                    self._path_length += ds
                wx, wy, wz = self._w_eff.tolist()
                if wx != 0.0 or wy != 0.0 or wz != 0.0:
                    self._orientation_setpoint = _normalize(_quat_multiply(
                        _rotvec_quat((wx * period, wy * period, wz * period)), self._orientation_setpoint))
            if controller.needs_jacobian(q):
                controller.set_jacobian(q, self._jacobian(q))
            sp = self._setpoint
            rot = quaternion_error(self._orientation_setpoint, quat)
            qdot = controller.track(q, [sp[0] - pos[0], sp[1] - pos[1], sp[2] - pos[2], rot[0], rot[1], rot[2]],
                                    period)
        p.setJointMotorControlArray(self._robot, self._joints, p.VELOCITY_CONTROL, targetVelocities=qdot,
                                    forces=self._forces, physicsClientId=self._cid)

    def _ramp(self, period: float) -> None:
        # The set-point generator: the commanded velocity is reached with at most
        # max_tool_acceleration (a vector rate limit), so that the arm's dynamics can follow the
        # set-point exactly; a straight-line command stays a straight line.
        c = self.config
        done = True
        for name, target, limit in (("_v_eff", self._velocity, c.max_tool_acceleration * period),
                                    ("_w_eff", self._angular, c.max_tool_angular_acceleration * period)):
            current = getattr(self, name)
            dv = target - current
            norm = math.sqrt(float(dv @ dv))
            if norm <= limit:
                setattr(self, name, target.copy())
            else:
                setattr(self, name, current + dv * (limit / norm))
                done = False
        self._ramping = not done

    def _jacobian(self, q: Sequence[float]) -> np.ndarray:
        n_dof = len(self._joints)
        zeros = [0.0] * n_dof
        if self._columns_in_order:
            qs = [float(x) for x in q]
        else:
            qs = [0.0] * n_dof
            for c, x in zip(self._column, q):
                qs[c] = float(x)
        lin, ang = p.calculateJacobian(self._robot, self._tool, [0.0, 0.0, 0.0], qs, zeros, zeros,
                                       physicsClientId=self._cid)
        jac = np.array(lin + ang)   # (6, n): rows v then omega
        return jac if self._columns_in_order else jac[:, self._column]

    # ------------------------------------------------------------------ truth

    # pybullet's answers for the state after the last physics step, kept until the next one (or a
    # reset): the control step and the measurement read the same state, once.
    def _joint_states(self) -> Any:
        cache = self._joint_cache
        if cache is not None and cache[0] == self._step:
            return cache[1]
        states = p.getJointStates(self._robot, self._joints, physicsClientId=self._cid)
        self._joint_cache = (self._step, states)
        return states

    def _tool_link(self) -> Any:
        cache = self._link_cache
        if cache is not None and cache[0] == self._step:
            return cache[1]
        link = p.getLinkState(self._robot, self._tool, computeForwardKinematics=1, physicsClientId=self._cid)
        self._link_cache = (self._step, link)
        return link

    def joint_positions(self) -> np.ndarray:
        """True joint positions [rad], in :attr:`joint_names` order."""
        return np.array([s[0] for s in self._joint_states()])

    def joint_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """True (positions [rad], velocities [rad/s], motor efforts [N m])."""
        states = self._joint_states()
        return (np.array([s[0] for s in states]), np.array([s[1] for s in states]),
                np.array([s[3] for s in states]))

    def tool_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """True tool0 pose: position [m], quaternion (x, y, z, w), base frame."""
        link = self._tool_link()
        return np.array(link[4]), np.array(link[5])

    def link_pose(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """True pose of a URDF link (the PUMA's ``base_link``, ``flange``, ``ft_sensor``, ``tool0``, ...)."""
        if name not in self._link_index:
            raise ValueError(f"unknown link {name!r}")
        index = self._link_index[name]
        if index < 0:
            pos, quat = p.getBasePositionAndOrientation(self._robot, physicsClientId=self._cid)
            return np.array(pos), np.array(quat)
        link = p.getLinkState(self._robot, index, computeForwardKinematics=1, physicsClientId=self._cid)
        return np.array(link[4]), np.array(link[5])

    def wrench(self) -> np.ndarray:
        """True wrench (Fx, Fy, Fz [N], Mx, My, Mz [N m]) in the ft_sensor frame, as the sensor
        sampled it at the latest control-period boundary (module docstring)."""
        return np.array(self._wrench_list())

    def _sensor_sample(self) -> Any:
        """The F/T sensor's raw reaction at the latest control-period boundary (module docstring):
        read when the simulation stands on a boundary it has no sample of, kept until the next one
        (after a rebuild, the first reading stands in until then)."""
        sample = self._ft_sample
        if sample is None or (self._step % self._decimation == 0 and sample[0] != self._step):
            raw = p.getJointState(self._robot, self._ft_joint, physicsClientId=self._cid)[2]
            sample = self._ft_sample = (self._step, raw)
        return sample[1]

    def _wrench_list(self) -> list[float]:
        raw = self._sensor_sample()
        if self._ft_com_rot_identity:
            fx, fy, fz, mx, my, mz = raw
        else:
            f = self._ft_com_rot @ np.array(raw[:3])
            m = self._ft_com_rot @ np.array(raw[3:])
            (fx, fy, fz), (mx, my, mz) = f.tolist(), m.tolist()
        rx, ry, rz = self._ft_com_list
        # moment about the sensor origin = moment about the centre of mass + r_com x F
        return [fx, fy, fz, mx + ry * fz - rz * fy, my + rz * fx - rx * fz, mz + rx * fy - ry * fx]

    def contact(self) -> ContactState:
        """Contacts of the arm with the fixtures (normals clustered within 20 degrees)."""
        points = p.getContactPoints(bodyA=self._robot, physicsClientId=self._cid)
        clusters: list[list[Any]] = []   # [normal sum, force sum, first normal]
        force = np.zeros(3)
        total = 0.0
        touched: set[str] = set()
        count = 0
        for pt in points:
            name = self._fixture_bodies.get(pt[2])
            if name is None:
                continue
            fn = max(0.0, float(pt[9]))
            if fn <= 0.0 and pt[8] > 0.0:
                continue  # within the contact threshold but not touching
            count += 1
            touched.add(name)
            n = np.array(pt[7])
            total += fn
            force += fn * n + pt[10] * np.array(pt[11]) + pt[12] * np.array(pt[13])
            for cl in clusters:
                if float(np.dot(cl[2], n)) > 0.94:
                    cl[0] += n * max(fn, 1e-9)
                    cl[1] += fn
                    break
            else:
                clusters.append([n * max(fn, 1e-9), fn, n])
        patches = tuple(ContactPatch(cl[0] / np.linalg.norm(cl[0]), cl[1]) for cl in clusters)
        return ContactState(count > 0, total, force, patches, tuple(sorted(touched)), count)

    def fixture_overlaps(self, margin: float = 0.0) -> list[tuple[str, str]]:
        """(fixture, link) pairs closer than ``margin`` [m] now (penetrating for 0): a world built
        into the arm at home is a configuration error (puma_sim refuses to start with one)."""
        names = {v: k for k, v in self._link_index.items()}
        out = []
        for body, fixture in self._fixture_bodies.items():
            for pt in p.getClosestPoints(self._robot, body, margin, physicsClientId=self._cid):
                if pt[8] < margin:
                    pair = (fixture, names.get(pt[3], str(pt[3])))
                    if pair not in out:
                        out.append(pair)
        return out

    @property
    def setpoint(self) -> np.ndarray:
        """The effective set-point q^m of the tool position [m] (meaningful in Cartesian mode)."""
        return np.array(self._setpoint)

    @property
    def commanded_position(self) -> np.ndarray:
        """The noise-free commanded tool position q^c [m] (same start as q^m)."""
        return np.array(self._commanded)

    @property
    def path_length(self) -> float:
        """Commanded path length s [m] accumulated since the last reset."""
        return self._path_length

    @property
    def mode(self) -> str:
        """``joints`` (holding or moving along a joint trajectory) or ``cartesian``."""
        return self._mode

    @property
    def moving(self) -> bool:
        return self._moving or self._ramping or self._trajectory is not None

    @property
    def applied_velocity(self) -> np.ndarray:
        """The commanded tool velocity after the acceleration limit [m/s] (before the damper)."""
        return self._v_eff.copy()

    def fixtures(self) -> list[FixtureState]:
        """Every fixture's nominal model, real model and offset real - nominal [m] (this reset)."""
        return list(self._fixture_states)

    def fixture(self, name: str) -> FixtureState:
        for state in self._fixture_states:
            if state.name == name:
                return state
        raise ValueError(f"unknown fixture {name!r}")

    # ------------------------------------------------------------------ measurement

    def tool_covariance(self) -> np.ndarray:
        """6x6 covariance of the measured tool pose (position [m^2], rotation vector [rad^2])."""
        cov = np.zeros((6, 6))
        cov[:3, :3] = self._sensor.covariance(3)
        cov[3:, 3:] = np.eye(3) * self.config.sigma_c_orientation**2
        return cov

    def measure(self) -> Measurement:
        """One noisy reading of the current state (draws 12 normals from the sensor stream).

        The noise-free state read for it is kept in :attr:`last_truth` (a Measurement too).
        """
        meas, _ = self.measure_lists()
        return Measurement(self.time, *(np.array(x) for x in meas))

    @property
    def last_truth(self) -> Measurement:
        """The noise-free state read by the last :meth:`measure` / :meth:`measure_lists`."""
        truth = self._last_truth
        if truth is None:
            raise RuntimeError("nothing measured yet")
        if not isinstance(truth, Measurement):
            t, values = truth
            truth = self._last_truth = Measurement(t, *(np.array(x) for x in values))
        return truth

    def measure_lists(self, guard: bool = True) -> tuple[tuple[Sequence[float], ...], tuple[Sequence[float], ...]]:
        """:meth:`measure` in plain floats (the node's publishing path: numpy costs more than the
        arithmetic on these few numbers): (measured, true), each (joint positions, velocities,
        efforts, tool position, tool quaternion xyzw, wrench) as lists or tuples of floats.  The
        same numbers as :meth:`measure` (one draw of 12 normals is the same stream as the draws
        of 3, 3 and 6 it replaces).  ``guard``: whether the guarded move sees this reading (the
        node feeds it the readings it publishes as the wrench)."""
        c = self.config
        link = self._tool_link()
        q, qd, _, eff = zip(*self._joint_states())   # tuples of the joints' values
        pos, quat = link[4], link[5]
        xi = self.rng_sensor.standard_normal(12).tolist()
        sc, step = self._sigma_c, c.quantization
        pos_m = [pos[0] + xi[0] * sc, pos[1] + xi[1] * sc, pos[2] + xi[2] * sc]
        if step > 0.0:
            pos_m = [step * round(x / step) for x in pos_m]
        so = c.sigma_c_orientation
        rot = [xi[3] * so, xi[4] * so, xi[5] * so]
        quat_m = list(_normalize(_quat_multiply(_rotvec_quat(rot), quat)))
        controller = self._controller
        if controller.needs_jacobian(q):
            controller.set_jacobian(q, self._jacobian(q))
        dq = (controller.pinv @ np.array([pos_m[0] - pos[0], pos_m[1] - pos[1], pos_m[2] - pos[2],
                                          rot[0], rot[1], rot[2]])).tolist()
        q_m = [a + b for a, b in zip(q, dq)]
        wrench = self._wrench_list()
        sf, st = c.sigma_force, c.sigma_torque
        wrench_m = [wrench[0] + xi[6] * sf, wrench[1] + xi[7] * sf, wrench[2] + xi[8] * sf,
                    wrench[3] + xi[9] * st, wrench[4] + xi[10] * st, wrench[5] + xi[11] * st]
        if guard and c.guard_enabled and self._guard_trip is None:
            self._guard_reading(wrench_m[2])
        truth = (q, qd, eff, pos, quat, wrench)
        self._last_truth = (self.time, truth)
        return (q_m, qd, eff, pos_m, quat_m, wrench_m), truth
