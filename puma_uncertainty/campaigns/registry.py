"""The experiment kinds a campaign can run, by name."""
from __future__ import annotations

from puma_uncertainty.campaigns import coverage, peg_in_hole, velocity_profile
from puma_uncertainty.campaigns.experiment import Experiment

EXPERIMENTS: dict[str, Experiment] = {e.name: e for e in (velocity_profile.EXPERIMENT, peg_in_hole.EXPERIMENT,
                                                           coverage.EXPERIMENT)}
