"""What the simulation and the experiments know of an arm: :class:`ArmSpec` (ROS-free).

Made by :func:`puma_uncertainty.robot.arms.resolve_arm` from the ``robot`` parameter; used by
the kinematics (``robot.arm_kinematics``) and the simulation, which need not know how it was made.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

START_LABELS: tuple[str, str, str] = ("inner", "middle", "outer")


@dataclass(frozen=True)
class ArmSpec:
    """One arm, as the simulation and the experiments see it (SI units, radians, base frame).

    Joint arrays are in chain order (base to tool) and match :attr:`joint_names`.
    """

    name: str
    urdf: Path
    """the URDF to load (pybullet: ``useFixedBase=True``; its root is :attr:`base_link`)"""
    base_link: str
    flange_link: str
    sensor_link: str
    """child link of :attr:`sensor_joint`: the F/T sensor's measuring frame (``wrist_wrench``'s frame_id)"""
    tool_link: str
    sensor_joint: str
    """fixed joint between flange and tool on which the F/T sensor is enabled"""
    joint_names: tuple[str, ...]
    lower: tuple[float, ...]
    """lower joint limits [rad] (-inf for a continuous joint)"""
    upper: tuple[float, ...]
    """upper joint limits [rad] (+inf for a continuous joint)"""
    velocity_limit: tuple[float, ...]
    """[rad/s], from the URDF"""
    effort_limit: tuple[float, ...]
    """[N m], from the URDF"""
    home: tuple[float, ...]
    """home configuration [rad]: the tool points straight down (tool z = -base z)"""
    start_positions: tuple[tuple[float, float, float], ...]
    """tool0 positions [m] for the control-uncertainty experiment, :data:`START_LABELS` order:
    near the inner boundary, in the middle and near the outer boundary of the workspace, on the
    horizontal plane of the home tool tip, each reachable with the home tool orientation (tool
    down) and with 0.14 m straight lines in 16 directions from it staying reachable"""
    tool_mass: float
    """mass beyond :attr:`sensor_joint` [kg]: what the F/T sensor weighs statically"""
    tool_down: tuple[tuple[float, float, float], ...] = ()
    """tool0 orientation (3x3 rotation, rows) at :attr:`home`, tool z = -base z: the orientation
    the control-uncertainty experiment holds (the PUMA's is Ry(pi) = diag(-1, 1, -1))"""
    source: str = ""
    """where the arm came from (package URDF or user path), for logs"""
    links: tuple[str, ...] = field(default=(), repr=False)
    """all link names of :attr:`urdf`"""
    catalogued: bool = False
    """a named arm of :func:`known_robots` (its frames, home and start positions are the table's)"""

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    @property
    def lower_array(self) -> np.ndarray:
        return np.array(self.lower, dtype=float)

    @property
    def upper_array(self) -> np.ndarray:
        return np.array(self.upper, dtype=float)

    @property
    def velocity_array(self) -> np.ndarray:
        return np.array(self.velocity_limit, dtype=float)

    @property
    def home_array(self) -> np.ndarray:
        return np.array(self.home, dtype=float)

    @property
    def tool_down_rotation(self) -> np.ndarray:
        """:attr:`tool_down` as a 3x3 array."""
        return np.array(self.tool_down, dtype=float)

    def start_position(self, label: str) -> np.ndarray:
        """The start position [m] named ``inner``, ``middle`` or ``outer``."""
        if label not in START_LABELS:
            raise ValueError(f"start position label must be one of {START_LABELS}, got {label!r}")
        return np.array(self.start_positions[START_LABELS.index(label)], dtype=float)

    def within_limits(self, q: Sequence[float], tol: float = 1e-9) -> bool:
        qa = np.asarray(q, dtype=float)
        return bool(np.all(qa >= self.lower_array - tol) and np.all(qa <= self.upper_array + tol))
