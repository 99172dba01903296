"""Figures 6 and 7 are written as PNGs, from core trials and from traced trials."""
import numpy as np

from puma_uncertainty.protocols.velocity_profile import TrialRecord, simulate_trials
from puma_uncertainty.figures.velocity_profile import make_figures
from puma_uncertainty.velocity_profile.impact import ImpactModel
from puma_uncertainty.velocity_profile.model import ApproachModel
from puma_uncertainty.velocity_profile.optimiser import plan_optimised
from puma_uncertainty.velocity_profile.planner import PlanningProblem

PNG = b"\x89PNG\r\n\x1a\n"


def test_figures(tmp_path):
    pb = PlanningProblem(ApproachModel(1.0, sigma_w0=0.02, sigma_w=0.05, sensed_distance=0.5), ImpactModel(400.0, 2.0),
                         tau_max=6.0, f_max=22.0, resolution=2e-3)
    plan = plan_optimised(pb)
    recs = simulate_trials(pb.model, plan.profile, pb.impact, pb.tau_max, pb.f_max, 100, np.random.default_rng(0))
    paths = make_figures(pb, plan, recs, tmp_path / "a")
    traced = [TrialRecord(True, 1.0, 0.9, 0.05, 10.0, True, np.linspace(0, 2, 50), np.linspace(0, 10, 50))]
    paths += make_figures(pb, plan, traced, tmp_path / "b")
    for p in paths:
        data = p.read_bytes()
        assert data.startswith(PNG) and len(data) > 10_000
