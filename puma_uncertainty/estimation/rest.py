"""Rest and motion found from the measured positions, not from the stamps alone (``rest_detection='data'``).

A robot's stamps jitter (10 ms is normal for a driver), poses drop and commands arrive late: cut by
the stamps alone, a pose taken while moving can land in the stationary window (the start point
moves) and a late command stamp counts the first moving poses as rest.  Here, per run:

1. The sensor's per-axis standard deviation ``sigma`` is estimated once from every window's poses
   stamped at least ``stamp_jitter`` before the command (:func:`sensor_sigma`: median over windows
   of the median absolute deviation, robust to a few poses of another place).
2. Rest: of the poses stamped in the window up to ``stamp_jitter`` past the (corrected) motion
   onset, those within ``REST_RADIUS`` sigma of the window's median and less than ``ONSET_SIGMAS``
   sigma along the commanded direction.  Their mean is the start point.
3. Motion onset: the moving poses stamped well inside the commanded motion give, through the
   commanded path length, the time lag between the command's stamp and the motion the poses show
   (their mean; stamp jitter averages out).  The run's path lengths are the command's, shifted by it.

Rules that reject a run (counted under their keys in the estimate's ``rejected_reasons``):
``no rest before the run`` and ``motion onset not found`` (no moving pose, or a lag beyond the
stationary window).  With exact stamps the runs are the stamp rule's up to the noise of the lag.
"""
from __future__ import annotations

import numpy as np

REST_RADIUS = 4.6
"""[sigma] A rest pose lies this close to its window's median in 3-D (chi-square, 3 dof, 1 - 1e-4)."""
ONSET_SIGMAS = 3.0
"""[sigma] ... and moved less than this along the commanded direction (one-sided 0.13 %)."""
SIGMA_FLOOR = 1e-12
"""[m] Noise-free data: rest poses coincide, the thresholds must not be zero."""


def sensor_sigma(windows: list[np.ndarray]) -> float:
    """Per-axis sensor standard deviation from rest windows ((n_i, 3) arrays of positions)."""
    mads, stds = [], []
    for x in windows:
        if x.shape[0] >= 3:
            mads.append(float(np.median(np.median(np.abs(x - np.median(x, axis=0)), axis=0))) * 1.4826)
            stds.append(float(np.median(x.std(axis=0, ddof=1))))
    if not mads:
        return SIGMA_FLOOR
    sigma = float(np.median(mads))
    return max(sigma if sigma > 0 else float(np.median(stds)), SIGMA_FLOOR)  # quantized data: MAD may be 0


def onset_lag(times: np.ndarray, positions: np.ndarray, origin: np.ndarray, direction: np.ndarray,
              knots_t: np.ndarray, knots_s: np.ndarray) -> float | None:
    """Mean delay [s] of the poses' progress along ``direction`` behind the commanded path length."""
    s = (positions - origin) @ direction
    inside = (s > 0) & (s < knots_s[-1])
    if not inside.any():
        return None
    return float(np.mean(times[inside] - np.interp(s[inside], knots_s, knots_t)))


def split_run(times: np.ndarray, positions: np.ndarray, window_start: float, t0: float, t1: float,
              direction: np.ndarray, knots_t: np.ndarray, knots_s: np.ndarray, sigma: float, jitter: float,
              max_lag: float, min_rest: int) -> tuple[np.ndarray, np.ndarray, float] | str:
    """(rest mask, moving mask, lag) over ``times`` (sorted, every pose a run may read), or the reason.

    ``knots_t``/``knots_s``: the commanded path length against time from ``t0`` (module docstring).
    """
    window = (times >= window_start) & (times <= t0 + max_lag + jitter)
    clean = window & (times <= t0 - jitter)
    base = positions[clean] if clean.any() else positions[window & (times <= t0 + jitter)]
    if base.shape[0] == 0:
        return "no rest before the run: no pose in the stationary window"
    median = np.median(base, axis=0)
    inner = (times >= t0 + jitter) & (times <= t1 - jitter)
    lag = onset_lag(times[inner], positions[inner], median, direction, knots_t, knots_s)
    if lag is None or abs(lag) > max_lag:
        return "motion onset not found: " + ("no moving pose" if lag is None else f"lag {lag:.3g} s")
    offset = positions - median
    along = offset @ direction
    at_rest = (np.linalg.norm(offset, axis=1) <= REST_RADIUS * sigma) & (along < ONSET_SIGMAS * sigma)
    rest = window & (times <= t0 + lag + jitter) & at_rest
    if int(rest.sum()) < min_rest:
        return (f"no rest before the run: {int(rest.sum())} of {int(window.sum())} window poses within "
                f"{REST_RADIUS} sigma ({sigma:.3g} m) of their median")
    moving = (times > t0 + lag - jitter) & (times <= t1 + lag + 1e-6) & ~rest
    return rest, moving, lag

