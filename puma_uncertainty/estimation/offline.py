"""Estimate sigma_c and sigma_m from a bag (rosbag2 MCAP or sqlite3, or ROS 1), ROS-free.

The bag's commands (``TwistStamped`` or ``Twist``) and measured tool positions (``PoseWithCovarianceStamped``
as puma_sim's ``tool_pose``, ``PoseStamped``, ``Odometry``, a transform in ``/tf`` with ``/tf_static``
composed in, or ``JointState`` through a URDF; :mod:`.inputs`) are fed to an
:class:`~puma_uncertainty.estimation.estimator.UncertaintyEstimator` as the live ``uncertainty_estimator``
node feeds it: header stamps as times (a zero or missing *command* stamp, "now", replaced by the bag's
record time), messages in the bag's order.  Same samples, same estimate.  Messages are decoded by
rosbags (:func:`puma_uncertainty.bag.reader.decode`) and added in one block per stream.

Topics not named are found by type (:func:`.inputs.choose_topic`): direct poses before /tf before
joint states; two candidates of one kind are an error listing them.  A ``frame`` other than empty
keeps only the messages in that frame (or with none) and is the root of the /tf chain.

Errors (all ``ValueError`` but the first): :class:`FileNotFoundError` for a missing bag; a path that
is not a bag; a topic not in it or of an unsupported type; no messages; a NaN/inf pose (unless
``skip_invalid``); too few samples for a fit (:class:`EstimationError`).
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from puma_uncertainty.bag.reader import OpenBag
from puma_uncertainty.estimation.estimator import EstimationError, Estimate, EstimatorConfig, UncertaintyEstimator
from puma_uncertainty.estimation.inputs import (COMMAND_TYPES, DERIVED_POSE_TYPES, JOINT_STATE, POSE_TYPES, TF,
                                                TF_STATIC_TOPIC, PoseReader, choose_topic, command_numbers, frame_of,
                                                pose_numbers)

__all__ = ["BagSamples", "InputOptions", "OfflineResult", "command_numbers", "estimate_from_bag", "load_bag",
           "pose_numbers", "report_text", "run_bag"]


@dataclass(frozen=True)
class BagSamples:
    n_commands: int
    n_poses: int
    n_invalid: int
    command_topic: str = ""
    pose_topic: str = ""
    command_type: str = ""
    pose_type: str = ""
    skipped: dict[str, int] = field(default_factory=dict)
    """messages left out, by reason (another frame, a /tf transform off the chain, joints missing)"""


@dataclass(frozen=True)
class InputOptions:
    """How the measured positions are read (module docstring)."""

    frame: str = ""
    tool_frame: str = "tool0"
    urdf: str = ""


def _resolve(table: dict[str, tuple[str, int]], role: str, name: str | None, allowed: tuple[str, ...],
             where: str, tiers: list[tuple[str, ...]]) -> str:
    if not name:
        match = choose_topic(role, table, tiers, where)
    else:
        name = _absolute(name)
        match = name if name in table else next((t for t in table if t.lstrip("/") == name.lstrip("/")), None)
        if match is None:
            have = ", ".join(sorted(table)) or "no topics"
            raise ValueError(f"{role}={name!r} is not in {where} (it has: {have})")
    type_name, count = table[match]
    if type_name not in allowed:
        raise ValueError(f"{role}={match!r} in {where} has type {type_name}, expected {' or '.join(allowed)}")
    if count == 0:
        raise ValueError(f"{role}={match!r} in {where} has no messages")
    return match


class _Stream:
    """Rows of one stream collected from the bag, with the record time of each for error messages."""

    def __init__(self) -> None:
        self.t: list[float] = []
        self.x: list[tuple[float, float, float]] = []
        self.t_ns: list[int] = []

    def add(self, t: float, x: tuple[float, float, float], t_ns: int) -> None:
        self.t.append(t)
        self.x.append(x)
        self.t_ns.append(t_ns)

    def arrays(self, what: str, topic: str, where: str, skip_invalid: bool, hint: str) -> tuple[np.ndarray, np.ndarray, int]:
        t = np.asarray(self.t, dtype=float)
        x = np.asarray(self.x, dtype=float).reshape(-1, 3)
        good = np.isfinite(t) & np.all(np.isfinite(x), axis=1)
        if good.all():
            return t, x, 0
        if not skip_invalid:
            i = int(np.flatnonzero(~good)[0])
            raise ValueError(f"{where}: {topic} at {self.t_ns[i]} ns: {what}={x[i].tolist()!r} at t={t[i]!r}: "
                             f"must be finite (NaN or inf refused){hint}")
        return t[good], x[good], int(np.count_nonzero(~good))


def load_bag(estimator: UncertaintyEstimator, path: str | os.PathLike, command_topic: str | None = None,
             pose_topic: str | None = None, skip_invalid: bool = False,
             inputs: InputOptions | None = None) -> BagSamples:
    """Feed ``estimator`` with the bag's commands and poses; see the module docstring for errors."""
    with OpenBag(path) as bag:  # FileNotFoundError / BagReadError (ValueError) for a missing or bad bag
        return _load(estimator, bag, command_topic, pose_topic, skip_invalid, inputs or InputOptions())


def _load(estimator: UncertaintyEstimator, bag, command_topic: str | None, pose_topic: str | None,
          skip_invalid: bool, opts: InputOptions) -> BagSamples:
    path, table = bag.path, bag.topics
    where = f"bag {str(path)!r}"
    pose_tiers = [POSE_TYPES, (TF,)] + ([(JOINT_STATE,)] if opts.urdf else [])
    resolved, errors = [], []
    for role, name, allowed, tiers in (("command_topic", command_topic, COMMAND_TYPES, [COMMAND_TYPES]),
                                       ("pose_topic", pose_topic, POSE_TYPES + DERIVED_POSE_TYPES, pose_tiers)):
        try:
            resolved.append(_resolve(table, role, name, allowed, where, tiers))
        except ValueError as error:
            errors.append(str(error))
    if errors and not opts.urdf and any(kind == JOINT_STATE for kind, _ in table.values()):
        errors.append("joint states are read with urdf= (--urdf) and the tool link")
    if errors:  # both roles in one line: what was looked for, what the bag has
        raise ValueError("; ".join(errors))
    command, pose = resolved
    pose_type = table[pose][0]
    reader = PoseReader(pose_type, opts.frame, opts.tool_frame, opts.urdf)
    if pose_type == TF and TF_STATIC_TOPIC in table:
        for _, _, _, msg in bag.decode([TF_STATIC_TOPIC]):
            reader.add_static(msg)
    frame = reader.frame
    skipped: dict[str, int] = {}
    commands, poses = _Stream(), _Stream()
    try:
        # JointState: names and positions are read, the (often empty, misaligned) rest is not checked
        for topic, _, t_ns, msg in bag.decode(sorted({command, pose}), lenient=(JOINT_STATE,)):
            framed = topic == command or not reader.derived  # /tf, joints: the frame is the chain's root
            if framed and frame and frame_of(msg) not in ("", frame):
                skipped[f"frame other than {frame}"] = skipped.get(f"frame other than {frame}", 0) + 1
                continue
            if topic == command:
                t, v = command_numbers(msg, t_ns)
                commands.add(t, v, t_ns)
            else:
                for t, p in reader.rows(msg, t_ns):
                    poses.add(t, p, t_ns)
    finally:
        reader.close()
    skipped.update(reader.skipped())
    ct, cv, bad_c = commands.arrays("command velocity", command, where, skip_invalid, "")
    pt, pp, bad_p = poses.arrays("pose position", pose, where, skip_invalid,
                                 " (pass skip_invalid=True to leave such poses out)")
    estimator.add_commands(ct, cv)
    estimator.add_poses(pt, pp)
    estimator.n_invalid += bad_c + bad_p
    return BagSamples(n_commands=ct.size, n_poses=pt.size, n_invalid=bad_c + bad_p, command_topic=command,
                      pose_topic=pose, command_type=table[command][0], pose_type=pose_type, skipped=skipped)


@dataclass(frozen=True)
class OfflineResult:
    estimate: Estimate
    estimator: UncertaintyEstimator
    """holding the bag's samples (its runs and crossings draw the figures)"""
    samples: BagSamples


def run_bag(path: str | os.PathLike, command_topic: str | None = None, pose_topic: str | None = None,
            config: EstimatorConfig | None = None, skip_invalid: bool = False,
            inputs: InputOptions | None = None) -> OfflineResult:
    """Load the bag and fit (module docstring).  Raises ``EstimationError`` if no fit."""
    estimator = UncertaintyEstimator(config)
    samples = load_bag(estimator, path, command_topic, pose_topic, skip_invalid=skip_invalid, inputs=inputs)
    try:
        estimate = estimator.fit()
    except EstimationError as error:
        raise EstimationError(f"bag {str(path)!r}: {error}") from None
    return OfflineResult(estimate, estimator, samples)


def estimate_from_bag(path: str | os.PathLike, command_topic: str | None = None, pose_topic: str | None = None,
                      config: EstimatorConfig | None = None, skip_invalid: bool = False,
                      inputs: InputOptions | None = None) -> Estimate:
    """The estimate of the bag's samples (:func:`run_bag`)."""
    return run_bag(path, command_topic, pose_topic, config, skip_invalid, inputs).estimate


def _absolute(topic: str) -> str:
    if not topic or not topic.strip("/"):
        raise ValueError(f"topic name {topic!r}: must not be empty")
    return topic if topic.startswith("/") else "/" + topic


def report_text(path: str | os.PathLike, result: OfflineResult) -> str:
    """A short Markdown report of an offline estimate: inputs, estimate, runs kept and rejected by rule."""
    e, s, cfg = result.estimate, result.samples, result.estimator.config
    lines = [f"# Control uncertainty of {str(path)!r}", "",
             f"- commands: {s.command_topic} ({s.command_type}), {s.n_commands} messages",
             f"- poses: {s.pose_topic} ({s.pose_type}), {s.n_poses} positions; {s.n_invalid} invalid samples left out",
             *(f"- left out: {n} x {why}" for why, n in s.skipped.items()),
             f"- rest and motion from the {cfg.rest_detection}; stationary window {cfg.stationary_window} s, settle "
             f"{cfg.settle_time} s, stamp jitter allowed {cfg.stamp_jitter} s, circles every {cfg.circle_spacing} m",
             "", "## Estimate", "", e.summary(), "",
             f"| method | sigma_c [m] | {e.level:g} interval | sigma_m [m^0.5] | {e.level:g} interval |",
             "|---|---|---|---|---|"]
    for name, fit in (("maximum likelihood", e.ml), ("least squares (paper)", e.ols), ("weighted least squares", e.wls)):
        lines.append(f"| {name} | {fit.sigma_c:.4g} | [{fit.sigma_c_interval[0]:.4g}, {fit.sigma_c_interval[1]:.4g}] "
                     f"| {fit.sigma_m:.4g} | [{fit.sigma_m_interval[0]:.4g}, {fit.sigma_m_interval[1]:.4g}] |")
    lines += ["", "## Runs", "", f"{e.n_runs} runs used, {e.n_rejected_runs} rejected"
              + ("; by rule:" if e.rejected_reasons else "."), ""]
    lines += [f"- {why}: {n}" for why, n in sorted(e.rejected_reasons.items())]
    lines += ["", "## Circles (Figs. 4 and 5)", "", "| radius [m] | n | variance [m^2] | eq. 4 (ML) [m^2] | "
              "chi-square confidence | verdict |", "|---|---|---|---|---|---|"]
    for d in e.distances:
        conf = "" if d.confidence_level is None else f"{d.confidence_level:.3f}"
        lines.append(f"| {d.radius:.4g} | {d.count} | {d.variance:.4g} | {d.predicted_variance:.4g} | {conf} | "
                     f"{d.verdict or 'untested'} |")
    return "\n".join(lines) + "\n"
