"""The pybullet PUMA-560 (or any arm) with the paper's three uncertainties injected (ROS-free).

The arm is ``SimConfig.arm``, an :class:`~puma_uncertainty.robot.arm_spec.ArmSpec` (``robot.arms.resolve_arm``:
the PUMA-560 by default, an example-robot-data arm such as ``ur5`` or ``panda``, or any URDF):
its URDF, joint names (any number of revolute joints), base, tool and F/T-sensor frames, home
and tool mass; what follows says PUMA and ``tool0`` but holds for every arm alike.

How the noise enters (docs/ARCHITECTURE.md conventions, SI units, base frame = pybullet world):

* **Control** (eq. 1): the simulation keeps a Cartesian set-point of the tool position, q^m.
  Every control period T the commanded displacement dq^c = v^c T is perturbed by
  ``uncertainty.control_noise.ControlModel.perturb`` (``noise_model="sde"``: + sigma_m sqrt(|dq^c|)
  N(0, I)), or by the classical velocity cone ``UniformConeModel.matched(sigma_m, L_ref)`` (same
  lateral second moment at the path length L_ref), and added to q^m.  A dead-beat resolved-rate
  controller with damped least squares (``sim.resolved_rate``) drives the joints (pybullet velocity
  motors with the URDF's effort limits) so that the true ``tool0`` reaches q^m at the end of each
  period: the tracking error is orders of magnitude below sigma_m sqrt(s) (linearisation and
  solver errors, ~1e-7 m).  So the true tool position accumulates variance sigma_m^2 per metre of
  commanded path, per axis.  The orientation set-point is held (tool pointing down at home) or
  turned by the commanded angular velocity, without noise.
* **Sensor**: :meth:`measure` adds N(0, sigma_c^2 I) to the tool position, noise to its
  orientation, the joints and the wrench (``sim.measurement``).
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
Commands are queued by their start time (``sim.commands``); the set-point generator ramps the
commanded velocity (``sim.setpoint``): path lengths s are those of the ramped command
(:attr:`path_length`).

Guarded move (``guard_*``, ``sim.guard``): the first wrench reading (:meth:`measure` /
:meth:`measure_lists`) over the threshold trips it (``guard_on`` ``force``), or the compliant
damper sticking for ``guard_stick_time`` (``stick``: the guarded compliant move's termination);
:attr:`guard_trip` says when it tripped, :attr:`guard_bias` the bias taken.  Wrench convention:
``sim.bodies``.

The F/T sensor is sampled at the control-period boundaries (``sim.bodies``).
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np
import pybullet as p
from pybullet_utils.bullet_client import BulletClient

from puma_uncertainty.robot import puma560
from puma_uncertainty.sim import bodies
from puma_uncertainty.sim.bodies import ContactState, FixtureState
from puma_uncertainty.sim.commands import CommandQueue, to_step, trajectory_command, trajectory_plan, velocity_command
from puma_uncertainty.sim.config import SimConfig
from puma_uncertainty.sim.damper import damper_velocity
from puma_uncertainty.sim.guard import Guard
from puma_uncertainty.sim.measurement import Measurement, noisy_reading
from puma_uncertainty.sim.quaternions import quaternion_error
from puma_uncertainty.sim.resolved_rate import ResolvedRateController
from puma_uncertainty.sim.setpoint import NormalStream, ToolSetpoint
from puma_uncertainty.uncertainty.control_noise import UniformConeModel
from puma_uncertainty.uncertainty.environment import EnvironmentModel
from puma_uncertainty.uncertainty.sensor import SensorModel

__all__ = ["HOME", "ContactState", "FixtureState", "Measurement", "PumaSimulation", "SimConfig"]

HOME = puma560.HOME
"""Home configuration of the PUMA-560 [rad] (tool pointing down)."""
JOINT_NAMES = puma560.JOINT_NAMES
"""The PUMA-560's joints; another arm's are :attr:`ArmSpec.joint_names` (``PumaSimulation.joint_names``)."""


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
        self._pb = BulletClient(p.GUI if self.config.gui else p.DIRECT)
        self._cid = self._pb._client   # BulletClient's id of its server (-1: none)
        if self._cid < 0:
            raise RuntimeError("pybullet: cannot connect (GUI requested without a display?)")
        # The control step's and the measurement's pybullet calls, bound once: a BulletClient
        # attribute lookup per call costs more than the call's own argument handling.
        self._get_joint_states = self._pb.getJointStates
        self._get_link_state = self._pb.getLinkState
        self._set_joint_motors = self._pb.setJointMotorControlArray
        self._calculate_jacobian = self._pb.calculateJacobian
        self._get_contact_points = self._pb.getContactPoints
        try:
            self._step = 0
            self._rngs: list[np.random.Generator] = []
            self._snapshot: tuple[tuple, int] | None = None
            self._seed_streams(self.config.seed)
            self.reset(keep_time=True)
        except BaseException:
            self.close()  # a failed start leaves no physics server behind
            raise

    # ------------------------------------------------------------------ set-up

    def _seed_streams(self, seed: int | None) -> None:
        children = np.random.SeedSequence(seed).spawn(3)
        self._rngs = [np.random.default_rng(s) for s in children]
        self._control_normals = NormalStream(self._rngs[0])
        self._sensor_normals = NormalStream(self._rngs[1])

    @property
    def rng_control(self) -> np.random.Generator:
        return self._rngs[0]

    @property
    def rng_environment(self) -> np.random.Generator:
        return self._rngs[2]

    def _build_models(self) -> None:
        c = self.config
        self._sensor = SensorModel(c.sigma_c, c.quantization)
        self._sigma_c = float(self._sensor.sigma_c)   # measure_lists: the sensor's noise in plain floats
        self._noise_on = c.sigma_m > 0.0
        # eq. 1's Brownian path is applied inline in the control step (hot path); ``aimed`` draws
        # each command's error when it takes effect (sim.setpoint)
        self._sde_sigma = float(c.sigma_m) if (self._noise_on and c.noise_model == "sde") else None
        self._aim_sigma = float(c.sigma_m) if (self._noise_on and c.noise_model == "aimed") else None
        self._cone = (UniformConeModel.matched(c.sigma_m, c.cone_reference_length, dim=3)
                      if self._noise_on and c.noise_model == "uniform_cone" else None)
        self._sp_axes = tuple(float(a) for a in c.noise_axes)

    def environment_model(self) -> EnvironmentModel:
        """The environment uncertainty of this reset's world (:meth:`SimConfig.environment_model`)."""
        return self.config.environment_model()

    def reset(self, seed: int | None = None, keep_time: bool = False) -> None:
        """Back to ``home`` with the fixtures re-drawn from their uncertainty; the queue cleared.

        ``seed``: restart the random streams from it (``None``: continue them, so that fixtures are
        drawn anew).  ``keep_time``: continue the simulation clock (the node keeps /clock
        monotonic), else restart it at 0.  The pybullet world is rebuilt from scratch.
        """
        self.config = self.config.resolved()
        c = self.config
        c.validate()
        self._joint_cache: tuple[int, Any] | None = None   # the joints' states and then the sensor joint's
        self._link_cache: tuple[int, Any] | None = None
        self._ft_sample: tuple[int, Any] | None = None
        self._guard = Guard()
        if seed is not None:
            c.seed = seed
            self._seed_streams(seed)
        if not keep_time:
            self._step = 0
        self._build_models()
        self._dt = 1.0 / c.physics_rate
        self._decimation = int(round(c.physics_rate / c.control_rate))
        self._period = self._dt * self._decimation
        self._build_world()
        self._reset_commands()

    def _world_key(self) -> tuple:
        """What the pybullet bodies are made of: a reset with the same key restores the snapshot
        taken after they were built instead of building them again."""
        c = self.config
        return (c.spec, tuple(c.fixtures), self._dt, c.gui)

    def _build_world(self) -> None:
        """The pybullet world as a fresh build makes it: the arm at home, holding still, and the
        fixtures drawn.  The bodies are built once per :meth:`_world_key`; a later reset restores
        the state saved right after (every body's pose and velocity, no contact: the same numbers
        as a new build, with no trace of what ran since) and moves the fixtures to their new draw."""
        c, pb = self.config, self._pb
        states = bodies.draw_fixtures(c.fixtures, self.environment_model(), self.rng_environment)
        key = self._world_key()
        if self._snapshot is not None and self._snapshot[0] == key:
            pb.restoreState(self._snapshot[1])
            bodies.move_fixtures(pb, self._fixture_bodies, states)
        else:
            self._build_bodies(states)
            if self._snapshot is not None:
                pb.removeState(self._snapshot[1])
            self._snapshot = (key, pb.saveState())
        self._fixture_states = states
        for j, q in zip(self._joints, np.asarray(c.home, dtype=float)):
            pb.resetJointState(self._robot, j, float(q), 0.0)
        self._set_joint_motors(self._robot, self._joints, p.VELOCITY_CONTROL, targetVelocities=[0.0] * self.n_joints,
                               forces=self._forces)
        self._apply_contact_dynamics()

    def _build_bodies(self, states: list[FixtureState]) -> None:
        """A new pybullet world: the arm and the fixtures of ``states``."""
        c, pb = self.config, self._pb
        pb.resetSimulation()
        pb.setPhysicsEngineParameter(fixedTimeStep=self._dt, numSubSteps=0, deterministicOverlappingPairs=1)
        pb.setGravity(0.0, 0.0, float(puma560.GRAVITY[2]))
        if c.gui:
            pb.configureDebugVisualizer(p.COV_ENABLE_GUI, 0)
        spec = self.spec = c.spec
        arm = self._arm = bodies.load_arm(pb, spec)
        self._robot, self._joints, self._tool = arm.robot, arm.joints, arm.tool
        self._read_joints = list(arm.joints) + [arm.ft_joint]
        self._link_index = arm.link_index
        self.joint_names: tuple[str, ...] = tuple(spec.joint_names)
        self.n_joints = len(self.joint_names)
        self.joint_lower, self.joint_upper = arm.lower, arm.upper
        self.effort_limit, self.velocity_limit = arm.effort_limit, arm.velocity_limit
        self._forces = self.effort_limit.tolist()
        # From the URDF's tree: pybullet's link indices need not put the tool after the sensor.
        self.tool_mass_beyond_sensor = float(spec.tool_mass)
        self._controller = ResolvedRateController(self.joint_lower, self.joint_upper, self.velocity_limit,
                                                  damping=c.dls_damping, threshold=c.dls_threshold)
        self._fixture_bodies = bodies.build_fixtures(pb, states, c.gui)

    def _reset_commands(self) -> None:
        """No command queued, the arm holding its home in joint mode, the set-points cleared."""
        self._queue = CommandQueue()
        self._mode = "joints"          # "joints" (hold/trajectory) | "cartesian"
        self._q_hold = np.asarray(self.config.home, dtype=float).copy()
        self._trajectory: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._sp = ToolSetpoint()
        self._last_control_step = -1
        self.damper_state = "free"
        self._controller.invalidate()

    def _apply_contact_dynamics(self) -> None:
        c = self.config
        bodies.apply_contact_dynamics(self._pb, self._robot, self._fixture_bodies, c.friction_coefficient,
                                      c.contact_stiffness, c.contact_damping)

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
            self._guard.arm()   # a changed guard is armed again
        self._build_models()
        if {"friction_coefficient", "contact_stiffness", "contact_damping"} & changes.keys():
            self._apply_contact_dynamics()

    def close(self) -> None:
        if self._cid >= 0:
            try:
                self._pb.disconnect()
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
        return to_step(t, self._step, self._dt)

    # ------------------------------------------------------------------ commands

    def set_tool_velocity(self, linear: Sequence[float], angular: Sequence[float] = (0.0, 0.0, 0.0),
                          start_time: float | None = None, timeout: float | None = None) -> bool:
        """Command the tool velocity [m/s] and angular velocity [rad/s] (base frame) from ``start_time``.

        ``start_time`` [s, sim] ``None`` or <= 0: now; in the future: queued.  ``timeout`` [s]
        after the start time the arm holds still (default ``cmd_vel_timeout``).  Non-finite
        values raise ValueError; speeds above ``max_tool_speed`` / ``max_tool_angular_speed`` are
        scaled down to the limit: the return value says whether that happened.
        """
        c = self.config
        start, payload, clamped = velocity_command(
            linear, angular, start_time, c.cmd_vel_timeout if timeout is None else float(timeout),
            c.max_tool_speed, c.max_tool_angular_speed, self._step, self._dt)
        self._queue.push(start, "velocity", payload)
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
        payload, too_fast = trajectory_command(self.joint_names, self.joint_lower, self.joint_upper,
                                               self.velocity_limit, positions, times, names)
        self._queue.push(self._to_step(start_time), "trajectory", payload)
        return too_fast

    @property
    def guard_trip(self) -> tuple[float, float] | None:
        """(time [s], F_z [N]) of the reading that tripped the guard since it was armed (by
        :meth:`reset` or a change of a ``guard_*`` field), None if it has not tripped."""
        return self._guard.trip

    @property
    def guard_bias(self) -> float | None:
        """The bias [N] the guard took since it was armed (``guard_bias_samples`` readings), 0
        without bias samples, None while it is being taken."""
        return self._guard.bias(self.config.guard_bias_samples)

    @property
    def guard_threshold(self) -> float | None:
        """The F_z [N] above which a reading trips the guard now (None while the bias is taken)."""
        return self._guard.threshold(self.config.guard_bias_samples, self.config.guard_force)

    def _trip_guard(self, force_z: float) -> None:
        """The guard's reaction: the queued commands from ``guard_delay`` on are dropped (those
        before it still run) and ``guard_velocity`` takes effect then, held like a cmd_vel."""
        self._guard.trip = (self.time, force_z)
        react = self.time + self.config.guard_delay
        self._queue.drop_from(self._to_step(react))
        self.set_tool_velocity(self.config.guard_velocity, start_time=react if react > 0.0 else None)

    def clear_commands(self) -> None:
        """Drop the queued commands and hold still now."""
        self._queue.clear()
        self.stop()

    @property
    def pending_commands(self) -> int:
        return len(self._queue)

    def _activate(self) -> None:
        queue, sp = self._queue, self._sp
        aimed = False
        while queue.due(self._step):
            cmd = queue.pop()
            if cmd.kind == "velocity":
                if self._mode != "cartesian":
                    self._enter_cartesian()
                if sp.command(*cmd.payload) and self._cone is not None:
                    self._cone.begin_move(self.rng_control)
                aimed = sp.moving and self._aim_sigma is not None
            else:
                aimed = False
                times, full = trajectory_plan(self.joint_positions(), cmd.payload, self._step, self._dt)
                self._trajectory = (times, full, np.zeros(0))
                self._mode = "joints"
                self._q_hold = full[-1].copy()
                self._sp.halt()
        if aimed:   # the command in force's error, for its time until it expires or the next takes over
            nxt = queue.next_step()
            end = sp.until if nxt is None else min(sp.until, nxt)
            sp.aim_command(self._aim_sigma, (end - self._step) * self._dt, self._control_normals.take(3),
                           self._sp_axes)

    def _enter_cartesian(self) -> None:
        self._sp.start_at(*self.tool_pose())
        self._mode = "cartesian"
        self._trajectory = None

    # ------------------------------------------------------------------ stepping

    def step(self, n: int = 1) -> None:
        """Advance ``n`` physics steps (control every ``physics_rate / control_rate`` of them)."""
        if n < 0:
            raise ValueError(f"n={n!r}: must be >= 0")
        # Looked up here, not bound to the client: bench_campaign times the physics by patching it.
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
        states = self._read_states()
        self._ft_sample = (self._step, states[-1][2])   # the wrist sensor's sample of this tick
        if self._queue.due(self._step):
            self._activate()
        period = self._period
        q = [s[0] for s in states[:-1]]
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
            c, sp = self.config, self._sp
            if sp.until is not None and self._step >= sp.until:
                sp.expire(self._step)
            link = self._tool_link()
            pos, quat = link[4], link[5]
            if sp.ramping:
                sp.ramp(period, c.max_tool_acceleration, c.max_tool_angular_acceleration)
            aimed = self._aim_sigma is not None
            v = v_free = sp.v_eff
            if aimed:
                v = sp.motion()   # the damper acts on the commanded motion with its error
            state = "free"
            if c.compliant:
                patches = self.contact().patches
                if patches:
                    v, state = damper_velocity(v, patches, c.friction_coefficient, c.admittance)
                    v_free = damper_velocity(v_free, patches, c.friction_coefficient, c.admittance)[0] \
                        if aimed else v
            self.damper_state = state
            if c.guard_enabled and self._guard.trip is None and c.guard_on == "stick" and self._guard.damper(
                    state == "stick", max(1, int(math.ceil(c.guard_stick_time / period - 1e-9)))):
                self._trip_guard(math.nan)
            if sp.ramping or sp.moving or c.compliant:
                sp.advance(v, v_free, period, state == "stick", self._sde_sigma, self._cone, self._control_normals,
                           self._sp_axes)
            if controller.needs_jacobian(q):
                controller.set_jacobian(q, self._jacobian(q))
            qm = sp.position
            rot = quaternion_error(sp.orientation, quat)
            qdot = controller.track(q, [qm[0] - pos[0], qm[1] - pos[1], qm[2] - pos[2], rot[0], rot[1], rot[2]],
                                    period)
        self._set_joint_motors(self._robot, self._joints, p.VELOCITY_CONTROL, targetVelocities=qdot,
                               forces=self._forces)

    def _jacobian(self, q: Sequence[float]) -> np.ndarray:
        return bodies.tool_jacobian(self._calculate_jacobian, self._arm, q)

    # ------------------------------------------------------------------ truth

    # pybullet's answers for the state after the last physics step, kept until the next one (or a
    # reset): the control step and the measurement read the same state, once.
    def _read_states(self) -> Any:
        """pybullet's joint states of the chain's joints, then the sensor joint's (one call)."""
        cache = self._joint_cache
        if cache is not None and cache[0] == self._step:
            return cache[1]
        states = self._get_joint_states(self._robot, self._read_joints)
        self._joint_cache = (self._step, states)
        return states

    def _joint_states(self) -> Any:
        return self._read_states()[:-1]

    def _tool_link(self) -> Any:
        cache = self._link_cache
        if cache is not None and cache[0] == self._step:
            return cache[1]
        link = self._get_link_state(self._robot, self._tool, computeForwardKinematics=1)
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
            sample = self._ft_sample = (self._step, self._read_states()[-1][2])
        return sample[1]

    def _wrench_list(self) -> list[float]:
        return bodies.sensor_wrench(self._arm, self._sensor_sample())

    def contact(self) -> ContactState:
        """Contacts of the arm with the fixtures (normals clustered within 20 degrees)."""
        return bodies.contact_state(self._get_contact_points(bodyA=self._robot), self._fixture_bodies)

    def fixture_overlaps(self, margin: float = 0.0) -> list[tuple[str, str]]:
        """(fixture, link) pairs closer than ``margin`` [m] now (penetrating for 0): a world built
        into the arm at home is a configuration error (puma_sim refuses to start with one)."""
        return bodies.fixture_overlaps(self._pb, self._robot, self._fixture_bodies, self._link_index, margin)

    @property
    def setpoint(self) -> np.ndarray:
        """The effective set-point q^m of the tool position [m] (meaningful in Cartesian mode)."""
        return np.array(self._sp.position)

    @property
    def path_length(self) -> float:
        """Commanded path length s [m] accumulated since the last reset."""
        return self._sp.path_length

    @property
    def mode(self) -> str:
        """``joints`` (holding or moving along a joint trajectory) or ``cartesian``."""
        return self._mode

    @property
    def moving(self) -> bool:
        return self._sp.moving or self._sp.ramping or self._trajectory is not None

    @property
    def applied_velocity(self) -> np.ndarray:
        """The commanded tool velocity after the acceleration limit [m/s] (before the damper)."""
        return np.array(self._sp.v_eff)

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
        """One noisy reading of the current state (draws 12 normals from the sensor stream)."""
        meas, _ = self.measure_lists()
        return Measurement(self.time, *(np.array(x) for x in meas))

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
        xi = self._sensor_normals.take(12)
        controller = self._controller
        if controller.needs_jacobian(q):
            controller.set_jacobian(q, self._jacobian(q))
        truth = (q, qd, eff, link[4], link[5], self._wrench_list())
        measured = noisy_reading(truth, xi, self._sigma_c, c, controller.apply)
        force_z = measured[5][2]
        if guard and c.guard_enabled and self._guard.trip is None and c.guard_on == "force" \
                and self._guard.reading(force_z, c.guard_bias_samples, c.guard_force):
            self._trip_guard(force_z)
        return measured, truth
