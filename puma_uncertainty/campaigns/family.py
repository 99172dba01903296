"""A campaign's rows tested as one family (issue 23): Holm's step-down over exact binomial tests.

Each row's exact two-sided binomial p-value (:func:`~puma_uncertainty.protocols.agreement.binomial_p_value`,
the count against the prediction) is one hypothesis "this cell's rate is its prediction".  Holm's
procedure controls the probability of rejecting any true one at ``alpha`` whatever their
dependence: sort the m p-values, p_(1) <= ... <= p_(m); the adjusted p_(i) is
max_{j <= i} min(1, (m - j + 1) p_(j)), and a row is rejected when its adjusted p-value is at most
``alpha``.  The family passes when no row is rejected.  Beside it, each row's absolute error
against :data:`ERROR_TOLERANCE` (the issue's 0.03) and the largest |z| of the family.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["ERROR_TOLERANCE", "FAMILY_ALPHA", "family_summary", "holm_adjusted"]

FAMILY_ALPHA = 0.05
"""Family-wise error rate of the Holm test."""
ERROR_TOLERANCE = 0.03
"""Largest |measured - predicted| a row may have (issue 23)."""


def holm_adjusted(p_values: Sequence[float]) -> np.ndarray:
    """Holm's adjusted p-values, in the order given (module docstring); NaN stays NaN and is not
    counted among the m hypotheses."""
    p = np.asarray(p_values, dtype=float)
    if p.ndim != 1:
        raise ValueError(f"p_values: expected a flat sequence, got shape {p.shape}")
    finite = ~np.isnan(p)
    if np.any((p[finite] < 0.0) | (p[finite] > 1.0)):
        raise ValueError(f"p_values: must lie in [0, 1], got {p[finite].tolist()}")
    out = np.full(p.shape, math.nan)
    index = np.flatnonzero(finite)
    m = index.size
    if m == 0:
        return out
    order = index[np.argsort(p[index], kind="stable")]
    scaled = np.minimum(1.0, (m - np.arange(m)) * p[order])
    out[order] = np.maximum.accumulate(scaled)
    return out


def family_summary(rows: Sequence[dict[str, Any]], alpha: float = FAMILY_ALPHA,
                   tolerance: float = ERROR_TOLERANCE) -> dict[str, Any]:
    """The family's verdicts from rows with ``holm_p_value``, ``abs_error``, ``z`` (:func:`.report.rows`)."""
    rejected = [i for i, r in enumerate(rows) if r["holm_p_value"] <= alpha]
    return {"test": "Holm step-down over exact two-sided binomial tests", "alpha": alpha, "rows": len(rows),
            "rejected": rejected, "passes": not rejected,
            "smallest_holm_p_value": min((r["holm_p_value"] for r in rows), default=math.nan),
            "error_tolerance": tolerance, "within_error": sum(bool(r["within_error"]) for r in rows),
            "largest_abs_error": max((r["abs_error"] for r in rows), default=math.nan),
            "largest_abs_z": max((abs(r["z"]) for r in rows), default=math.nan)}
