"""One kinematics interface for every arm, and its one damped-least-squares IK loop (ROS-free).

:class:`ChainKinematics` is what callers use, whichever back end computes it:
:class:`~puma_uncertainty.robot.kinematics.PumaKinematics` (the PUMA-560's DH model) or
:class:`~puma_uncertainty.robot.arm_kinematics.ArmKinematics` (any URDF through pybullet);
``arm_kinematics.kinematics_for(arm)`` picks one.  Both run :func:`solve_ik`, so IK differs
between them only in how the pose, the error and the Jacobian are computed.

Conventions: SI units, base frame, joint vectors in :attr:`ChainKinematics.joint_names` order,
Jacobians ``[v; omega]`` (6 x n) of the tool frame's origin.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]


@dataclass(frozen=True)
class IKResult:
    """Outcome of an IK solve (:func:`solve_ik`)."""

    q: Array
    """joint angles [rad], within the joint limits"""
    success: bool
    """position (and orientation, if asked) within tolerance"""
    position_error: float
    """|p_target - p(q)| [m]"""
    orientation_error: float
    """angle between target and reached orientation [rad] (0 if no orientation was asked)"""
    iterations: int
    """iterations used, over all restarts"""


def check_ik_options(tol: float, rot_tol: float, max_step: float, max_iterations: int, restarts: int) -> None:
    """ValueError naming the first bad option of :func:`solve_ik`."""
    for name, v in (("tol", tol), ("rot_tol", rot_tol), ("max_step", max_step)):
        if not (v > 0 and np.isfinite(v)):
            raise ValueError(f"{name} must be positive and finite, got {v!r}")
    if max_iterations < 1 or restarts < 0:
        raise ValueError(f"max_iterations must be >= 1 and restarts >= 0, got {max_iterations}, {restarts}")


def solve_ik(
    residual: Callable[[Array], tuple[Array, float, float]],
    jacobian: Callable[[Array], Array],
    step: Callable[[Array, Array], Array],
    start: Array,
    lower: Array,
    upper: Array,
    sample: tuple[Array, Array],
    *,
    tol: float,
    rot_tol: float,
    max_iterations: int,
    restarts: int,
    seed: int,
    max_step: float,
) -> IKResult:
    """Damped-least-squares IK with joint limits, the loop of every back end.

    ``residual(q)``: (task error e, position error [m], orientation error [rad]);
    ``jacobian(q)``: the rows of the Jacobian that ``e`` has (called after ``residual(q)``);
    ``step(J, e)``: the damped-least-squares joint step.  Each step is limited to ``max_step``
    rad and clipped to ``[lower, upper]``, so every iterate respects the limits; a start that
    stalls (against a limit, at a singularity) restarts from configurations drawn uniformly in
    ``sample`` = (low, high) with ``seed``.  Returns the best iterate; ``success`` says whether it
    is within ``tol`` [m] and ``rot_tol`` [rad].
    """
    check_ik_options(tol, rot_tol, max_step, max_iterations, restarts)
    rng = np.random.default_rng(seed)
    best: tuple[float, Array, float, float] | None = None
    total = 0
    q = np.clip(start, lower, upper)
    for attempt in range(restarts + 1):
        if attempt > 0:
            q = rng.uniform(*sample)
        for _ in range(max_iterations):
            total += 1
            e, pos_err, rot_err = residual(q)
            score = pos_err + rot_err
            if best is None or score < best[0]:
                best = (score, q.copy(), pos_err, rot_err)
            if pos_err <= tol and rot_err <= rot_tol:
                return IKResult(q.copy(), True, pos_err, rot_err, total)
            dq = step(jacobian(q), e)
            norm = float(np.linalg.norm(dq))
            if norm > max_step:
                dq *= max_step / norm
            q_next = np.clip(q + dq, lower, upper)
            if np.max(np.abs(q_next - q)) < 1e-14:  # stalled against a limit or a singularity
                break
            q = q_next
    assert best is not None
    _, q_best, pos_err, rot_err = best
    return IKResult(q_best, bool(pos_err <= tol and rot_err <= rot_tol), pos_err, rot_err, total)


class ChainKinematics(ABC):
    """FK, Jacobian and IK of an arm's base -> tool chain (the interface every back end has).

    A context manager: :meth:`close` frees what the back end holds (a physics client).
    """

    joint_names: tuple[str, ...]
    lower: Array
    """lower joint limits [rad]"""
    upper: Array
    """upper joint limits [rad]"""

    @property
    def n(self) -> int:
        return len(self.joint_names)

    @abstractmethod
    def _as_q(self, q: ArrayLike, name: str = "q") -> Array:
        """``q`` as n finite floats, else ValueError naming ``name``."""

    @abstractmethod
    def fk(self, q: ArrayLike) -> Array:
        """Pose (4x4) of the tool in the base frame."""

    @abstractmethod
    def jacobian(self, q: ArrayLike) -> Array:
        """Geometric Jacobian (6 x n, rows ``[v; omega]``) of the tool frame's origin."""

    @abstractmethod
    def ik(self, position: ArrayLike | None = None, rotation: ArrayLike | None = None,
           q0: ArrayLike | None = None, **options) -> IKResult:
        """IK of the tool (:func:`solve_ik`): ``position`` [m] and/or ``rotation`` (3x3)."""

    @abstractmethod
    def start_configuration(self, position: ArrayLike, rotation: ArrayLike | None = None) -> IKResult:
        """Joint angles putting the tool at ``position`` with ``rotation`` (default: tool down as
        at home), the same every time for the same input (the back end says how it is chosen)."""

    @abstractmethod
    def tool_down_rotation(self) -> Array:
        """The tool orientation at home (tool z = -base z), 3x3."""

    @abstractmethod
    def collisions(self, q: ArrayLike, clearance: float) -> list[tuple[str, str]]:
        """Pairs of links closer than ``clearance`` [m] at ``q``."""

    def within_limits(self, q: ArrayLike, tol: float = 1e-9) -> bool:
        qa = self._as_q(q)
        return bool(np.all(qa >= self.lower - tol) and np.all(qa <= self.upper + tol))

    def sigma_min(self, q: ArrayLike) -> float:
        """Smallest singular value of the 6 x n tool Jacobian (0 at a singularity; n >= 6)."""
        return float(np.linalg.svd(self.jacobian(q), compute_uv=False)[-1])

    def ik_path(self, positions: ArrayLike, rotation: ArrayLike, q0: ArrayLike, **options) -> list[IKResult]:
        """IK along a sequence of positions, each warm-started from the last (no restarts: the
        solution follows the arm's continuous motion and keeps its branch); stops at a failure."""
        pts = np.asarray(positions, dtype=float).reshape(-1, 3)
        options.setdefault("restarts", 0)
        out: list[IKResult] = []
        q = self._as_q(q0, "q0")
        for p in pts:
            res = self.ik(p, rotation, q, **options)
            out.append(res)
            if not res.success:
                break
            q = res.q
        return out

    def close(self) -> None:
        """Free the back end's resources (nothing by default)."""

    def __enter__(self) -> ChainKinematics:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

