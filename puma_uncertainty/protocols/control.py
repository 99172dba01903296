"""The control-uncertainty experiment of the paper (Figs. 2-5), ROS-free.

Protocol (the paper's section "Experimental Analysis of Control Uncertainty"): straight lines in
``n_directions`` directions ``pi/8`` apart in the horizontal plane, each about 5 in long (0.132 m
by default, a little over 0.127 m so that the 5-in circle is crossed), from a common start at each
of three places of the workspace (near its inner boundary, in the middle, near its outer
boundary), ``n_runs`` times each: 16 x 3 x 15 = 720 lines by default.  Every count, the length and
the speed are parameters.

Any arm: ``arm`` (an :class:`~puma_uncertainty.robot.arm_spec.ArmSpec`, None = the PUMA-560)
chooses the joints; :meth:`ControlUncertaintyProtocol.for_arm` takes the arm's own three start
positions (:attr:`ArmSpec.start_positions`: on the plane of its home tool tip, inside its tool-down
workspace) and its tool-down orientation.  The start configurations and :func:`check_reachable`
go through one kinematics interface (:func:`~puma_uncertainty.robot.arm_kinematics.kinematics_for`:
the DH model for the PUMA-560, pybullet for any other arm; IK continued from the arm's home, so
every line of a place starts on home's branch), and :func:`check_reachable` uses
:func:`~puma_uncertainty.robot.arm_kinematics.check_lines` (smallest singular value of the tool
Jacobian, valid for 7 joints too).

The PUMA's places are tool0 positions reached with the tool pointing straight down (tool z = -base z),
at 0.5 m above the mounting surface (puma_sim's home has tool0 at about (0.596, -0.150, 0.468) m), on
the line y = -0.15005 m (the shoulder offset): 0.50, 0.60 and 0.70 m out.  Over the whole star of
lines around each of them the arm stays inside its joint limits and away from singularities, so a
resolved-rate controller tracks the commanded lines (smallest singular values 0.205, 0.176, 0.090
against the check's 0.02).

Timeline of one line (sim time, s): move to the start pose (``move_time``), wait ``settle``,
hold still for ``hold`` (the stationary measurements averaged into the start point), move at
``speed`` for ``length / speed``, stop.

:func:`simulate` runs the protocol at the core level, without ROS or pybullet: the true tool point
follows eq. 1 (:class:`~puma_uncertainty.uncertainty.control_noise.ControlModel`) or the classical cone
(:class:`~puma_uncertainty.uncertainty.control_noise.UniformConeModel`, matched to the same variance at
5 in), measured by :class:`~puma_uncertainty.uncertainty.sensor.SensorModel` at ``rate`` Hz.  It
gives the same streams puma_sim publishes (commands, measured poses), and the padded per-line
arrays the vectorised crossing code takes directly.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from puma_uncertainty.estimation.crossings import INCH, CrossingResult, crossings_from_paths
from puma_uncertainty.robot import puma560
from puma_uncertainty.robot.arm_kinematics import check_lines, kinematics_for
from puma_uncertainty.robot.arm_spec import START_LABELS, ArmSpec
from puma_uncertainty.robot.arms import resolve_arm
from puma_uncertainty.uncertainty.control_noise import ControlModel, UniformConeModel
from puma_uncertainty.uncertainty.sensor import SensorModel

TOOL_DOWN = np.array(puma560.TOOL_DOWN)
"""tool0 orientation with the tool pointing straight down (base frame): Ry(pi), as puma_sim's home."""

DEFAULT_PLACES: tuple[tuple[str, tuple[float, float, float]], ...] = (
    ("inner", (0.50, -0.15005, 0.50)),
    ("middle", (0.60, -0.15005, 0.50)),
    ("outer", (0.70, -0.15005, 0.50)),
)
"""Start positions of tool0 [m]: near the inner boundary, the middle, near the outer boundary."""


def arm_places(arm: ArmSpec | str) -> tuple[tuple[str, tuple[float, float, float]], ...]:
    """The start places of ``arm`` (a spec or a name for ``resolve_arm``): :data:`DEFAULT_PLACES` for the
    PUMA-560, else the arm's :attr:`ArmSpec.start_positions`, labelled inner, middle, outer."""
    spec = _spec(arm)
    if spec is None:
        return DEFAULT_PLACES
    return tuple((label, tuple(float(v) for v in spec.start_position(label))) for label in START_LABELS)  # type: ignore[misc]


def _spec(arm: ArmSpec | str | None) -> ArmSpec | None:
    """The spec of ``arm``; None for the PUMA-560 (the protocol's own DH model)."""
    if arm is None:
        return None
    if isinstance(arm, str):
        arm = resolve_arm(arm)
    if arm.catalogued and arm.name == "puma560" and arm.home == puma560.HOME:
        return None
    return arm


NOISE_MODELS = ("sde", "uniform_cone")


@dataclass(frozen=True)
class Line:
    """One commanded straight line."""

    index: int
    place: str
    place_index: int
    repetition: int
    direction_index: int
    angle: float
    """direction in the horizontal plane [rad] from base x"""
    start: np.ndarray
    """tool0 start position [m]"""
    q_start: np.ndarray
    """joint angles of the start pose (tool pointing down) [rad]"""
    length: float
    speed: float

    @property
    def direction(self) -> np.ndarray:
        return np.array([math.cos(self.angle), math.sin(self.angle), 0.0])

    @property
    def velocity(self) -> np.ndarray:
        return self.speed * self.direction

    @property
    def duration(self) -> float:
        return self.length / self.speed


@dataclass(frozen=True)
class ControlUncertaintyProtocol:
    """The experiment's parameters (SI units); :meth:`lines` lists what to command."""

    n_directions: int = 16
    n_runs: int = 15
    places: tuple[tuple[str, tuple[float, float, float]], ...] = DEFAULT_PLACES
    length: float = 0.132
    """line length [m]: 5.2 in, so the 5-in circle is crossed"""
    speed: float = 0.2
    """tool speed along the line [m/s] (unbiased when puma_sim reaches it within one control period)"""
    move_time: float = 0.6
    """time given to the joint trajectory back to the start pose [s] (the first after a reset, from
    home, gets the client's ``first_move_time``); at the outer place, near the workspace boundary,
    the velocity-limited joints need more than 0.5 s to come back from some directions"""
    settle: float = 0.1
    """wait after the move before the stationary measurements [s] (after 0.6 + 0.1 s every place's
    start is held to within 1 micrometre through the stationary window, checked noise-free)"""
    hold: float = 0.5
    """stationary time before each line [s] (the estimator averages the last ``stationary_window``)"""
    circle_spacing: float = INCH
    arm: ArmSpec | None = None
    """the arm (None: the PUMA-560, with the DH kinematics of ``robot.kinematics``)"""

    @classmethod
    def for_arm(cls, arm: ArmSpec | str, **kwargs) -> ControlUncertaintyProtocol:
        """The protocol on ``arm`` (a spec, or a name or URDF path for ``resolve_arm``) at its own start
        places (:func:`arm_places`; ``places=`` overrides them)."""
        spec = _spec(arm)
        kwargs.setdefault("places", arm_places(arm) if spec is not None else DEFAULT_PLACES)
        return cls(arm=spec, **kwargs)

    @property
    def joint_names(self) -> tuple[str, ...]:
        """The arm's joints, the order of :attr:`Line.q_start`."""
        if self.arm is None:
            return puma560.JOINT_NAMES
        return self.arm.joint_names

    @property
    def tool_down(self) -> np.ndarray:
        """The tool0 orientation held at the start poses (tool pointing straight down)."""
        return TOOL_DOWN if self.arm is None else self.arm.tool_down_rotation

    def __post_init__(self) -> None:
        if self.n_directions < 1 or self.n_runs < 1 or not self.places:
            raise ValueError(f"n_directions={self.n_directions}, n_runs={self.n_runs}, "
                             f"{len(self.places)} places: each must be at least 1")
        for name in ("length", "speed", "move_time", "hold", "circle_spacing"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name}={value!r}: must be finite and positive")
        if not (math.isfinite(self.settle) and self.settle >= 0):
            raise ValueError(f"settle={self.settle!r}: must be finite and >= 0")
        for name, p in self.places:
            if len(p) != 3 or not all(math.isfinite(float(x)) for x in p):
                raise ValueError(f"place {name!r}: position {p!r} must be 3 finite numbers [m]")

    @property
    def n_lines(self) -> int:
        return self.n_directions * self.n_runs * len(self.places)

    @property
    def angles(self) -> np.ndarray:
        """Directions pi/8 apart for 16 (in general 2 pi / n_directions)."""
        return 2.0 * math.pi * np.arange(self.n_directions) / self.n_directions

    def start_configurations(self) -> list[np.ndarray]:
        """IK of each place with the tool pointing down (ValueError if one is unreachable)."""
        out = []
        with kinematics_for(self.arm) as kin:
            for name, p in self.places:
                result = kin.start_configuration(np.asarray(p, dtype=float), self.tool_down)
                if not (result.success and kin.within_limits(result.q)):
                    raise ValueError(f"place {name!r} at {p} m is not reachable with the tool pointing down "
                                     f"(IK position error {result.position_error:.3g} m)")
                out.append(result.q)
        return out

    def lines(self, with_ik: bool = True) -> list[Line]:
        """Places in turn; at each, ``n_runs`` repetitions of the ``n_directions`` lines."""
        n = len(self.joint_names)
        qs = self.start_configurations() if with_ik else [np.full(n, np.nan)] * len(self.places)
        out: list[Line] = []
        for p, ((name, start), q) in enumerate(zip(self.places, qs)):
            for rep in range(self.n_runs):
                for d, angle in enumerate(self.angles):
                    out.append(Line(index=len(out), place=name, place_index=p, repetition=rep, direction_index=d,
                                    angle=float(angle), start=np.asarray(start, dtype=float), q_start=q,
                                    length=self.length, speed=self.speed))
        return out


def check_reachable(protocol: ControlUncertaintyProtocol) -> list[str]:
    """Problems (empty when none) with reaching every line with the tool pointing down: each star
    of lines checked by :func:`~puma_uncertainty.robot.arm_kinematics.check_lines` (reachable
    points, no posture jump, smallest singular value of the tool Jacobian above its threshold)."""
    problems = []
    with kinematics_for(protocol.arm) as kin:
        for name, start in protocol.places:
            result = check_lines(kin, start, protocol.tool_down, length=protocol.length,
                                 directions=protocol.n_directions)
            problems += [f"{name}: {why}" for why in result.failures]
    return problems


# ----------------------------------------------------------------------------- core-level simulation

@dataclass(frozen=True)
class SimulatedExperiment:
    """Streams and per-line arrays of a core-level run of the protocol."""

    lines: list[Line]
    command_times: np.ndarray
    command_velocities: np.ndarray
    pose_times: np.ndarray
    pose_positions: np.ndarray
    """measured positions, in time order (the tool_pose stream)"""
    true_positions: np.ndarray
    """ground truth at pose_times"""
    t_start: np.ndarray
    """start time of each line (R,)"""
    moving_positions: np.ndarray = field(repr=False)
    """measured positions while each line moves (R, K, 3)"""
    moving_path_length: np.ndarray = field(repr=False)
    """commanded path length at those measurements (R, K)"""
    stationary_positions: np.ndarray = field(repr=False)
    """measured positions of each line's stationary window (R, N, 3)"""

    def crossings(self, spacing: float = INCH, max_radius: float | None = None) -> CrossingResult:
        """Circle crossings straight from the per-line arrays (fast path, same code as the estimator's)."""
        return crossings_from_paths(origins=self.stationary_positions.mean(axis=1),
                                    directions=np.array([ln.direction for ln in self.lines]),
                                    lengths=np.array([ln.length for ln in self.lines]),
                                    positions=self.moving_positions, path_length=self.moving_path_length,
                                    n_stationary=np.full(len(self.lines), self.stationary_positions.shape[1]),
                                    spacing=spacing, max_radius=max_radius, t_start=self.t_start)


def effective_sigma_c(sigma_c: float, quantization: float = 0.0) -> float:
    """The sensor standard deviation the estimator sees: sqrt(sigma_c^2 + q^2 / 12) (Sheppard)."""
    return math.sqrt(sigma_c ** 2 + quantization ** 2 / 12.0)


def simulate(protocol: ControlUncertaintyProtocol, sigma_c: float, sigma_m: float, rng: np.random.Generator,
             quantization: float = 0.0, noise_model: str = "sde", rate: float = 50.0,
             stationary_window: float = 0.5, cone_reference_length: float = 5 * INCH,
             lines: list[Line] | None = None) -> SimulatedExperiment:
    """Run the protocol at the core level (module docstring); vectorised over lines.

    ``rate``: measurement rate [Hz]; the control noise is integrated at the same steps (exact in
    distribution for eq. 1).  ``stationary_window``: the span of the per-line stationary arrays (the
    estimator's window; the streams hold the whole ``hold``).
    """
    if noise_model not in NOISE_MODELS:
        raise ValueError(f"noise_model={noise_model!r}: expected one of {', '.join(NOISE_MODELS)}")
    if not (math.isfinite(rate) and rate > 0):
        raise ValueError(f"rate={rate!r}: must be finite and positive [Hz]")
    lines = protocol.lines(with_ik=False) if lines is None else lines
    n_lines = len(lines)
    dt = 1.0 / rate
    sensor = SensorModel(sigma_c, quantization)
    model = (ControlModel(sigma_m) if noise_model == "sde"
             else UniformConeModel.matched(sigma_m, cone_reference_length, dim=3))
    n_hold = int(math.floor(protocol.hold * rate + 1e-9))
    n_move = int(math.ceil(protocol.length / protocol.speed * rate - 1e-9))
    period = protocol.move_time + protocol.settle + protocol.hold + n_move * dt
    t_start = protocol.move_time + protocol.settle + protocol.hold + period * np.arange(n_lines)
    starts = np.array([ln.start for ln in lines])
    velocity = np.array([ln.velocity for ln in lines])
    duration = np.array([ln.duration for ln in lines])
    # Truth: still at the start for the hold, then the perturbed commanded increments.
    k = np.arange(1, n_move + 1)
    elapsed = np.minimum(k[None, :] * dt, duration[:, None])
    step_time = np.diff(np.concatenate([np.zeros((n_lines, 1)), elapsed], axis=1), axis=1)
    truth = np.empty((n_lines, n_move, 3))
    position = starts.copy()
    if isinstance(model, UniformConeModel):
        model.begin_move(rng)
    for i in range(n_move):
        position = position + model.perturb(velocity * step_time[:, i, None], rng)
        truth[:, i] = position
    path_length = elapsed * np.linalg.norm(velocity, axis=1)[:, None]
    still_truth = np.repeat(starts[:, None, :], n_hold + 1, axis=1)
    still_meas = sensor.sample(still_truth, rng)
    move_meas = sensor.sample(truth, rng)
    # Streams in time order: per line the hold samples (t0 - hold .. t0) then the moving ones.
    t_still = t_start[:, None] - dt * np.arange(n_hold, -1, -1)[None, :]
    t_move = t_start[:, None] + dt * k[None, :]
    pose_times = np.concatenate([t_still, t_move], axis=1).reshape(-1)
    pose_positions = np.concatenate([still_meas, move_meas], axis=1).reshape(-1, 3)
    true_positions = np.concatenate([still_truth, truth], axis=1).reshape(-1, 3)
    command_times = np.column_stack([t_start, t_start + duration]).reshape(-1)
    command_velocities = np.stack([velocity, np.zeros_like(velocity)], axis=1).reshape(-1, 3)
    in_window = t_still >= t_start[:, None] - stationary_window - 1e-9
    n_window = int(in_window[0].sum())
    return SimulatedExperiment(lines=lines, command_times=command_times, command_velocities=command_velocities,
                               pose_times=pose_times, pose_positions=pose_positions, true_positions=true_positions,
                               t_start=t_start, moving_positions=move_meas, moving_path_length=path_length,
                               stationary_positions=still_meas[:, -n_window:])
