"""The Cartesian set-point generator of the simulation, where eq. 1's control noise enters (ROS-free).

q^m (:attr:`ToolSetpoint.position`) moves by the commanded displacement of each control period
plus the noise; q^c (:attr:`ToolSetpoint.commanded`) by the displacement alone.  The commanded
velocity is reached with at most the acceleration limits (a vector rate limit: a straight-line
command stays a straight line, only its speed profile is ramped), so that the arm's dynamics can
follow q^m exactly.  The hot path: plain floats.
"""
from __future__ import annotations

import math

import numpy as np

from puma_uncertainty.sim.control import normalize, quat_multiply, rotvec_quat
from puma_uncertainty.uncertainty.control import ControlModel, UniformConeModel


class ToolSetpoint:
    """The tool's set-point and the velocity command driving it."""

    def __init__(self) -> None:
        self.velocity = np.zeros(3)       # commanded [m/s]
        self.angular = np.zeros(3)        # commanded [rad/s]
        self.v_eff = np.zeros(3)          # the ramped command actually applied
        self.w_eff = np.zeros(3)
        self.ramping = False
        self.until: int | None = None     # the step at which the velocity command expires
        self.moving = False
        self.position = [0.0, 0.0, 0.0]   # q^m [m]
        self.commanded = [0.0, 0.0, 0.0]  # q^c [m]
        self.orientation = (0.0, 0.0, 0.0, 1.0)
        self.path_length = 0.0            # s [m], of the ramped command

    def start_at(self, position: np.ndarray, quaternion: np.ndarray) -> None:
        """q^m and q^c at the tool's pose (entering Cartesian control)."""
        self.position = position.tolist()
        self.commanded = position.tolist()
        self.orientation = tuple(quaternion)

    def command(self, v: np.ndarray, w: np.ndarray, until: int) -> bool:
        """A new velocity command, in force until step ``until``; True when it starts a motion."""
        was_moving = self.moving
        self.velocity, self.angular, self.until = v, w, until
        self.moving = bool(np.any(v != 0.0) or np.any(w != 0.0))
        self.ramping = True
        return self.moving and not was_moving

    def halt(self) -> None:
        """No velocity at all (a joint trajectory takes over)."""
        self.velocity = np.zeros(3)
        self.angular = np.zeros(3)
        self.v_eff = np.zeros(3)
        self.w_eff = np.zeros(3)
        self.ramping = False
        self.moving = False

    def expire(self, step: int) -> None:
        """Ramp down to rest once the velocity command has timed out."""
        if self.until is not None and step >= self.until:
            self.velocity = np.zeros(3)
            self.angular = np.zeros(3)
            self.until = None
            self.moving = False
            self.ramping = True

    def ramp(self, period: float, max_acceleration: float, max_angular_acceleration: float) -> None:
        """One period of the rate limit towards the commanded velocities."""
        self.v_eff, v_done = _toward(self.v_eff, self.velocity, max_acceleration * period)
        self.w_eff, w_done = _toward(self.w_eff, self.angular, max_angular_acceleration * period)
        self.ramping = not (v_done and w_done)

    def advance(self, v: np.ndarray, period: float, stick: bool, sde_sigma: float | None,
                noise: ControlModel | UniformConeModel | None, rng: np.random.Generator) -> None:
        """One period at tool velocity ``v`` [m/s]: q^c by v T, q^m by v T plus the control noise
        (``sde_sigma``: eq. 1 inline; else ``noise.perturb``; None: none), the orientation
        turned by the ramped angular velocity."""
        vx, vy, vz = v.tolist()
        dx, dy, dz = vx * period, vy * period, vz * period
        ds = math.sqrt(dx * dx + dy * dy + dz * dz)
        if ds > 0.0:
            if stick:
                # Stuck inside the friction cone the tool does not move along the commanded
                # path (eq. 1's W^m is indexed by that path): the damper's residual is the
                # pressing-force regulation, whose contact-force chatter must not drive a
                # random walk that creeps a stuck tool along (or into) the surfaces.
                mx, my, mz = dx, dy, dz
            elif sde_sigma is not None:
                # ControlModel.perturb inlined in plain floats (the same operations on the
                # same draw, bit for bit: see the tests); it is the simulation's hot path.
                k = sde_sigma * math.sqrt(ds)
                xi = rng.standard_normal(3).tolist()
                mx, my, mz = dx + k * xi[0], dy + k * xi[1], dz + k * xi[2]
            elif noise is not None:
                mx, my, mz = noise.perturb(np.array([dx, dy, dz]), rng).tolist()
            else:
                mx, my, mz = dx, dy, dz
            sp, cp = self.position, self.commanded
            sp[0] += mx
            sp[1] += my
            sp[2] += mz
            cp[0] += dx
            cp[1] += dy
            cp[2] += dz
            self.path_length += ds
        wx, wy, wz = self.w_eff.tolist()
        if wx != 0.0 or wy != 0.0 or wz != 0.0:
            self.orientation = normalize(quat_multiply(
                rotvec_quat((wx * period, wy * period, wz * period)), self.orientation))


def _toward(current: np.ndarray, target: np.ndarray, limit: float) -> tuple[np.ndarray, bool]:
    """``current`` moved toward ``target`` by at most ``limit``; whether it got there."""
    dv = target - current
    norm = math.sqrt(float(dv @ dv))
    if norm <= limit:
        return target.copy(), True
    return current + dv * (limit / norm), False
