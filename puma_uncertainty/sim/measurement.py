"""One noisy reading of the simulated arm: the sensor side of the paper's uncertainties (ROS-free).

Measured = true + N(0, sigma_c^2 I) on the tool position (``SensorModel``'s noise, optional
rounding to the ``quantization`` grid), N(0, sigma_c_orientation^2 I) [rad] as a rotation vector
on its orientation, and the joint positions consistent with it: q_meas = q_true +
J^+(q_true) [dp; dtheta] (the noisy joints whose forward kinematics give the noisy pose to first
order; exact inverse away from singularities).  Joint velocities and efforts are reported
noise-free.  The wrench gets N(0, sigma_force^2 I) and N(0, sigma_torque^2 I).  Plain floats:
the node publishes every reading.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from puma_uncertainty.sim.config import SimConfig
from puma_uncertainty.sim.quaternions import normalize, quat_multiply, rotvec_quat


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


def noisy_reading(truth: tuple[Sequence[float], ...], xi: list[float], sigma_c: float, c: SimConfig,
                  inverse: Callable[[Sequence[float]], list[float]]) -> tuple[Sequence[float], ...]:
    """The measured (joint positions, velocities, efforts, tool position, quaternion xyzw, wrench)
    of ``truth`` (the same tuple, true) with the 12 standard normals ``xi``: 3 position, 3
    orientation, 6 wrench; ``inverse(e)``: the damped pseudo-inverse of the tool Jacobian at the
    true q applied to a pose error e (``ResolvedRateController.apply``)."""
    q, qd, eff, pos, quat, wrench = truth
    pos_m = [pos[0] + xi[0] * sigma_c, pos[1] + xi[1] * sigma_c, pos[2] + xi[2] * sigma_c]
    step = c.quantization
    if step > 0.0:
        pos_m = [step * round(x / step) for x in pos_m]
    so = c.sigma_c_orientation
    rot = [xi[3] * so, xi[4] * so, xi[5] * so]
    quat_m = list(normalize(quat_multiply(rotvec_quat(rot), quat))) if so > 0.0 else list(quat)
    dq = inverse([pos_m[0] - pos[0], pos_m[1] - pos[1], pos_m[2] - pos[2], rot[0], rot[1], rot[2]])
    q_m = [a + b for a, b in zip(q, dq)]
    sf, st = c.sigma_force, c.sigma_torque
    wrench_m = [wrench[0] + xi[6] * sf, wrench[1] + xi[7] * sf, wrench[2] + xi[8] * sf,
                wrench[3] + xi[9] * st, wrench[4] + xi[10] * st, wrench[5] + xi[11] * st]
    return q_m, qd, eff, pos_m, quat_m, wrench_m
