"""Quaternions (x, y, z, w) in plain floats: the simulation's control step and sensor readings
call these every period, where numpy's per-call overhead would dominate (ROS-free)."""
from __future__ import annotations

import math
from collections.abc import Sequence

__all__ = ["normalize", "quat_multiply", "quaternion_error", "rotvec_quat"]


def quaternion_error(target: Sequence[float], current: Sequence[float]) -> tuple[float, float, float]:
    """Rotation vector [rad] (base frame) of target * current^-1, quaternions (x, y, z, w)."""
    tx, ty, tz, tw = target
    cx, cy, cz, cw = -current[0], -current[1], -current[2], current[3]
    # q = t * c^-1
    w = tw * cw - tx * cx - ty * cy - tz * cz
    x = tw * cx + tx * cw + ty * cz - tz * cy
    y = tw * cy - tx * cz + ty * cw + tz * cx
    z = tw * cz + tx * cy - ty * cx + tz * cw
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    norm = math.sqrt(x * x + y * y + z * z)
    if norm < 1e-12:
        return (2.0 * x, 2.0 * y, 2.0 * z)
    angle = 2.0 * math.atan2(norm, w)
    k = angle / norm
    return (k * x, k * y, k * z)


def quat_multiply(a: Sequence[float], b: Sequence[float]) -> tuple[float, float, float, float]:
    """Hamilton product a b of quaternions (x, y, z, w)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz)


def rotvec_quat(w: Sequence[float]) -> tuple[float, float, float, float]:
    """The quaternion (x, y, z, w) of rotation vector ``w`` [rad]."""
    angle = math.sqrt(w[0] ** 2 + w[1] ** 2 + w[2] ** 2)
    if angle < 1e-15:
        return (0.5 * w[0], 0.5 * w[1], 0.5 * w[2], 1.0)
    s = math.sin(angle / 2.0) / angle
    return (w[0] * s, w[1] * s, w[2] * s, math.cos(angle / 2.0))


def normalize(q: Sequence[float]) -> tuple[float, float, float, float]:
    n = math.sqrt(sum(x * x for x in q))
    return tuple(x / n for x in q)  # type: ignore[return-value]
