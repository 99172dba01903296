"""The defaults that follow the arm: the PUMA's spec, an arm's home tool tip, its world (ROS-free)."""
from __future__ import annotations

import functools
from collections.abc import Sequence

import numpy as np

from puma_uncertainty.robot.arm_kinematics import ArmKinematics
from puma_uncertainty.robot.arm_spec import ArmSpec
from puma_uncertainty.robot.arms import resolve_arm
from puma_uncertainty.sim.fixtures import PUMA_HOME_TOOL, Fixture, arm_fixtures, default_fixtures


@functools.lru_cache(maxsize=1)
def puma_arm() -> ArmSpec:
    """The PUMA-560's :class:`ArmSpec` (urdf/puma560.urdf), the default arm."""
    return resolve_arm("puma560")


def home_tool_position(spec: ArmSpec) -> tuple[float, float, float]:
    """The arm's tool tip at its home [m] (for the PUMA the rounded :data:`PUMA_HOME_TOOL`)."""
    if spec == puma_arm():
        return PUMA_HOME_TOOL
    with ArmKinematics(spec) as kin:
        return tuple(float(v) for v in kin.fk(spec.home_array)[:3, 3])  # type: ignore[return-value]


def default_world(spec: ArmSpec, tool_home: Sequence[float] | None = None) -> tuple[Fixture, ...]:
    """The fixtures an arm gets by default (``SimConfig``): the PUMA's world, moved with the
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
