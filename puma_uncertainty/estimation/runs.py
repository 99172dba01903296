"""Cutting streams of commanded tool velocities and measured tool positions into straight-line runs.

Inputs are plain numbers (ROS-free): commands ``(t, v)`` with ``t`` the time a command takes effect
[s] (the ``header.stamp`` of a ``cmd_vel``) and ``v`` the commanded linear tool velocity in the base
frame [m/s]; poses ``(t, p)`` with ``p`` the *measured* tool position [m].

The command timing follows the simulation's contract (docs/ARCHITECTURE.md): a command is in force
from its stamp until the next command's stamp, or until ``command_timeout`` after its own stamp,
whichever comes first; then the arm holds still.  A *run* is a maximal stretch of contiguous non-zero
commands that all point the same way (within ``direction_tolerance``).  Its start point is the mean
of the stationary measurements taken in ``stationary_window`` before it starts (after the previous
motion has ended and ``settle_time`` has passed): averaging N samples shrinks the start point's own
sensor error to a variance ``sigma_c^2 / N`` per axis (see :mod:`.crossings` for what that does to
eq. 4).

With ``rest_detection='data'`` the poses decide which of them are at rest and when the motion began
(:mod:`.rest`), so stamp jitter, drops and late commands do not move the start points.

Streams may restart their clock (a simulation reset without ``keep_time``): each stream is split into
*epochs* where its time falls back by more than ``epoch_backstep``, and command epoch k is paired with
pose epoch k.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from puma_uncertainty.estimation.rest import sensor_sigma, split_run

DEFAULT_PLANE_NORMAL = (0.0, 0.0, 1.0)

STAMP_TOLERANCE = 1e-6
"""[s] Samples this close to a window boundary count as on it.  Stamps are integer nanoseconds and
times computed in floating point (``t0 - stationary_window``, ``k * dt``) are off by ulps: without
it a sample lying on a boundary would fall on either side depending on rounding of a nanosecond or
less (the live node and a bag of the same messages, or a stamp writer that rounds differently, would
then cut different runs).  Far below any pose period (1 ms at 1 kHz)."""


@dataclass(frozen=True)
class SegmentationConfig:
    """How streams are cut into runs (all times in s, lengths in m, angles in rad)."""

    command_timeout: float = math.inf
    """A command stops acting this long after its stamp unless replaced (the sim's cmd_vel_timeout)."""
    direction_tolerance: float = 0.01
    """Contiguous commands whose directions differ by less than this belong to the same run."""
    min_speed: float = 1e-9
    """Commands slower than this [m/s] count as 'hold still'."""
    stationary_window: float = 0.5
    """Length of the window before a run whose measurements are averaged into its start point."""
    settle_time: float = 0.0
    """Measurements closer than this after the previous motion's end are not used as stationary."""
    min_stationary: int = 1
    """A run needs at least this many stationary measurements before it."""
    plane_normal: tuple[float, float, float] = DEFAULT_PLANE_NORMAL
    """Normal of the measurement plane (the paper's mouse pad: horizontal)."""
    plane_tolerance: float = 0.05
    """A run whose unit direction has a component larger than this along the normal is rejected."""
    epoch_backstep: float = 1.0
    """A stream's time falling back by more than this [s] is a clock restart (a new epoch)."""
    rest_detection: str = "stamps"
    """'stamps': rest before ``t0``, motion after, by the stamps; 'data': from the poses (:mod:`.rest`)."""
    stamp_jitter: float = 0.02
    """[s] Largest stamp error 'data' allows for (poses this close to an onset are told apart by position)."""

    def __post_init__(self) -> None:
        for name in ("direction_tolerance", "min_speed", "stationary_window", "plane_tolerance", "epoch_backstep"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name}={value!r}: must be finite and positive")
        if not (self.command_timeout > 0):  # inf allowed
            raise ValueError(f"command_timeout={self.command_timeout!r}: must be positive (inf = none)")
        for name in ("settle_time", "stamp_jitter"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise ValueError(f"{name}={getattr(self, name)!r}: must be finite and >= 0")
        if self.rest_detection not in ("stamps", "data"):
            raise ValueError(f"rest_detection={self.rest_detection!r}: expected 'stamps' or 'data'")
        if self.min_stationary < 1:
            raise ValueError(f"min_stationary={self.min_stationary!r}: must be >= 1")
        n = np.asarray(self.plane_normal, dtype=float)
        if n.shape != (3,) or not np.all(np.isfinite(n)) or np.linalg.norm(n) < 1e-12:
            raise ValueError(f"plane_normal={self.plane_normal!r}: must be a finite non-zero 3-vector")

    @property
    def normal(self) -> np.ndarray:
        n = np.asarray(self.plane_normal, dtype=float)
        return n / np.linalg.norm(n)


@dataclass(frozen=True)
class Run:
    """One straight-line run: its command and the measurements taken while it moved."""

    epoch: int
    t_start: float
    t_end: float
    direction: np.ndarray
    """unit commanded direction (3,)"""
    length: float
    """commanded path length [m]"""
    origin: np.ndarray
    """start point: mean of the stationary measurements (3,)"""
    n_stationary: int
    times: np.ndarray
    """times of the measurements during the run (k,)"""
    positions: np.ndarray
    """measured positions during the run (k, 3)"""
    path_length: np.ndarray
    """commanded path length at ``times`` (k,)"""
    stationary: np.ndarray = field(repr=False, default_factory=lambda: np.empty((0, 3)))
    """the stationary measurements averaged into ``origin`` (N, 3)"""


@dataclass(frozen=True)
class RejectedRun:
    epoch: int
    t_start: float
    reason: str


@dataclass(frozen=True)
class RunSet:
    runs: list[Run]
    rejected: list[RejectedRun]


def _as_times(t: np.ndarray, name: str) -> np.ndarray:
    t = np.asarray(t, dtype=float).reshape(-1)
    if not np.all(np.isfinite(t)):
        raise ValueError(f"{name}: times must be finite")
    return t


def _as_vectors(x: np.ndarray, n: int, name: str) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    if x.size == 0:
        return np.empty((0, 3))
    if x.shape != (n, 3):
        raise ValueError(f"{name}: expected shape ({n}, 3), got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError(f"{name}: values must be finite (no NaN or inf)")
    return x


def epochs(t: np.ndarray, backstep: float = 1.0) -> np.ndarray:
    """Epoch index of each sample of a stream in arrival order.

    A new epoch starts where the time falls more than ``backstep`` [s] below the latest time of the
    current epoch (a clock restart); smaller reorderings stay in their epoch and are sorted there.
    """
    t = np.asarray(t, dtype=float)
    out = np.zeros(t.size, dtype=int)
    # Up to the first sample below the running maximum minus backstep there is one epoch (the
    # usual case, then the whole stream): the loop starts there.
    below = np.flatnonzero(t < np.maximum.accumulate(t) - backstep) if t.size else np.empty(0, dtype=int)
    if below.size == 0:
        return out
    start = int(below[0])
    epoch, latest = 0, float(np.max(t[:start])) if start else -math.inf
    for i, x in enumerate(t[start:].tolist(), start):
        if x < latest - backstep:
            epoch, latest = epoch + 1, x
        latest = max(latest, x)
        out[i] = epoch
    return out


@dataclass(frozen=True)
class _Segment:
    t0: float
    t1: float
    velocity: np.ndarray


def _norm3(v: np.ndarray) -> float:
    """``np.linalg.norm`` of a 3-vector, bit for bit (it is ``sqrt(v.dot(v))``), without its overhead."""
    return math.sqrt(float(v.dot(v)))


def _motion_segments(t: np.ndarray, v: np.ndarray, cfg: SegmentationConfig) -> list[_Segment]:
    """Non-zero command intervals, time-ordered (one epoch)."""
    order = np.argsort(t, kind="stable")
    t, v = t[order], v[order]
    # Same stamp twice: the later arrival wins.
    keep = np.ones(t.size, dtype=bool)
    keep[:-1] = t[1:] != t[:-1]
    t, v = t[keep], v[keep]
    t1 = t + cfg.command_timeout
    t1[:-1] = np.minimum(t1[:-1], t[1:])
    # vectorised: only a comparison depends on these norms, the numbers use _norm3
    moving = (t1 > t) & (np.sqrt(np.einsum("ij,ij->i", v, v)) > cfg.min_speed)
    return [_Segment(float(a), float(b), c) for a, b, c in zip(t[moving], t1[moving], v[moving])]


def _group(segments: list[_Segment], cfg: SegmentationConfig) -> list[list[_Segment]]:
    """Contiguous segments within ``direction_tolerance`` of the previous one's direction."""
    if not segments:
        return []
    t0 = np.array([s.t0 for s in segments])
    t1 = np.array([s.t1 for s in segments])
    v = np.array([s.velocity for s in segments])
    n = np.sqrt(np.einsum("ij,ij->i", v, v))
    cos = np.einsum("ij,ij->i", v[1:], v[:-1]) / (n[1:] * n[:-1])
    joined = (np.abs(t0[1:] - t1[:-1]) <= 1e-9) & (np.arccos(np.clip(cos, -1.0, 1.0)) < cfg.direction_tolerance)
    starts = [0, *(np.flatnonzero(~joined) + 1).tolist(), len(segments)]
    return [segments[a:b] for a, b in zip(starts[:-1], starts[1:])]


def _knots(group: list[_Segment]) -> tuple[np.ndarray, np.ndarray]:
    """Commanded path length (piecewise linear in time) at the segments' ends: (times, lengths)."""
    knots_t = [group[0].t0]
    knots_s = [0.0]
    for seg in group:
        knots_t.append(seg.t1)
        knots_s.append(knots_s[-1] + _norm3(seg.velocity) * (seg.t1 - seg.t0))
    return np.array(knots_t), np.array(knots_s)


def _path_length(group: list[_Segment], times: np.ndarray) -> np.ndarray:
    """Commanded path length at ``times``."""
    return np.interp(times, *_knots(group))


@dataclass(frozen=True)
class _Window:
    """One motion group of an epoch and the pose windows cut_runs reads for it."""

    group: list[_Segment]
    t0: float
    t1: float
    window_start: float
    direction: np.ndarray | None   # None: the motion is not over yet (t1 infinite)
    length: float
    in_plane: bool


def _windows(ct: np.ndarray, cv: np.ndarray, cfg: SegmentationConfig, normal: np.ndarray) -> list[_Window]:
    """The motion groups of one epoch's commands, in time order, with their stationary windows."""
    out: list[_Window] = []
    previous_end = -math.inf
    for group in _group(_motion_segments(ct, cv, cfg), cfg):
        t0, t1 = group[0].t0, group[-1].t1
        window_start = max(previous_end + cfg.settle_time, t0 - cfg.stationary_window)
        if not math.isfinite(t1):
            out.append(_Window(group, t0, t1, window_start, None, math.inf, True))
            continue
        # sequential sums (np.add.accumulate), in the segments' order: the numbers of a Python sum
        dt = np.array([s.t1 - s.t0 for s in group])
        displacement = np.add.accumulate(dt[:, None] * np.array([s.velocity for s in group]), axis=0)[-1]
        length = float(np.add.accumulate(np.array([_norm3(s.velocity) for s in group]) * dt)[-1])
        direction = displacement / _norm3(displacement)
        previous_end = t1
        out.append(_Window(group, t0, t1, window_start, direction, length,
                           abs(float(direction @ normal)) <= cfg.plane_tolerance))
    return out


def _indices(et: np.ndarray, w: _Window, cfg: SegmentationConfig) -> tuple[int, int, int]:
    """(first stationary, first moving, past the last moving) index of a window in sorted times.

    With rest_detection 'data' the last is past every pose the run may read (an onset lag up to
    the stationary window, plus the stamp jitter)."""
    # Boundaries widened by STAMP_TOLERANCE: a sample on one is in, whatever its rounding.
    late = cfg.stationary_window + cfg.stamp_jitter if cfg.rest_detection == "data" else 0.0
    i0 = int(np.searchsorted(et, w.window_start - STAMP_TOLERANCE, side="left"))
    i1 = int(np.searchsorted(et, w.t0 + STAMP_TOLERANCE, side="right"))
    i2 = (int(np.searchsorted(et, w.t1 + late + STAMP_TOLERANCE, side="right")) if math.isfinite(w.t1)
          else et.size)
    return i0, i1, i2


def _sensor_sigma(epoch_data: list[tuple[np.ndarray, np.ndarray, list[_Window]]], jitter: float) -> float:
    """The sensor's sigma from every finished window's poses stamped ``jitter`` before its command."""
    windows = []
    for et, ep_, ws in epoch_data:
        for w in ws:
            if w.direction is not None:
                lo, hi = np.searchsorted(et, [w.window_start - STAMP_TOLERANCE, w.t0 - jitter + STAMP_TOLERANCE])
                windows.append(ep_[lo:hi])
    return sensor_sigma(windows)


def _data_run(epoch: int, et: np.ndarray, ep_: np.ndarray, w: _Window, i0: int, i2: int, sigma: float,
              cfg: SegmentationConfig) -> Run | RejectedRun:
    """The run of window ``w`` with rest and onset from the poses (:mod:`.rest`)."""
    knots_t, knots_s = _knots(w.group)
    t, x = et[i0:i2], ep_[i0:i2]
    out = split_run(t, x, w.window_start, w.t0, w.t1, w.direction, knots_t, knots_s, sigma, cfg.stamp_jitter,
                    cfg.stationary_window, cfg.min_stationary)
    if isinstance(out, str):
        return RejectedRun(epoch, w.t0, out)
    rest, moving, lag = out
    if not moving.any():
        return RejectedRun(epoch, w.t0, "no measurements during the run")
    times, still = t[moving], x[rest]
    return Run(epoch=epoch, t_start=w.t0 + lag, t_end=w.t1 + lag, direction=w.direction, length=w.length,
               origin=still.mean(axis=0), n_stationary=still.shape[0], times=times, positions=x[moving],
               path_length=np.interp(times - lag, knots_t, knots_s), stationary=still)


def cut_runs(command_times: np.ndarray, command_velocities: np.ndarray,
             pose_times: np.ndarray, pose_positions: np.ndarray,
             config: SegmentationConfig | None = None) -> RunSet:
    """Cut the two streams (each in arrival order) into straight-line runs.

    Returns the runs found and the rejected ones with their reasons (no stationary
    measurements before the run, no measurements during it, direction out of the plane).
    """
    cfg = config or SegmentationConfig()
    ct = _as_times(command_times, "command_times")
    cv = _as_vectors(command_velocities, ct.size, "command_velocities")
    pt = _as_times(pose_times, "pose_times")
    pp = _as_vectors(pose_positions, pt.size, "pose_positions")
    cep, pep = epochs(ct, cfg.epoch_backstep), epochs(pt, cfg.epoch_backstep)
    normal = cfg.normal
    runs: list[Run] = []
    rejected: list[RejectedRun] = []
    epoch_data = []
    for epoch in range(int(cep.max()) + 1 if ct.size else 0):
        pm = pep == epoch
        et, ep_ = pt[pm], pp[pm]
        order = np.argsort(et, kind="stable")
        epoch_data.append((et[order], ep_[order], _windows(ct[cep == epoch], cv[cep == epoch], cfg, normal)))
    sigma = _sensor_sigma(epoch_data, cfg.stamp_jitter) if cfg.rest_detection == "data" else 0.0
    for epoch, (et, ep_, windows) in enumerate(epoch_data):
        for w in windows:
            if w.direction is None:
                # the last command has no successor and no timeout: the motion is not over yet
                rejected.append(RejectedRun(epoch, w.t0, "run not finished (no stop command yet)"))
                continue
            if not w.in_plane:
                rejected.append(RejectedRun(epoch, w.t0, f"direction {np.round(w.direction, 3).tolist()} is not in "
                                            f"the measurement plane (normal {normal.tolist()})"))
                continue
            i0, i1, i2 = _indices(et, w, cfg)
            if cfg.rest_detection == "data":
                run = _data_run(epoch, et, ep_, w, i0, i2, sigma, cfg)
                (runs if isinstance(run, Run) else rejected).append(run)
                continue
            n_still = i1 - i0
            if n_still < cfg.min_stationary:
                rejected.append(RejectedRun(epoch, w.t0, f"{n_still} stationary measurements before the run "
                                            f"(need {cfg.min_stationary} in the {cfg.stationary_window} s window)"))
                continue
            if i2 <= i1:
                rejected.append(RejectedRun(epoch, w.t0, "no measurements during the run"))
                continue
            still, moving = slice(i0, i1), slice(i1, i2)
            times = et[moving]
            runs.append(Run(epoch=epoch, t_start=w.t0, t_end=w.t1, direction=w.direction, length=w.length,
                            origin=ep_[still].mean(axis=0), n_stationary=n_still, times=times,
                            positions=ep_[moving], path_length=_path_length(w.group, times),
                            stationary=ep_[still]))
    return RunSet(runs=runs, rejected=rejected)


def usable_poses(command_times: np.ndarray, command_velocities: np.ndarray, pose_times: np.ndarray,
                 config: SegmentationConfig | None = None, tail: float = 10.0, min_length: float = 0.0) -> np.ndarray:
    """Which poses (arrival order) :func:`cut_runs` may still read: a mask to drop the others with.

    Kept: every stationary window; the poses during a motion unless its run is already rejected
    for its direction or its stationary measurements (its reason does not depend on them), only
    the first of them when the run's commanded length is below ``min_length`` (the first circle:
    it is rejected as too short whatever its poses); an unfinished motion's; the first and the
    latest pose of each epoch (so the epochs stay the same); and the last ``tail`` [s] of the last
    epoch, for runs whose commands have not come yet.  The kept poses give the same runs (but the
    short ones' poses) and the same rejections as all of them.
    """
    cfg = config or SegmentationConfig()
    ct = _as_times(command_times, "command_times")
    cv = _as_vectors(command_velocities, ct.size, "command_velocities")
    pt = _as_times(pose_times, "pose_times")
    keep = np.zeros(pt.size, dtype=bool)
    if pt.size == 0:
        return keep
    cep, pep = epochs(ct, cfg.epoch_backstep), epochs(pt, cfg.epoch_backstep)
    last = int(pep.max())
    for epoch in range(last + 1):
        index = np.flatnonzero(pep == epoch)
        order = np.argsort(pt[index], kind="stable")
        et, sorted_index = pt[index][order], index[order]
        mark = np.zeros(et.size, dtype=bool)
        mark[0] = mark[-1] = True  # the first and the latest of the epoch (its bounds)
        keep[index[0]] = True      # the first to arrive: where the epoch starts
        if epoch == last:
            mark[et >= et[-1] - tail] = True
        for w in _windows(ct[cep == epoch], cv[cep == epoch], cfg, cfg.normal):
            i0, i1, i2 = _indices(et, w, cfg)
            # 'data' counts the rest poses itself: keep every finished in-plane run's
            usable = w.direction is None or (w.in_plane and (i1 - i0 >= cfg.min_stationary
                                                             or cfg.rest_detection == "data"))
            end = i1 if not usable else (min(i1 + 1, i2) if w.length < min_length else i2)
            mark[i0:end] = True
        keep[sorted_index[mark]] = True
    return keep
