"""The stateful, ROS-free estimator of sigma_c and sigma_m fed with the numbers of messages.

Feed it commands (``add_command(t, v)``: the ``cmd_vel`` stamp [s] and linear tool velocity [m/s]
in the base frame) and measured poses (``add_pose(t, p)``: the ``tool_pose`` stamp [s] and position
[m]) in arrival order, then call :meth:`UncertaintyEstimator.fit`.  It cuts the streams into runs
(:mod:`.runs`), measures the circle crossings (:mod:`.crossings`), fits eq. 4 by least squares
(plain and weighted) and maximum likelihood (:mod:`.fit`) and tests the fitted model at every
circle (:mod:`.gof`).  The reported ``sigma_c``/``sigma_m`` are the maximum-likelihood ones.

Sigma convention (docs/ARCHITECTURE.md): ``sigma_c`` [m] is the per-axis sensor standard deviation
(with quantization q it is the effective one, about ``sqrt(sigma_c^2 + q^2/12)``), ``sigma_m``
[m^(1/2)] the control noise of eq. 1, variance ``sigma_m^2 s`` after path length ``s``.

Bad input (NaN or infinite numbers, wrong shapes) raises ``ValueError`` and stores nothing; a fit
that cannot be made (no messages, runs too short for the first circle, too few samples) raises
:class:`EstimationError` (a ``ValueError``) with the reason, and :attr:`estimate` keeps the
previous estimate.  The samples can be saved to and restored from a state file (``.npz``).

Memory stays bounded on an endless stream: whenever the poses held have doubled (and number at
least ``compact_min``) the ones no run can use any more are dropped (:func:`.runs.usable_poses`:
idle stretches outside every stationary window, motions already rejected for their direction or
missing stationary measurements, all but one pose of runs shorter than the first circle; the last
``POSE_TAIL`` s are always kept).  The runs, rejections
and estimates are those of every pose; ``n_poses`` counts every pose received.  A later change of
``stationary_window`` or ``settle_time`` acts on the poses still held.
"""
from __future__ import annotations

import math
import os
import tempfile
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from puma_uncertainty.estimation.crossings import INCH, CrossingData, circle_crossings
from puma_uncertainty.estimation.fit import FitResult, distance_stats, least_squares, maximum_likelihood
from puma_uncertainty.estimation.gof import GoodnessOfFit, goodness_of_fit
from puma_uncertainty.estimation.runs import RunSet, SegmentationConfig, cut_runs, usable_poses

STATE_VERSION = 1
POSE_TAIL = 10.0
"""[s] The latest poses always held: commands for them may still be on their way."""
COMPACT_MIN = 8192
"""Poses held before the first compaction (256 kB)."""


class EstimationError(ValueError):
    """A fit could not be made from the samples held (the reason is the message)."""


@dataclass(frozen=True)
class EstimatorConfig:
    """Estimation settings (SI units)."""

    circle_spacing: float = INCH
    """radius step of the circles [m] (the paper: 1 in)"""
    max_radius: float = 0.0
    """largest circle [m]; 0 = up to the longest run"""
    min_samples: int = 10
    """circles with fewer displacements are left out of the fits and tests"""
    confidence: float = 0.9
    """chi-square test: reject at a distance when its confidence level exceeds this"""
    interval_level: float = 0.95
    """level of the reported intervals"""
    ml_interval: str = "profile"
    """'profile' or 'fisher'"""
    chi2_bins: int = 0
    """bins of the chi-square test; 0 = 2 n^(2/5)"""
    command_timeout: float = math.inf
    stationary_window: float = 0.5
    settle_time: float = 0.0
    direction_tolerance: float = 0.01
    plane_normal: tuple[float, float, float] = (0.0, 0.0, 1.0)
    rest_detection: str = "stamps"
    """'stamps' or 'data' (rest and motion onset from the poses, :mod:`.rest`)"""
    stamp_jitter: float = 0.02
    """[s] largest stamp error 'data' allows for"""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.circle_spacing) and self.circle_spacing > 0):
            raise ValueError(f"circle_spacing={self.circle_spacing!r}: must be finite and positive [m]")
        if not (math.isfinite(self.max_radius) and self.max_radius >= 0):
            raise ValueError(f"max_radius={self.max_radius!r}: must be finite and >= 0 (0 = no limit) [m]")
        if self.min_samples < 2:
            raise ValueError(f"min_samples={self.min_samples!r}: must be >= 2")
        for name in ("confidence", "interval_level"):
            value = getattr(self, name)
            if not (0.0 < value < 1.0):
                raise ValueError(f"{name}={value!r}: must lie in (0, 1)")
        if self.ml_interval not in ("profile", "fisher"):
            raise ValueError(f"ml_interval={self.ml_interval!r}: expected 'profile' or 'fisher'")
        if self.chi2_bins < 0 or self.chi2_bins in (1, 2):
            raise ValueError(f"chi2_bins={self.chi2_bins!r}: must be 0 (automatic) or >= 3")
        self.segmentation()  # validates the rest

    def segmentation(self) -> SegmentationConfig:
        return SegmentationConfig(command_timeout=self.command_timeout, direction_tolerance=self.direction_tolerance,
                                  stationary_window=self.stationary_window, settle_time=self.settle_time,
                                  plane_normal=tuple(float(x) for x in self.plane_normal),
                                  rest_detection=self.rest_detection, stamp_jitter=self.stamp_jitter)


@dataclass(frozen=True)
class DistanceEstimate:
    """What one circle contributed: sample statistics, the model's variance and the chi-square test."""

    radius: float
    count: int
    mean: float
    variance: float
    predicted_variance: float
    mean_path_length: float
    chi2: float | None = None
    dof: int | None = None
    p_value: float | None = None
    confidence_level: float | None = None
    verdict: str | None = None
    """'accept', 'reject', or None when not tested (too few displacements)"""


@dataclass(frozen=True)
class Estimate:
    """The result of :meth:`UncertaintyEstimator.fit`."""

    sigma_c: float
    """maximum-likelihood sensor standard deviation [m]"""
    sigma_m: float
    """maximum-likelihood control noise [m^(1/2)]"""
    ml: FitResult
    ols: FitResult
    """the paper's plain least squares on the per-distance variances"""
    wls: FitResult
    """weighted least squares (inverse variance of the sample variances)"""
    level: float
    confidence: float
    model_accepted: bool | None
    """chi-square verdict over distances (accepted at more than half); None when none was tested"""
    n_distances_accepted: int
    n_distances_tested: int
    distances: list[DistanceEstimate]
    n_runs: int
    n_rejected_runs: int
    n_crossings: int
    n_commands: int
    n_poses: int
    n_invalid: int
    """inputs refused (NaN, inf, wrong shape) since the last reset"""
    rejected_reasons: dict[str, int] = field(default_factory=dict)

    @property
    def sigma_c_interval(self) -> tuple[float, float]:
        return self.ml.sigma_c_interval

    @property
    def sigma_m_interval(self) -> tuple[float, float]:
        return self.ml.sigma_m_interval

    def to_dict(self) -> dict:
        """Plain JSON-able dictionary (tuples become lists)."""
        return {"sigma_c": self.sigma_c, "sigma_m": self.sigma_m, "level": self.level,
                "ml": self.ml.to_dict(), "ols": self.ols.to_dict(), "wls": self.wls.to_dict(),
                "confidence": self.confidence, "model_accepted": self.model_accepted,
                "n_distances_accepted": self.n_distances_accepted, "n_distances_tested": self.n_distances_tested,
                "distances": [asdict(d) for d in self.distances],
                "n_runs": self.n_runs, "n_rejected_runs": self.n_rejected_runs, "n_crossings": self.n_crossings,
                "n_commands": self.n_commands, "n_poses": self.n_poses, "n_invalid": self.n_invalid,
                "rejected_reasons": dict(self.rejected_reasons)}

    def summary(self) -> str:
        lo_c, hi_c = self.ml.sigma_c_interval
        lo_m, hi_m = self.ml.sigma_m_interval
        verdict = {True: "accepted", False: "rejected", None: "not tested"}[self.model_accepted]
        return (f"sigma_c={self.sigma_c:.4g} m [{lo_c:.4g}, {hi_c:.4g}], sigma_m={self.sigma_m:.4g} m^0.5 "
                f"[{lo_m:.4g}, {hi_m:.4g}] ({self.level:g} ML intervals) from {self.n_runs} runs, "
                f"{self.n_crossings} crossings; chi-square: model {verdict}, accepted at "
                f"{self.n_distances_accepted}/{self.n_distances_tested} distances (confidence {self.confidence:g})")


def _finite_vector(value, name: str) -> np.ndarray:
    v = np.asarray(value, dtype=float).reshape(-1)
    if v.shape != (3,):
        raise ValueError(f"{name}={value!r}: expected 3 numbers")
    if not np.all(np.isfinite(v)):
        raise ValueError(f"{name}={v.tolist()!r}: must be finite (NaN or inf refused)")
    return v


def _finite_time(t, name: str) -> float:
    t = float(t)
    if not math.isfinite(t):
        raise ValueError(f"{name} time={t!r}: must be finite")
    return t


class UncertaintyEstimator:
    """Collects commands and measured poses; :meth:`fit` estimates sigma_c and sigma_m (module docstring)."""

    def __init__(self, config: EstimatorConfig | None = None, compact_min: int = COMPACT_MIN) -> None:
        self.config = config or EstimatorConfig()
        self._compact_min = int(compact_min)
        self._compact_at = self._compact_min
        self._n_poses = 0
        # (t, x, y, z) rows in arrival order, 32 bytes each (a list of tuples took ~160: ~100 MB for
        # a 10-minute 1 kHz pose stream)
        self._commands = _Rows()
        self._poses = _Rows()
        self.n_invalid = 0
        self.estimate: Estimate | None = None

    # ------------------------------------------------------------------ input
    @property
    def n_commands(self) -> int:
        return len(self._commands)

    @property
    def n_poses(self) -> int:
        """Poses received (accepted), whether still held or dropped as unusable."""
        return self._n_poses

    @property
    def n_poses_held(self) -> int:
        return len(self._poses)

    def add_command(self, t: float, velocity) -> None:
        """A commanded linear tool velocity [m/s] taking effect at ``t`` [s]."""
        try:
            row = (_finite_time(t, "command"), *_finite_vector(velocity, "command velocity"))
        except (ValueError, TypeError) as error:
            self.n_invalid += 1
            raise ValueError(str(error)) from None
        self._commands.append(row)

    def add_pose(self, t: float, position) -> None:
        """A measured tool position [m] at ``t`` [s]."""
        try:
            row = (_finite_time(t, "pose"), *_finite_vector(position, "pose position"))
        except (ValueError, TypeError) as error:
            self.n_invalid += 1
            raise ValueError(str(error)) from None
        self._poses.append(row)
        self._received(1)

    def add_commands(self, times, velocities) -> None:
        """Many commands at once; all are refused if any is bad."""
        rows = _checked_rows(times, velocities, "commands")
        if rows is None:
            self.n_invalid += 1
            raise ValueError("commands: times and velocities must be finite, velocities of shape (n, 3)")
        self._commands.extend(rows)

    def add_poses(self, times, positions) -> None:
        """Many poses at once; all are refused if any is bad."""
        rows = _checked_rows(times, positions, "poses")
        if rows is None:
            self.n_invalid += 1
            raise ValueError("poses: times and positions must be finite, positions of shape (n, 3)")
        self._poses.extend(rows)
        self._received(rows.shape[0])

    def _received(self, n: int) -> None:
        self._n_poses += n
        if len(self._poses) >= self._compact_at:
            self.compact()

    def compact(self) -> int:
        """Drop the poses no run can use (module docstring); returns how many were dropped."""
        c, p = self._commands.array(), self._poses.array()
        keep = usable_poses(c[:, 0], c[:, 1:], p[:, 0], self.config.segmentation(), tail=POSE_TAIL,
                            min_length=self.config.circle_spacing)
        dropped = int(keep.size - np.count_nonzero(keep))
        if dropped:
            self._poses = _Rows(p[keep])
        self._compact_at = max(2 * len(self._poses), self._compact_min)
        return dropped

    def reset(self) -> None:
        """Forget every sample and the estimate."""
        self._commands.clear()
        self._poses.clear()
        self._n_poses = 0
        self._compact_at = self._compact_min
        self.n_invalid = 0
        self.estimate = None

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(command times, velocities, pose times, positions) in arrival order."""
        c = self._commands.array()
        p = self._poses.array()
        return c[:, 0], c[:, 1:], p[:, 0], p[:, 1:]

    # ------------------------------------------------------------------ fitting
    def runs(self) -> RunSet:
        """The runs cut from the samples held (and the rejected ones with their reasons)."""
        ct, cv, pt, pp = self.arrays()
        return cut_runs(ct, cv, pt, pp, self.config.segmentation())

    def crossing_data(self, runset: RunSet | None = None) -> tuple[CrossingData, int, dict[str, int]]:
        """The crossing displacements of the samples held (or of ``runset``), with the count and
        reasons of rejected runs."""
        cfg = self.config
        if runset is None:
            if not self._commands:
                raise EstimationError("no commands received: nothing to cut into runs")
            if not self._poses:
                raise EstimationError("no poses received: nothing to measure")
            ct, cv, pt, pp = self.arrays()
            runset = cut_runs(ct, cv, pt, pp, cfg.segmentation())
        reasons = Counter(_reason_kind(r.reason) for r in runset.rejected)
        if not runset.runs:
            detail = "; ".join(f"{n} x {k}" for k, n in reasons.items()) or "no motion commanded"
            raise EstimationError(f"no usable run ({detail})")
        try:
            result = circle_crossings(runset.runs, spacing=cfg.circle_spacing, max_radius=cfg.max_radius or None,
                                      normal=cfg.plane_normal)
        except ValueError as error:
            raise EstimationError(str(error)) from None
        reasons.update(_reason_kind(r) for _, r in result.rejected)
        return result.data, len(runset.rejected) + len(result.rejected), dict(reasons)

    def fit(self) -> Estimate:
        """Fit the samples held; on failure raise :class:`EstimationError` and keep the previous estimate."""
        try:
            estimate = self._fit()
        except EstimationError:
            raise
        except (ValueError, np.linalg.LinAlgError) as error:
            raise EstimationError(str(error)) from None
        self.estimate = estimate
        return estimate

    def fit_runs(self, runset: RunSet, n_commands: int = 0, n_poses: int = 0) -> Estimate:
        """Fit runs cut elsewhere (e.g. merged from several simulators, :mod:`.merge`), in their order."""
        try:
            return self._fit(runset, n_commands, n_poses)
        except EstimationError:
            raise
        except (ValueError, np.linalg.LinAlgError) as error:
            raise EstimationError(str(error)) from None

    def _fit(self, runset: RunSet | None = None, n_commands: int | None = None,
             n_poses: int | None = None) -> Estimate:
        cfg = self.config
        data, n_rejected, reasons = self.crossing_data(runset)
        keep = data.counts >= cfg.min_samples
        if int(keep.sum()) < 2:
            raise EstimationError(f"too few samples: need at least 2 circles with {cfg.min_samples} or more "
                                  f"displacements, have {data.counts.tolist()} at radii "
                                  f"{np.round(data.radii, 4).tolist()} m from {data.n_runs} runs")
        data = data.select_radii(keep)
        ols = least_squares(data, weighted=False, level=cfg.interval_level)
        wls = least_squares(data, weighted=True, level=cfg.interval_level)
        ml = maximum_likelihood(data, level=cfg.interval_level, interval=cfg.ml_interval)
        gof: GoodnessOfFit | None
        try:
            gof = goodness_of_fit(data, ml.sigma_c, ml.sigma_m, confidence=cfg.confidence,
                                  bins=cfg.chi2_bins or None, min_count=cfg.min_samples)
        except ValueError:
            gof = None
        tests = {round(t.radius, 12): t for t in (gof.tests if gof else [])}
        distances = []
        for d in distance_stats(data):
            t = tests.get(round(d.radius, 12))
            predicted = float(ml.predicted_variance(d.mean_path_length, d.mean_sensor_factor))
            distances.append(DistanceEstimate(
                radius=d.radius, count=d.count, mean=d.mean, variance=d.variance, predicted_variance=predicted,
                mean_path_length=d.mean_path_length, chi2=t.chi2 if t else None, dof=t.dof if t else None,
                p_value=t.p_value if t else None, confidence_level=t.confidence_level if t else None,
                verdict=t.verdict if t else None))
        return Estimate(sigma_c=ml.sigma_c, sigma_m=ml.sigma_m, ml=ml, ols=ols, wls=wls, level=cfg.interval_level,
                        confidence=cfg.confidence, model_accepted=gof.accepted if gof else None,
                        n_distances_accepted=gof.n_accepted if gof else 0,
                        n_distances_tested=len(gof.tests) if gof else 0, distances=distances,
                        n_runs=data.n_runs, n_rejected_runs=n_rejected, n_crossings=int(data.counts.sum()),
                        n_commands=self.n_commands if n_commands is None else n_commands,
                        n_poses=self.n_poses if n_poses is None else n_poses, n_invalid=self.n_invalid,
                        rejected_reasons=reasons)

    # ------------------------------------------------------------------ persistence
    def save_state(self, path: str | os.PathLike) -> None:
        """Write the samples to ``path`` (.npz) atomically: a crash never leaves half a file."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        c = self._commands.array()
        p = self._poses.array()
        fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
        try:
            with os.fdopen(fd, "wb") as f:
                np.savez_compressed(f, version=np.array(STATE_VERSION), commands=c, poses=p,
                                    n_invalid=np.array(self.n_invalid), n_poses=np.array(self._n_poses))
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise

    def load_state(self, path: str | os.PathLike) -> None:
        """Replace the samples with those saved in ``path`` (FileNotFoundError / ValueError when unusable)."""
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"state file {str(path)!r} not found")
        try:
            with np.load(path, allow_pickle=False) as z:
                version = int(z["version"])
                c, p, n_invalid = z["commands"], z["poses"], int(z["n_invalid"])
                n_poses = int(z["n_poses"]) if "n_poses" in z.files else p.shape[0]  # older files held all
        except Exception as error:  # a corrupt or foreign file: say so, never crash the caller
            raise ValueError(f"state file {str(path)!r} is not an estimator state: {error}") from None
        if version != STATE_VERSION or c.ndim != 2 or c.shape[1] != 4 or p.ndim != 2 or p.shape[1] != 4:
            raise ValueError(f"state file {str(path)!r}: unsupported version {version} or layout")
        if not (np.all(np.isfinite(c)) and np.all(np.isfinite(p))):
            raise ValueError(f"state file {str(path)!r}: holds non-finite samples")
        self._commands = _Rows(c)
        self._poses = _Rows(p)
        self._n_poses = max(n_poses, p.shape[0])
        self._compact_at = max(2 * p.shape[0], self._compact_min)
        self.n_invalid = n_invalid


class _Rows:
    """A growable float64 array of (t, x, y, z) rows (amortised O(1) append, 32 bytes a row)."""

    def __init__(self, rows: np.ndarray | None = None) -> None:
        rows = np.empty((0, 4)) if rows is None else np.asarray(rows, dtype=float).reshape(-1, 4)
        self._data = np.array(rows, dtype=float)  # a copy, owned
        self._n = rows.shape[0]

    def __len__(self) -> int:
        return self._n

    def _reserve(self, n: int) -> None:
        if n > self._data.shape[0]:
            grown = np.empty((max(n, 2 * self._data.shape[0], 64), 4))
            grown[:self._n] = self._data[:self._n]
            self._data = grown

    def append(self, row) -> None:
        self._reserve(self._n + 1)
        self._data[self._n] = row
        self._n += 1

    def extend(self, rows: np.ndarray) -> None:
        self._reserve(self._n + rows.shape[0])
        self._data[self._n:self._n + rows.shape[0]] = rows
        self._n += rows.shape[0]

    def clear(self) -> None:
        self._data, self._n = np.empty((0, 4)), 0

    def array(self) -> np.ndarray:
        """A copy of the rows held, (n, 4)."""
        return self._data[:self._n].copy()


def _checked_rows(times, vectors, name: str) -> np.ndarray | None:
    try:
        t = np.asarray(times, dtype=float).reshape(-1)
        v = np.asarray(vectors, dtype=float).reshape(-1, 3) if np.size(vectors) else np.empty((0, 3))
    except (ValueError, TypeError):
        return None
    if v.shape[0] != t.size or not (np.all(np.isfinite(t)) and np.all(np.isfinite(v))):
        return None
    return np.column_stack([t, v])


def _reason_kind(reason: str) -> str:
    """A short key for counting rejection reasons (the text up to the first number-free phrase)."""
    for key in ("too short for the first circle", "stationary measurements", "no measurements during",
                "not in the measurement plane", "too sparse", "crossed no circle", "not finished",
                "no rest before the run", "motion onset not found"):
        if key in reason:
            return key
    return reason
