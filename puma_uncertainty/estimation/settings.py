"""The estimator's settings as parameter rows (ROS-free): the one source of the uncertainty_estimator
node's estimation parameters, the ``estimate`` subcommand's options and the suite's fits.

:func:`estimator_config` makes the :class:`~puma_uncertainty.estimation.estimator.EstimatorConfig`
of a set of values (the rows' names; missing ones take the rows' defaults).
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from puma_uncertainty.estimation.estimator import EstimatorConfig
from puma_uncertainty.params import Param

__all__ = ["SETTINGS", "estimator_config"]

SETTINGS = (
    Param("circle_spacing", 0.0254, "radius step of the circles around each run's start [m] (paper: 1 in)",
          low=0.001, high=1.0),
    Param("max_radius", 0.0, "largest circle [m]; 0 = up to the longest run", low=0.0, high=10.0),
    Param("min_samples", 10, "circles with fewer displacements are left out of the fits and tests",
          low=2, high=1_000_000),
    Param("confidence", 0.9, "chi-square test: reject at a distance above this confidence level",
          low=0.5, high=0.999),
    Param("interval_level", 0.95, "level of the reported intervals", low=0.5, high=0.999),
    Param("ml_interval", "profile", "maximum-likelihood intervals", choices=("profile", "fisher")),
    Param("chi2_bins", 0, "chi-square bins; 0 = 2 n^(2/5)", low=0, high=1000,
          check=lambda v: None if v == 0 or v >= 3 else f"chi2_bins={v!r}: must be 0 or >= 3"),
    Param("command_timeout", 0.0, "a command stops acting this long after its stamp [s] (puma_sim's "
          "cmd_vel_timeout); 0 = never", low=0.0, high=3600.0),
    Param("stationary_window", 0.5, "window before a run whose measurements give its start point [s]",
          low=0.001, high=60.0),
    Param("settle_time", 0.0, "measurements this soon after a motion are not stationary [s]", low=0.0, high=60.0),
    Param("direction_tolerance", 0.01, "contiguous commands within this angle form one run [rad]",
          low=1e-6, high=1.0),
    Param("rest_detection", "stamps", "rest and motion from the stamps, or from the data too (robust to stamp "
          "jitter, drops and late commands)", choices=("stamps", "data")),
    Param("stamp_jitter", 0.02, "largest stamp error rest_detection data allows for [s]", low=0.0, high=1.0),
)


def estimator_config(values: Mapping[str, Any]) -> EstimatorConfig:
    """The EstimatorConfig of ``values`` (every :data:`SETTINGS` name, others ignored; missing ones at
    their defaults); ValueError naming the first bad value."""
    chosen = {row.name: values.get(row.name, row.default) for row in SETTINGS}
    for row in SETTINGS:
        reason = row.validate(chosen[row.name])
        if reason is not None:
            raise ValueError(reason)
    chosen["command_timeout"] = float(chosen["command_timeout"]) or math.inf   # the rows' "0 = never"
    return EstimatorConfig(**chosen)
