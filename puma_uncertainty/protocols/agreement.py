"""The one agreement test of a measured success count with a predicted probability (ROS-free).

"Agrees" means within 3 standard errors: the exact two-sided binomial test's p-value is at least
the two-sided normal tail of 3 sigma (:data:`SIGMA_LEVEL`, 0.0027).
"""
from __future__ import annotations

import math

from scipy import stats

__all__ = ["SIGMA_LEVEL", "agrees", "binomial_p_value"]

SIGMA_LEVEL = float(2.0 * stats.norm.sf(3.0))
"""Two-sided tail of 3 standard errors of a normal law."""


def binomial_p_value(successes: int, trials: int, p: float) -> float:
    """p-value of the exact two-sided binomial test of ``successes`` / ``trials`` against ``p``;
    NaN without trials or for ``p`` outside [0, 1]; at ``p`` 0 or 1, 1 for the only possible
    count and 0 for any other."""
    if trials < 1 or not (0.0 <= p <= 1.0):
        return math.nan
    if p in (0.0, 1.0):
        return float(int(successes) == round(p * trials))
    return float(stats.binomtest(int(successes), int(trials), float(p)).pvalue)


def agrees(p_value: float) -> bool:
    """Within 3 standard errors (False for NaN)."""
    return bool(p_value >= SIGMA_LEVEL)
