"""The success map of Fig. 6: success probability over (position, velocity) along a plan.

Definition.  For a plan ``v_plan(s)`` and a point (s, v):

    M(s, v) = Psi{S} of the profile that follows the plan up to s and from s on moves at the
              constant speed v,

i.e. the probability already collected by the plan before s (contact before s, within tau_max,
force <= f_max) plus ``P(F <= f_max | v) * P(s < s_c <= min(s + v (tau_max - t_plan(s)), L))``.
This is the criterion of the paper's step-by-step choice ("the velocity that maximises the
success probability given the past"): low speeds do not reach the obstacle within tau_max, high
speeds break the force limit, the dark regions of Fig. 6.  The speed change at s is taken as
instantaneous (the map shows the value of a speed, the planner handles the acceleration limit).

Image convention (``SuccessMap``): ``values[row, col]``, rows = velocity bins (row 0 = the
lowest speed, bin centres ``velocities``, uniform in [0, v_max]), columns = position bins
(column 0 at the start, centres ``positions`` [m] along the approach).  ``frame_id_text`` encodes
the ranges for a sensor_msgs/Image header: ``"velocity_profile_map s:<s0>:<s1> v:<v0>:<v1>"``
(bin *edges*, m and m/s).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .events import success_cells
from .model import VelocityProfile
from .planner import PlanningProblem, ProfilePlan

__all__ = ["SuccessMap", "success_map", "parse_frame_id"]


@dataclass(frozen=True)
class SuccessMap:
    """values (rows = velocity bins, cols = position bins), bin centres and edges (module docstring)."""

    values: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    position_range: tuple[float, float]
    velocity_range: tuple[float, float]

    @property
    def frame_id_text(self) -> str:
        (s0, s1), (v0, v1) = self.position_range, self.velocity_range
        return f"velocity_profile_map s:{s0:.9g}:{s1:.9g} v:{v0:.9g}:{v1:.9g}"


def parse_frame_id(text: str) -> tuple[tuple[float, float], tuple[float, float]]:
    """((s0, s1), (v0, v1)) from :attr:`SuccessMap.frame_id_text`."""
    parts = text.split()
    if len(parts) != 3 or parts[0] != "velocity_profile_map":
        raise ValueError(f"frame_id {text!r}: not a velocity_profile_map range text")
    s = [float(x) for x in parts[1].split(":")[1:]]
    v = [float(x) for x in parts[2].split(":")[1:]]
    return (s[0], s[1]), (v[0], v[1])


def success_map(problem: PlanningProblem, plan: ProfilePlan | VelocityProfile, columns: int = 200,
                rows: int = 100) -> SuccessMap:
    """M(s, v) on ``rows`` x ``columns`` bins (module docstring) for the plan's profile."""
    profile = plan.profile if isinstance(plan, ProfilePlan) else plan
    if columns < 1 or rows < 1:
        raise ValueError(f"columns={columns!r}, rows={rows!r}: must be >= 1")
    contact = problem.contact
    cells = success_cells(profile.v, profile.h, contact, problem.impact, problem.tau_max, problem.f_max)
    collected = np.concatenate([[0.0], np.cumsum(cells)])      # at the nodes
    length = profile.length
    s_edges = np.linspace(0.0, length, columns + 1)
    s = 0.5 * (s_edges[:-1] + s_edges[1:])
    v_edges = np.linspace(0.0, problem.v_max, rows + 1)
    v = 0.5 * (v_edges[:-1] + v_edges[1:])
    past = np.interp(s, profile.s, collected)
    left = np.clip(problem.tau_max - profile.time_at(s), 0.0, None)
    reach = np.minimum(s[None, :] + v[:, None] * left[None, :], length)
    pf = problem.impact.probability_within(v, problem.f_max)[:, None]
    future = pf * contact.mass(np.broadcast_to(s, reach.shape), reach)
    values = np.clip(past[None, :] + future, 0.0, 1.0)
    return SuccessMap(values, s, v, (0.0, float(length)), (0.0, float(problem.v_max)))
