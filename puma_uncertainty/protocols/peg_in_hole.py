"""Peg-in-hole protocol (ROS-free): plan, predict, run 2-D trials, compare with straight-to-goal.

For each geometry: plan A -> B -> ... with the paper's per-step criterion (eq. 8, better
estimator), predict the plan's success probability (ends stuck on the goal edge) by Monte Carlo
over the model with one seed, measure it over ``n_trials`` independent 2-D trials with another,
and do the same for the baseline that heads straight for the goal's midpoint.  The agreement
test is |predicted - measured| <= 3 sqrt(se_p^2 + se_m^2); the comparison with the baseline is a
two-proportion z statistic.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from puma_uncertainty.peg_in_hole import optimiser as op
from puma_uncertainty.peg_in_hole import paper_setting as ps
from puma_uncertainty.peg_in_hole.geometry import Scene
from puma_uncertainty.peg_in_hole.trials import PegModel, simulate_trials


@dataclass
class Comparison:
    name: str
    plan: op.Plan
    predicted: float
    predicted_se: float
    measured: float
    measured_se: float
    straight: float
    straight_se: float

    @property
    def agreement_z(self) -> float:
        return (self.predicted - self.measured) / math.hypot(self.predicted_se, self.measured_se)

    @property
    def improvement_z(self) -> float:
        return (self.measured - self.straight) / math.hypot(self.measured_se, self.straight_se)

    def as_dict(self) -> dict[str, Any]:
        return {"name": self.name, "plan": self.plan.as_dict(), "predicted": self.predicted,
                "predicted_se": self.predicted_se, "measured": self.measured, "measured_se": self.measured_se,
                "straight": self.straight, "straight_se": self.straight_se,
                "agreement_z": self.agreement_z, "improvement_z": self.improvement_z}


def run(scene: Scene, model: PegModel, n_trials: int = 2000, n_predict: int = 20_000, n_samples: int = 10_000,
        estimator: str = "ring", seed: int = 0, max_steps: int = 6, n_grid: int = 72) -> Comparison:
    """Plan on ``scene`` from ``scene.start`` and compare prediction, trials and the baseline."""
    if scene.start is None:
        raise ValueError(f"geometry {scene.name!r}: needs a start")
    plan = op.plan_path(scene, model, scene.start, estimator=estimator, n_samples=n_samples, seed=seed,
                        max_steps=max_steps, n_grid=n_grid)
    pred = op.predict_plan_success(scene, model, plan, n=n_predict, seed=seed + 1)
    meas = simulate_trials(scene, model, scene.start, plan.directions, n_trials, seed + 2)
    straight = simulate_trials(scene, model, scene.start, op.straight_directions(scene, scene.start), n_trials, seed + 3)
    return Comparison(scene.name, plan, pred.rate, pred.se, meas.rate, meas.se, straight.rate, straight.se)


def run_all(n_trials: int = 2000, n_predict: int = 20_000, n_samples: int = 10_000, seed: int = 0,
            out_dir: Path | None = None) -> list[Comparison]:
    """The paper's setting (notch) and ours (pocket); writes peg_in_hole.json to ``out_dir``."""
    results = [run(ps.scene(name), ps.PAPER_MODEL, n_trials, n_predict, n_samples, seed=seed)
               for name in ("notch", "pocket")]
    if out_dir is not None:
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        (out_dir / "peg_in_hole.json").write_text(json.dumps([r.as_dict() for r in results], indent=2))
    return results


def main() -> None:  # pragma: no cover - a convenience for `python -m`
    import argparse

    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--trials", type=int, default=2000)
    p.add_argument("--out", type=Path, default=None)
    a = p.parse_args()
    for r in run_all(n_trials=a.trials, out_dir=a.out):
        print(f"{r.name}: predicted {r.predicted:.3f} +- {r.predicted_se:.3f}, measured {r.measured:.3f} +- "
              f"{r.measured_se:.3f} (z = {r.agreement_z:+.2f}); straight {r.straight:.3f} +- {r.straight_se:.3f} "
              f"(improvement z = {r.improvement_z:.1f}); waypoints {np.round(r.plan.waypoints, 2).tolist()}")


if __name__ == "__main__":  # pragma: no cover
    main()
