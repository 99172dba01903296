"""The suite's options and experiments by name: what ``puma-uncertainty run --help`` shows, without
the suite's machinery (ROS, the steps) that :mod:`puma_uncertainty.suite.runner` brings in."""
from __future__ import annotations

from typing import Any

from puma_uncertainty.machine import usable_cores

__all__ = ["DEFAULT_OPTIONS", "FULL_OPTIONS", "SMALL_OPTIONS", "STEP_NAMES"]

STEP_NAMES = ("control", "velocity-profile", "peg-in-hole")
"""The experiments in the order a run takes them (the runner's ``STEP_FACTORIES``)."""

# The paper's sizes for the control experiment (16 directions x 3 places x 15 runs = 720 lines); the
# trials that run on puma_sim (as fast as it can: a fraction of a second each) number 30 per
# velocity-profile planner and 30 peg-in-hole trials, enough for the binomial 3-sigma comparison
# with the prediction; the same plans run 300 times more in process (pybullet on Dask workers, the
# same trial protocols, stopped once their outcome is decided), so that each row would detect a
# difference from its prediction of 3 standard errors, at most 0.087 (``--full``: 1,000, 0.047).  The
# peg-in-hole 2-D trials (core level, vectorised) number 10^4 per plan (their predictions from 20 x
# as many model samples): the executed-optimal plan's lead over eq. 8's is then some 25 standard errors.
DEFAULT_OPTIONS: dict[str, Any] = {
    "seed": 1992,
    "directions": 16,
    "places": 3,
    "runs": 15,
    "line_length_m": None,  # the protocol's: 0.132 m, a little over 5 in so the 5-in circle is crossed
    "velocity_profile_trials": 30,  # per planner, on puma_sim
    "peg_in_hole_trials": 10_000,  # 2-D trials per plan (core level, vectorised: seconds)
    "peg_in_hole_samples": 200,
    "peg_in_hole_sim_trials": 30,  # on puma_sim
    # the plans run again in process (pybullet, the ROS path's protocols) on Dask workers
    "velocity_profile_in_process_trials": 300,  # per planner
    "peg_in_hole_in_process_trials": 300,  # per open-loop plan
    "workers": usable_cores(),  # local Dask worker processes for them
    "scheduler": None,  # or a Dask scheduler's tcp://HOST:PORT, whose workers run them instead
    "real_time_factor": 0.0,  # as fast as possible
    "sims": usable_cores(),  # simulators the control experiment's stars are spread over (sim_0 ... sim_{N-1})
    "storage": "mcap",
    "record": True,
}
SMALL_OPTIONS: dict[str, Any] = {
    "directions": 8, "places": 1, "runs": 2, "velocity_profile_trials": 4,
    "peg_in_hole_trials": 10, "peg_in_hole_samples": 50, "peg_in_hole_sim_trials": 2,
    "velocity_profile_in_process_trials": 4, "peg_in_hole_in_process_trials": 2,
}
FULL_OPTIONS: dict[str, Any] = {"velocity_profile_in_process_trials": 1000, "peg_in_hole_in_process_trials": 1000}
"""``--full``: the thousand-trial validation of every plan in process"""
