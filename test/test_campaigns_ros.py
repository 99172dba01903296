"""The campaign's cross-check through ROS: its pybullet trials, run again through puma_sim over ROS
(a NodeProcess, PumaSimClient) with the same protocol, seeds and world draws, give the same
outcomes, trial by trial; and a campaign outcome that differs is counted as a mismatch.

The velocity-profile check takes trial 0 of two cells: they share the trial's seed, so the second
needs the fresh reset (a reset restarts the noise streams only when the seed changed).
"""
from __future__ import annotations

from pathlib import Path

import pytest

pytest.importorskip("rclpy")
pytest.importorskip("pybullet")
from puma_uncertainty.campaigns.ros_check import ros_check, sample_indices  # noqa: E402
from puma_uncertainty.campaigns.runner import run_campaign  # noqa: E402
from puma_uncertainty.campaigns.spec import load_spec  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]
SPECS = Path(__file__).resolve().parent.parent / "config" / "campaigns"


def test_sample_indices_spread_over_the_trials():
    assert sample_indices(4, 9) == [0, 1, 2, 3]
    assert sample_indices(100, 3) == [0, 50, 99]
    assert sample_indices(100, 1) == [0] and sample_indices(5, 0) == []
    with pytest.raises(ValueError, match="k=-1"):
        sample_indices(5, -1)


def test_velocity_profile_trials_match_through_ros_and_a_changed_outcome_is_caught():
    result = run_campaign(load_spec(SPECS / "velocity_profile_pybullet.yaml", small=True), workers=1, progress=False)
    assert len(result.cells) == 2
    report = ros_check(result, 1)
    assert [(t["cell"], t["trial"]) for t in report["trials"]] == [(0, 0), (1, 0)]
    assert report["matched"] == report["checked"] == 2, report["trials"]
    result.cells[1].outcomes["success"][0] ^= True     # the campaign's outcome no longer the trial's
    again = ros_check(result, 1)
    assert [t["match"] for t in again["trials"]] == [True, False]


def test_peg_in_hole_trials_match_through_ros():
    result = run_campaign(load_spec(SPECS / "peg_in_hole_pybullet.yaml", small=True), workers=1, progress=False)
    report = ros_check(result, 2)
    assert [(t["cell"], t["trial"]) for t in report["trials"]] == [(0, 0), (0, 3)]
    assert report["matched"] == report["checked"] == 2, report["trials"]
