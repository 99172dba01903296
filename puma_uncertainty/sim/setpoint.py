"""The Cartesian set-point generator of the simulation, where the control noise enters (ROS-free).

q^m (:attr:`ToolSetpoint.position`) moves by the commanded displacement of each control period
plus the noise; the path length s (:attr:`ToolSetpoint.path_length`) by the commanded displacement
alone.  The commanded velocity is reached with at most the acceleration limits (a vector rate limit: a straight-line
command stays a straight line, only its speed profile is ramped), so that the arm's dynamics can
follow q^m exactly.  Two forms of eq. 1's noise (``noise_model``):

* ``sde``: a Brownian path in the commanded path length s, sigma_m sqrt(ds) N(0, I) added to each
  period's displacement ds (the control experiment's lines: variance sigma_m^2 s along a line);
* ``aimed``: eq. 7's aimed motion, the peg-in-hole model's: each velocity command is executed
  along its direction plus an error drawn when it takes effect, sigma_m N(0, I) / sqrt(L) per
  metre of path for the command's path length L = |v| tau (tau: its time in force), so that it
  ends sigma_m^2 L per axis away from where it was commanded to, as a Brownian path would; the
  compliant damper acts on this noisy motion (:meth:`ToolSetpoint.motion`).

The classical uniform cone (``uncertainty.control_noise.UniformConeModel``) is applied like ``sde``.
The hot path: plain floats, normals drawn in blocks (:class:`NormalStream`).
"""
from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from puma_uncertainty.sim.quaternions import normalize, quat_multiply, rotvec_quat
from puma_uncertainty.uncertainty.control_noise import UniformConeModel

Vector = tuple[float, float, float]
ZERO: Vector = (0.0, 0.0, 0.0)


class NormalStream:
    """Standard normals of ``rng`` in the order drawn, taken from blocks of ``block``: numpy's
    per-call cost is most of a draw of three.  The same generator state gives the same numbers
    whatever the sizes taken (``Generator.standard_normal`` fills a block in draw order)."""

    def __init__(self, rng: np.random.Generator, block: int = 768) -> None:
        self.rng = rng
        self._block = int(block)
        self._buffer: list[float] = []
        self._next = 0

    def take(self, n: int) -> list[float]:
        i = self._next
        if i + n > len(self._buffer):
            self._buffer = self._buffer[i:] + self.rng.standard_normal(max(self._block, n)).tolist()
            i = 0
        self._next = i + n
        return self._buffer[i:i + n]


class ToolSetpoint:
    """The tool's set-point and the velocity command driving it."""

    def __init__(self) -> None:
        self.velocity: Vector = ZERO      # commanded [m/s]
        self.angular: Vector = ZERO       # commanded [rad/s]
        self.v_eff: Vector = ZERO         # the ramped command actually applied
        self.w_eff: Vector = ZERO
        self.aim: Vector = ZERO           # ``aimed``: the command's error per metre of path
        self.ramping = False
        self.until: int | None = None     # the step at which the velocity command expires
        self.moving = False
        self.position = [0.0, 0.0, 0.0]   # q^m [m]
        self.orientation = (0.0, 0.0, 0.0, 1.0)
        self.path_length = 0.0            # s [m], of the ramped command

    def start_at(self, position: np.ndarray, quaternion: np.ndarray) -> None:
        """q^m at the tool's pose (entering Cartesian control)."""
        self.position = position.tolist()
        self.orientation = tuple(quaternion)

    def command(self, v: Sequence[float], w: Sequence[float], until: int) -> bool:
        """A new velocity command, in force until step ``until``; True when it starts a motion."""
        was_moving = self.moving
        self.velocity, self.angular, self.until = tuple(v), tuple(w), until
        self.moving = any(x != 0.0 for x in self.velocity) or any(x != 0.0 for x in self.angular)
        self.ramping = True
        self.aim = ZERO
        return self.moving and not was_moving

    def aim_command(self, sigma_m: float, duration: float, normals: Sequence[float],
                    axes: Sequence[float] = (1.0, 1.0, 1.0)) -> None:
        """``aimed``: the error of the command just taken, from 3 standard ``normals``, for its
        ``duration`` [s] in force (module docstring); ``axes``: the noise's factor per axis."""
        vx, vy, vz = self.velocity
        length = math.sqrt(vx * vx + vy * vy + vz * vz) * duration
        if length > 0.0:
            k = sigma_m / math.sqrt(length)
            self.aim = (k * axes[0] * normals[0], k * axes[1] * normals[1], k * axes[2] * normals[2])

    def halt(self) -> None:
        """No velocity at all (a joint trajectory takes over)."""
        self.velocity = self.angular = self.v_eff = self.w_eff = self.aim = ZERO
        self.ramping = False
        self.moving = False

    def expire(self, step: int) -> None:
        """Ramp down to rest once the velocity command has timed out."""
        if self.until is not None and step >= self.until:
            self.velocity = self.angular = self.aim = ZERO
            self.until = None
            self.moving = False
            self.ramping = True

    def ramp(self, period: float, max_acceleration: float, max_angular_acceleration: float) -> None:
        """One period of the rate limit towards the commanded velocities."""
        self.v_eff, v_done = _toward(self.v_eff, self.velocity, max_acceleration * period)
        self.w_eff, w_done = _toward(self.w_eff, self.angular, max_angular_acceleration * period)
        self.ramping = not (v_done and w_done)

    def motion(self) -> Vector:
        """The velocity the tool is driven at this period before the damper [m/s]: the ramped
        command, plus its aim error when ``aimed``."""
        vx, vy, vz = self.v_eff
        ex, ey, ez = self.aim
        if ex == 0.0 and ey == 0.0 and ez == 0.0:
            return self.v_eff
        speed = math.sqrt(vx * vx + vy * vy + vz * vz)
        return (vx + speed * ex, vy + speed * ey, vz + speed * ez)

    def advance(self, v: Sequence[float], v_commanded: Sequence[float], period: float, stick: bool,
                sde_sigma: float | None, noise: UniformConeModel | None, normals: NormalStream | None,
                axes: Sequence[float] = (1.0, 1.0, 1.0)) -> None:
        """One period: q^m by ``v`` T plus the path noise (``sde_sigma``: eq. 1's Brownian path;
        ``noise``: the uniform cone; neither: ``v`` already holds it, or there is none) times
        ``axes`` per axis, the path length by ``|v_commanded| T`` (the same without the aim error), the
        orientation turned by the ramped angular velocity."""
        vx, vy, vz = v
        dx, dy, dz = vx * period, vy * period, vz * period
        cx, cy, cz = v_commanded
        cx, cy, cz = cx * period, cy * period, cz * period
        ds = math.sqrt(cx * cx + cy * cy + cz * cz)
        if ds > 0.0:
            if stick:
                # Stuck inside the friction cone the tool does not move along the commanded
                # path (eq. 1's W^m is indexed by that path): the damper's residual is the
                # pressing-force regulation, whose contact-force chatter must not drive a
                # random walk that creeps a stuck tool along (or into) the surfaces.
                mx, my, mz = dx, dy, dz
            elif sde_sigma is not None:
                k = sde_sigma * math.sqrt(ds)
                xi = normals.take(3)
                mx, my, mz = dx + k * axes[0] * xi[0], dy + k * axes[1] * xi[1], dz + k * axes[2] * xi[2]
            elif noise is not None:
                px, py, pz = noise.perturb(np.array([dx, dy, dz]), normals.rng).tolist()
                mx, my, mz = dx + axes[0] * (px - dx), dy + axes[1] * (py - dy), dz + axes[2] * (pz - dz)
            else:
                mx, my, mz = dx, dy, dz
            sp = self.position
            sp[0] += mx
            sp[1] += my
            sp[2] += mz
            self.path_length += ds
        wx, wy, wz = self.w_eff
        if wx != 0.0 or wy != 0.0 or wz != 0.0:
            self.orientation = normalize(quat_multiply(
                rotvec_quat((wx * period, wy * period, wz * period)), self.orientation))


def _toward(current: Vector, target: Vector, limit: float) -> tuple[Vector, bool]:
    """``current`` moved toward ``target`` by at most ``limit``; whether it got there."""
    dx, dy, dz = target[0] - current[0], target[1] - current[1], target[2] - current[2]
    norm = math.sqrt(dx * dx + dy * dy + dz * dz)
    if norm <= limit:
        return target, True
    k = limit / norm
    return (current[0] + dx * k, current[1] + dy * k, current[2] + dz * k), False
