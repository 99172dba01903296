"""The eq. 8 plan, the executed-optimal plan and the closed-loop policy side by side (ROS-free).

For one geometry: each planner's success probability (ends stuck on the goal edge) predicted by
Monte Carlo over the model with one seed and measured over independent 2-D trials with another
(``|predicted - measured| <= 3 sqrt(se_p^2 + se_m^2)`` is the agreement test).  The closed-loop
policy (:mod:`closed_loop`) has no closed form either: its prediction is a run of the policy under
the model with its own seed, at the closed-loop trial count.

    python -m puma_uncertainty.peg_in_hole.comparison [--trials 10000] [--closed 300]

prints the table for the paper's notch and this project's pocket.
"""
from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from puma_uncertainty.peg_in_hole import closed_loop as cl
from puma_uncertainty.peg_in_hole import executed as ex
from puma_uncertainty.peg_in_hole import optimiser as op
from puma_uncertainty.peg_in_hole import paper_setting as ps
from puma_uncertainty.peg_in_hole.geometry import Scene
from puma_uncertainty.peg_in_hole.trials import PegModel, open_loop_trials

# the position sensor of the closed-loop row with a sensor: std of one measurement [m]
SENSOR_SIGMA = 0.05


@dataclass
class Row:
    """One planner's numbers: directions [rad], predicted and measured success with SEs."""

    planner: str
    directions: np.ndarray
    predicted: float
    predicted_se: float
    measured: float
    measured_se: float
    n_trials: int

    @property
    def agreement_z(self) -> float:
        return (self.predicted - self.measured) / math.hypot(self.predicted_se, self.measured_se)

    def as_dict(self) -> dict[str, Any]:
        return {"planner": self.planner, "directions": np.asarray(self.directions).tolist(),
                "predicted": self.predicted, "predicted_se": self.predicted_se, "measured": self.measured,
                "measured_se": self.measured_se, "n_trials": self.n_trials, "agreement_z": self.agreement_z}


def improvement_z(better: Row, worse: Row) -> float:
    """Two-proportion z of the measured rates (independent trials)."""
    return (better.measured - worse.measured) / math.hypot(better.measured_se, worse.measured_se)


def compare(scene: Scene, model: PegModel, start: np.ndarray | None = None, n_trials: int = 10_000,
            n_predict: int = 20_000, n_closed: int = 300, sensor_sigma: float = SENSOR_SIGMA, seed: int = 0,
            n_samples: int = 10_000, executed_samples: int = 2000, n_inner: int = 200,
            n_grid: int = 72, plans: tuple[op.Plan, op.Plan] | None = None) -> list[Row]:
    """Rows ``eq8``, ``executed``, ``closed loop`` (no sensor) and ``closed loop, sensor`` (a
    position measurement of std ``sensor_sigma`` after each move) for ``scene`` from ``start``
    (default ``scene.start``).  ``plans``: (eq. 8 plan, executed-optimal plan) planned elsewhere
    (as the planner node plans them, say); then ``seed`` seeds the trials only."""
    start = scene.start if start is None else start
    if start is None:
        raise ValueError(f"geometry {scene.name!r}: needs a start")
    q = scene.check_free(start, "start")
    if plans is None:
        eq8 = op.plan_path(scene, model, q, n_samples=n_samples, seed=seed, n_grid=n_grid)
        exe = ex.plan_executed(scene, model, q, n_samples=executed_samples, seed=seed, n_grid=n_grid, reference=eq8)
    else:
        eq8, exe = plans
    rows = []
    for k, (name, plan) in enumerate((("eq8", eq8), ("executed", exe))):
        pred = op.predict_plan_success(scene, model, plan, n=n_predict, seed=seed + 101 + k)
        meas = open_loop_trials(scene, model, q, plan.directions, n_trials, seed + 201 + k)
        rows.append(Row(name, plan.directions, pred.rate, pred.se, meas.rate, meas.se, n_trials))
    for k, (name, sensor) in enumerate((("closed loop", None), ("closed loop, sensor", sensor_sigma))):
        runs = [cl.closed_loop_trials(scene, model, q, exe.directions, n_closed, seed + s + k, sensor_sigma=sensor,
                                      n_inner=n_inner) for s in (301, 401)]
        rows.append(Row(name, exe.directions, runs[0].rate, runs[0].se, runs[1].rate, runs[1].se, n_closed))
    return rows


def main() -> None:  # pragma: no cover - a convenience for `python -m`
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--trials", type=int, default=10_000)
    p.add_argument("--closed", type=int, default=300)
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args()
    for name in ("notch", "pocket"):
        rows = compare(ps.scene(name), ps.PAPER_MODEL, n_trials=a.trials, n_closed=a.closed, seed=a.seed)
        print(f"{name}:")
        for r in rows:
            print(f"  {r.planner:20s} predicted {r.predicted:.4f} +- {r.predicted_se:.4f}  measured {r.measured:.4f} "
                  f"+- {r.measured_se:.4f} ({r.n_trials} trials, z = {r.agreement_z:+.2f})  "
                  f"directions {np.round(r.directions, 3).tolist()}")
        print(f"  executed vs eq8: z = {improvement_z(rows[1], rows[0]):.1f}")


if __name__ == "__main__":  # pragma: no cover
    main()
