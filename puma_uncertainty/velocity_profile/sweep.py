"""The velocity-profile sweep of issue 15: planners and baselines side by side.

Scenarios: tau_max in {2, 3, 4, 6} s x f_max in {15, 20, 30} N x sigma_w0 in {0.01, 0.02,
0.04} m, the obstacle d = 0.1 m away (sensed from the start), v_max 0.25 m/s, a_max 1 m/s^2,
1 mm resolution, the impact model passed in (the calibrated one of config/planner.yaml in the
bench and the tests).  Per scenario: the search of :mod:`.optimiser` with its upper bound, the
paper's step-by-step rule, the best constant speed and the best brake profile (full speed, brake
at a_max to w, hold w) of a search independent of the optimiser's: a 48 x 96 grid of (w, the
point where w is reached), then the 7 x 7 grid around the best point, halved 6 times.
bench/bench_velocity_profile.py prints the table.
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from .impact import ImpactModel
from .model import ApproachModel
from .optimiser import brake_profiles, plan_optimised
from .planner import PlanningProblem, _success, best_constant_velocity, plan_step_by_step

__all__ = ["SCENARIOS", "SweepRow", "best_brake_profile", "scenario_problem", "sweep"]

SCENARIOS = list(itertools.product((2.0, 3.0, 4.0, 6.0), (15.0, 20.0, 30.0), (0.01, 0.02, 0.04)))
DISTANCE = 0.1


@dataclass(frozen=True)
class SweepRow:
    tau_max: float
    f_max: float
    sigma_w0: float
    optimised: float
    upper_bound: float
    step_by_step: float
    constant: float
    brake: float

    @property
    def shortfall(self) -> float:
        """How much the best baseline beats the optimiser by (<= 0: it does not)."""
        return max(self.step_by_step, self.constant, self.brake) - self.optimised


def scenario_problem(tau_max: float, f_max: float, sigma_w0: float, impact: ImpactModel) -> PlanningProblem:
    model = ApproachModel(DISTANCE, sigma_w0=sigma_w0, sensed_distance=DISTANCE)
    return PlanningProblem(model, impact, tau_max=tau_max, f_max=f_max, v_max=0.25, a_max=1.0, resolution=1e-3)


def best_brake_profile(problem: PlanningProblem) -> tuple[float, float, float]:
    """(Psi{S}, w [m/s], x [m]) of the best brake profile: grid, then local grids (module docstring)."""
    length = problem.steps * problem.resolution
    w = np.linspace(problem.v_max / 48, problem.v_max, 48)
    x = np.linspace(0.0, length, 96)
    dw, dx = w[1] - w[0], x[1] - x[0]
    best = (-1.0, 0.0, 0.0)
    for _ in range(7):
        ww, xx = np.meshgrid(w, x, indexing="ij")
        psi = _success(problem, brake_profiles(problem, ww.ravel(), xx.ravel()))
        k = int(np.argmax(psi))
        if psi[k] > best[0]:
            best = (float(psi[k]), float(ww.ravel()[k]), float(xx.ravel()[k]))
        w = np.clip(best[1] + dw * np.linspace(-1.0, 1.0, 7), 1e-4, problem.v_max)
        x = np.clip(best[2] + dx * np.linspace(-1.0, 1.0, 7), 0.0, length)
        dw, dx = dw / 2.0, dx / 2.0
    return best


def sweep(impact: ImpactModel, scenarios=SCENARIOS) -> list[SweepRow]:
    rows = []
    for tau, f_max, sigma in scenarios:
        pb = scenario_problem(tau, f_max, sigma, impact)
        opt = plan_optimised(pb)
        rows.append(SweepRow(tau, f_max, sigma, opt.success, opt.upper_bound, plan_step_by_step(pb).success,
                             best_constant_velocity(pb).success, best_brake_profile(pb)[0]))
    return rows
