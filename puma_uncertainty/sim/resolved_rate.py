"""Resolved-rate control with damped least squares (ROS-free).

* :func:`dls_pinv` — the damped least-squares pseudo-inverse J^T (J J^T + lambda^2 I)^-1 computed
  through the SVD (by LU where that provably gives the same), the damping switched on smoothly
  only near a singularity (smallest singular value below ``threshold``; Maciejewski & Klein 1988,
  Chiaverini 1997), so that away from singularities it is the exact inverse and the tool tracks
  its set-point exactly.
* :class:`ResolvedRateController` — a dead-beat resolved-rate law: the joint velocity that brings
  the tool from its pose now to the set-point of the end of the control period,
  ``qdot = J^+ [dp; dtheta] / T``, scaled to the joint velocity limits and clamped so that no
  joint target ever leaves its limits (minus a margin).
"""
from __future__ import annotations

import operator
from collections.abc import Sequence

import numpy as np

__all__ = ["ResolvedRateController", "dls_pinv"]


def dls_pinv(jacobian: np.ndarray, damping: float = 0.05, threshold: float = 0.05) -> np.ndarray:
    """Damped least-squares pseudo-inverse of ``jacobian`` (m, n).

    lambda^2 = damping^2 (1 - (s_min / threshold)^2) when the smallest singular value s_min is
    below ``threshold``, else 0; the inverse is V diag(s / (s^2 + lambda^2)) U^T.

    A square Jacobian is first inverted by LU: s_min = 1 / ||J^-1||_2 >= 1 / ||J^-1||_F, so a
    Frobenius norm of the inverse below 1 / ``threshold`` proves that no damping applies and the
    inverse is the answer (a third of the SVD's cost; the SVD decides only near a singularity).
    """
    if jacobian.shape[0] == jacobian.shape[1]:
        try:
            inverse = np.linalg.inv(jacobian)
        except np.linalg.LinAlgError:
            pass   # exactly singular: the SVD below damps it
        else:
            flat = inverse.ravel()
            bound = max(threshold, 1e-12)   # (the SVD below also drops s <= 1e-12)
            if float(flat @ flat) * bound * bound < 1.0:
                return inverse
    u, s, vt = np.linalg.svd(jacobian, full_matrices=False)
    s_min = float(s[-1])
    lam2 = damping**2 * (1.0 - (s_min / threshold) ** 2) if s_min < threshold else 0.0
    if lam2 > 0.0:
        inv = s / (s * s + lam2)
    elif s_min > 1e-12:   # (the singular values are sorted: all of them are)
        inv = 1.0 / s
    else:
        inv = np.where(s > 1e-12, 1.0 / np.where(s > 1e-12, s, 1.0), 0.0)
    return (vt.T * inv) @ u.T


class ResolvedRateController:
    """Dead-beat resolved-rate control of the tool pose with a cached DLS inverse.

    ``lower``/``upper`` joint limits [rad], ``velocity_limit`` [rad/s]; ``limit_margin`` [rad]
    keeps the targets strictly inside the limits; the DLS inverse is recomputed when a joint has
    moved more than ``refresh`` [rad] since the last one (a stale inverse costs a relative error
    of order ``refresh`` in one period, corrected in the next, never accumulated).
    """

    def __init__(self, lower: Sequence[float], upper: Sequence[float], velocity_limit: Sequence[float],
                 damping: float = 0.05, threshold: float = 0.05, limit_margin: float = 1e-3,
                 refresh: float = 5e-3) -> None:
        self.lower = np.asarray(lower, dtype=float) + limit_margin
        self.upper = np.asarray(upper, dtype=float) - limit_margin
        if np.any(self.lower >= self.upper):
            raise ValueError(f"joint limits {lower!r}..{upper!r} leave no room for the margin {limit_margin!r}")
        self.velocity_limit = np.asarray(velocity_limit, dtype=float)
        self._inverse_velocity_limit_list = (1.0 / self.velocity_limit).tolist()
        self._lower_list = self.lower.tolist()
        self._upper_list = self.upper.tolist()
        self.damping = float(damping)
        self.threshold = float(threshold)
        self.refresh = float(refresh)
        self._q_at: list[float] | None = None
        self._rows: list[list[float]] = []
        self.saturated = False

    def invalidate(self) -> None:
        self._q_at = None

    def needs_jacobian(self, q: Sequence[float]) -> bool:
        """Whether a joint moved more than ``refresh`` since the cached inverse (or there is none)."""
        at = self._q_at
        if at is None:
            return True
        refresh = self.refresh
        for i in range(len(at)):
            if abs(q[i] - at[i]) > refresh:
                return True
        return False

    def set_jacobian(self, q: Sequence[float], jacobian: np.ndarray) -> None:
        self._rows = dls_pinv(jacobian, self.damping, self.threshold).tolist()   # the DLS inverse's rows
        self._q_at = [float(x) for x in q]

    def apply(self, e: Sequence[float]) -> list[float]:
        """The cached inverse times the 6-vector ``e`` (plain floats: numpy's call costs more than
        the 6 n products)."""
        e0, e1, e2, e3, e4, e5 = e
        return [r[0] * e0 + r[1] * e1 + r[2] * e2 + r[3] * e3 + r[4] * e4 + r[5] * e5 for r in self._rows]

    def limit(self, q: Sequence[float], qdot: Sequence[float], period: float) -> list[float]:
        """``qdot`` scaled uniformly to the velocity limits (the direction of motion is kept), then
        clamped per joint so that q + qdot T stays inside the limits minus the margin.

        Plain floats: six joints, called every control period, where numpy's per-call overhead
        would dominate.
        """
        return self._limit([float(x) for x in qdot], q, period)

    def _limit(self, out: list[float], q: Sequence[float], period: float) -> list[float]:
        """:meth:`limit` on a list of floats of its own (changed in place and returned)."""
        peak = max(0.0, max(map(operator.mul, map(abs, out), self._inverse_velocity_limit_list)))
        self.saturated = peak > 1.0
        if self.saturated:
            out = [a / peak for a in out]
        lower, upper = self._lower_list, self._upper_list
        for i in range(len(out)):
            qi = q[i]
            nxt = qi + out[i] * period
            # A joint found outside (numerically) is brought straight back in.
            if nxt < lower[i]:
                out[i] = (lower[i] - qi) / period
                self.saturated = True
            elif nxt > upper[i]:
                out[i] = (upper[i] - qi) / period
                self.saturated = True
        return out

    def track(self, q: Sequence[float], pose_error: list[float], period: float) -> list[float]:
        """qdot [rad/s] that removes the 6-vector ``pose_error`` [dp (m); dtheta (rad)] in ``period``
        [s], limited as :meth:`limit` does (plain floats: the simulation's hot path)."""
        inv = 1.0 / period
        return self._limit([x * inv for x in self.apply(pose_error)], q, period)
