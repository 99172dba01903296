"""The velocity-profile experiment, ROS-free: the trial protocol and a core-level 1-D trial simulator.

Protocol (one trial): reset the world so the obstacle is re-drawn from its uncertainty, move
along the planned profile from the start, stop on contact and hold the target force; the trial
succeeds when contact happens within ``tau_max`` *and* the peak force stays <= ``f_max``.  A trial
whose surface lies behind the start (s_c <= 0: the wrist already feels it at rest, before the tool
moves) *starts in contact*: its own outcome (``TrialRecord.start_in_contact``), a failure, not an
impact at zero speed (the planner's ``EventProbabilities.start_in_contact``).  The
measured success rate over n trials is compared with the predicted Psi{S} by an exact two-sided
binomial test at the 3-sigma level (p >= 0.0027 means "within 3 standard errors").

Core simulator (:func:`simulate_trials`), the same dynamics assumptions as the model but an
independent code path: per trial the obstacle offset is drawn from
:class:`~puma_uncertainty.uncertainty.environment.EnvironmentModel`, the start error from
N(0, sigma_c^2), and the tool's real position along the approach is integrated cell by cell with
:class:`~puma_uncertainty.uncertainty.control_noise.ControlModel` (eq. 1); contact is the first
crossing of the surface (linear interpolation inside the crossing cell), which is the full
first-passage law rather than the Gaussian approximation the planner uses.  The arrival time and
impact speed come from the profile at the commanded length where contact happens, the peak force
from the impact model with its noise.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from puma_uncertainty.protocols.agreement import agrees, binomial_p_value
from puma_uncertainty.protocols.simulator import Simulator, trial_seed
from puma_uncertainty.robot.puma560 import GRAVITY
from puma_uncertainty.uncertainty.checks import check_positive_fields
from puma_uncertainty.uncertainty.control_noise import ControlModel
from puma_uncertainty.velocity_profile.impact import ImpactModel
from puma_uncertainty.velocity_profile.model import ApproachModel, VelocityProfile

__all__ = ["GuardedApproach", "REACTION_DELAY", "TrialProtocol", "TrialRecord", "TrialSummary", "free_force",
           "impact_profile", "measure_impacts", "run_trial", "simulate_trials", "summarize"]

STAMP_EPS = 1e-9
"""[s] times of the simulation are compared to within a stamp's resolution: differences of stamps
round differently at different absolute times, and a trial must not depend on when it ran."""
REACTION_DELAY = 0.02
"""The robot's reaction delay [s sim] from the wrench sample that shows the contact to the hold
command taking effect (the paper's "internal delays"): puma_sim's guard_delay."""


@dataclass(frozen=True)
class TrialProtocol:
    """Settings of a series of trials (SI units).

    ``contact_threshold`` [N]: a contact is detected when the measured force along the approach
    exceeds it; ``target_force`` [N]: held after contact (must be < f_max); ``hold_time`` [s]:
    how long the force is held and watched after contact; ``seed``: first trial's seed;
    ``early_stop``: a trial on a simulator ends as soon as its outcome is decided (no contact by
    tau_max, or a force over f_max): the same outcome, a shorter record (:func:`run_trial`).
    """

    trials: int = 500
    tau_max: float = 6.0
    f_max: float = 20.0
    target_force: float = 5.0
    contact_threshold: float = 2.0
    hold_time: float = 0.3
    seed: int = 0
    early_stop: bool = False

    def __post_init__(self) -> None:
        if self.trials < 1:
            raise ValueError(f"trials={self.trials!r}: must be >= 1")
        check_positive_fields(self, ("tau_max", "f_max", "contact_threshold", "hold_time"))
        if not (0.0 <= self.target_force < self.f_max):
            raise ValueError(f"target_force={self.target_force!r}: must be in [0, f_max={self.f_max})")


@dataclass
class TrialRecord:
    """One trial: whether and when contact happened, the peak force, success; optional force trace.
    ``start_in_contact``: the surface was behind the start (contact at time 0, position 0, no impact
    speed: ``impact_velocity`` NaN; ``peak_force`` the force felt at rest, NaN in the core model)."""

    contact: bool
    contact_time: float           # [s] from the start (nan without contact)
    contact_position: float       # commanded length [m] at contact (nan without contact)
    impact_velocity: float        # [m/s]
    peak_force: float             # [N]
    success: bool
    trace_time: np.ndarray = field(default_factory=lambda: np.zeros(0))
    trace_force: np.ndarray = field(default_factory=lambda: np.zeros(0))
    # the measured tool position along the approach [m] from the start, at trace_position_time [s]
    trace_position_time: np.ndarray = field(default_factory=lambda: np.zeros(0))
    trace_position: np.ndarray = field(default_factory=lambda: np.zeros(0))
    start_in_contact: bool = False
    decided_early: bool = False   # ended by ``TrialProtocol.early_stop`` before the whole trial ran


@dataclass(frozen=True)
class TrialSummary:
    """Successes of n trials, the rate, its standard error under the prediction, the test's p-value;
    ``start_in_contact``: how many trials started in contact."""

    trials: int
    successes: int
    rate: float
    predicted: float
    standard_error: float
    p_value: float
    start_in_contact: int = 0

    @property
    def agrees(self) -> bool:
        """Measured rate within 3 standard errors of the prediction (exact binomial test)."""
        return agrees(self.p_value)

    @property
    def z(self) -> float:
        return (self.rate - self.predicted) / self.standard_error if self.standard_error > 0 else 0.0


def summarize(records: list[TrialRecord], predicted: float) -> TrialSummary:
    """Compare the measured success rate with ``predicted`` Psi{S} (exact binomial test)."""
    n = len(records)
    if n == 0:
        raise ValueError("summarize needs at least one trial record")
    k = int(sum(bool(r.success) for r in records))
    p = float(np.clip(predicted, 0.0, 1.0))
    se = math.sqrt(p * (1.0 - p) / n)
    p_value = binomial_p_value(k, n, p)
    return TrialSummary(n, k, k / n, p, se, p_value, int(sum(bool(r.start_in_contact) for r in records)))


def simulate_trials(model: ApproachModel, profile: VelocityProfile, impact: ImpactModel, tau_max: float,
                    f_max: float, trials: int, rng: np.random.Generator) -> list[TrialRecord]:
    """``trials`` core-level trials of ``profile`` (module docstring); vectorised over trials.
    A surface behind the start (the plan starts in contact) is no success (events' C0)."""
    n = int(trials)
    if n < 1:
        raise ValueError(f"trials={trials!r}: must be >= 1")
    h, cells = profile.h, profile.v.size - 1
    nominal = np.full((n, 1), model.sensed_distance)
    env = model.environment()
    surface = model.distance + env.sample_offset(nominal, rng)[:, 0]
    start = model.sigma_c * rng.standard_normal(n)
    steps = np.full((n, cells, 1), h)
    if model.sigma_m > 0.0:
        steps = ControlModel(model.sigma_m).perturb(steps, rng)
    x = start[:, None] + np.concatenate([np.zeros((n, 1)), np.cumsum(steps[..., 0], axis=1)], axis=1)
    crossed = x >= surface[:, None]
    hit = crossed.any(axis=1)
    i = np.argmax(crossed, axis=1)
    at_start = hit & (i == 0)
    i_prev = np.maximum(i - 1, 0)
    rows = np.arange(n)
    x0, x1 = x[rows, i_prev], x[rows, i]
    with np.errstate(invalid="ignore", divide="ignore"):
        frac = np.clip((surface - x0) / (x1 - x0), 0.0, 1.0)
    s_c = np.where(at_start, 0.0, profile.s[i_prev] + frac * h)
    t_c = profile.time_at(s_c)
    v_c = profile.velocity_at(s_c)
    peak = impact.sample(v_c, rng)
    records = []
    for k in range(n):
        if at_start[k]:
            records.append(TrialRecord(True, 0.0, 0.0, math.nan, math.nan, False, start_in_contact=True))
        elif hit[k]:
            ok = bool(t_c[k] <= tau_max and peak[k] <= f_max)
            records.append(TrialRecord(True, float(t_c[k]), float(s_c[k]), float(v_c[k]), float(peak[k]), ok))
        else:
            records.append(TrialRecord(False, math.nan, math.nan, 0.0, 0.0, False))
    return records


# --------------------------------------------------------------------------- on a simulator


def free_force(tool_mass: float) -> float:
    """The wrist's force along the approach [N] at rest with the tool touching nothing: the weight
    of the ``tool_mass`` [kg] beyond the sensor, -m g along a tool pointing down (``sim.bodies``)."""
    if not (math.isfinite(tool_mass) and tool_mass >= 0):
        raise ValueError(f"tool_mass={tool_mass!r}: must be finite and >= 0 [kg]")
    return -float(tool_mass) * float(np.linalg.norm(GRAVITY))


@dataclass(frozen=True)
class GuardedApproach:
    """How a trial drives the simulator: ``admittance`` [m/(N s)] (the simulator's), ``lead`` [s sim]:
    rest after the baseline before the profile starts, ``baseline_samples``: wrench readings
    averaged at rest (the guard's bias), ``reaction_delay`` [s sim]: the guard's, ``free_force`` [N]:
    the reading along the approach at rest with the tool free (:func:`free_force`); a baseline over
    it by more than the contact threshold is a start in contact (NaN: not checked)."""

    admittance: float
    lead: float = 0.02
    baseline_samples: int = 10
    reaction_delay: float = REACTION_DELAY
    free_force: float = math.nan

    def __post_init__(self) -> None:
        if not (math.isfinite(self.lead) and self.lead > 0):
            raise ValueError(f"lead={self.lead!r}: must be > 0 [s]")
        if self.baseline_samples < 1:
            raise ValueError(f"baseline_samples={self.baseline_samples!r}: must be >= 1")
        if not (math.isfinite(self.reaction_delay) and self.reaction_delay >= 0):
            raise ValueError(f"reaction_delay={self.reaction_delay!r}: must be >= 0 [s]")

    def guard_parameters(self, protocol: TrialProtocol, direction: np.ndarray) -> dict:
        """puma_sim's guarded move for the unit ``direction``: bias on the first ``baseline_samples``
        readings, trip ``contact_threshold`` above it, react ``reaction_delay`` later with the
        target force's admittance velocity along the approach."""
        return {"guard_enabled": True, "guard_on": "force", "guard_force": float(protocol.contact_threshold),
                "guard_bias_samples": int(self.baseline_samples), "guard_delay": float(self.reaction_delay),
                "guard_velocity": [float(x) for x in self.admittance * protocol.target_force * direction]}


def run_trial(sim: Simulator, profile: VelocityProfile, direction: np.ndarray, protocol: TrialProtocol,
              approach: GuardedApproach, wrench_period: float, seed: int | None = None) -> TrialRecord:
    """One trial of ``profile`` along the unit ``direction`` on ``sim`` (guard armed with
    :meth:`GuardedApproach.guard_parameters`; ``wrench_period`` [s]: 1 / its publish_rate):

    1. reset, paused (``seed``: the simulator's for this trial; None: its streams continue): the
       surface re-drawn, the guard re-armed, at sim time t_r;
    2. the whole profile queued at once, future-stamped: node i's command, stamped t0 + t_i with
       t0 = t_r + ``baseline_samples`` wrench periods + ``lead``, is the cell's mean speed along
       the approach (the commanded path passes every node at its planned time); resume once the
       simulator holds all of it;
    3. the baseline: the mean of the first ``baseline_samples`` wrenches after t_r (the guard's bias,
       summed in the same order);
    4. contact: the first later wrench whose force along the approach (F_z of ft_sensor) exceeds the
       baseline by ``contact_threshold``: the reading that trips the guard, so the simulator
       itself drops the rest of the profile and holds the target force ``reaction_delay`` later;
    5. the force watched for ``hold_time`` after contact: the peak is its largest value; pause.

    A baseline above ``approach.free_force`` by more than ``contact_threshold`` ends the trial
    after step 3, before the tool moves: it started in contact (a failure, ``start_in_contact``).
    A trial succeeds when contact happens within tau_max and the peak stays <= f_max.  With
    ``protocol.early_stop`` it ends at the first reading that decides a failure: one after tau_max
    with no contact yet (recorded as no contact), a contact after tau_max, or a force over f_max
    after the contact (its force the recorded peak); a success is still watched for the whole hold.  Traces: the force minus
    the baseline and the measured position along the approach up to the last reading, stamps
    from t0.
    """
    d = np.asarray(direction, dtype=float) / np.linalg.norm(direction)
    t_reset = sim.reset(seed)
    t0 = t_reset + approach.baseline_samples * wrench_period + approach.lead
    finite = np.isfinite(profile.t)
    t_nodes, s_nodes = profile.t[finite], profile.s[finite]
    cell_v = np.diff(s_nodes) / np.diff(t_nodes)
    for i, speed in enumerate(cell_v):
        sim.send_twist(speed * d, t0 + t_nodes[i])
    sim.send_twist(np.zeros(3), t0 + t_nodes[-1])     # the end of the path: hold still
    sim.deliver(len(cell_v) + 1)
    sim.set_paused(False)
    watched = _watch_wrenches(sim, protocol, approach, t_reset, t0, t0 + float(t_nodes[-1]))
    sim.set_paused(True)
    pos = [s for s in sim.collected("tool_pose") if s.stamp <= watched.stamp]
    pt = np.array([s.stamp - t0 for s in pos])
    px = np.array([(np.array(s.values[:3]) - np.array(pos[0].values[:3])) @ d for s in pos]) if pos else np.zeros(0)
    traces = dict(trace_time=np.array(watched.times), trace_force=np.array(watched.forces), trace_position_time=pt,
                  trace_position=px)
    if not math.isnan(watched.at_rest):
        return TrialRecord(True, 0.0, 0.0, math.nan, watched.at_rest, False, start_in_contact=True, **traces)
    contact_t, peak = watched.contact_t, watched.peak
    if math.isnan(contact_t):
        return TrialRecord(False, math.nan, math.nan, 0.0, 0.0, False, **traces, decided_early=watched.early)
    s_c = float(np.interp(contact_t, t_nodes, s_nodes))
    # contacts fall on the reading grid, tau_max often on it too: compared to a stamp's resolution
    ok = bool(contact_t <= protocol.tau_max + STAMP_EPS and peak <= protocol.f_max)
    return TrialRecord(True, contact_t, s_c, float(profile.velocity_at(s_c)), peak, ok, **traces,
                       decided_early=watched.early)


@dataclass
class _Watched:
    """What :func:`_watch_wrenches` saw: the force trace, the last reading's stamp, the contact."""

    times: list[float] = field(default_factory=list)
    forces: list[float] = field(default_factory=list)
    stamp: float = math.nan
    contact_t: float = math.nan
    peak: float = 0.0
    early: bool = False
    at_rest: float = math.nan    # the force felt at rest over the free tool's, when over the threshold


def _watch_wrenches(sim: Simulator, protocol: TrialProtocol, approach: GuardedApproach, t_reset: float,
                    t0: float, end: float) -> _Watched:
    """Steps 3 to 5 of :func:`run_trial`: the baseline, the contact, the hold (or the early end)."""
    n = approach.baseline_samples
    out = _Watched(stamp=t_reset)
    baseline = trip = math.nan
    rest: list[tuple[float, float]] = []
    for k, sample in enumerate(sim.samples("wrist_wrench")):
        stamp, fz = sample.stamp, float(sample.values[2])
        out.stamp = stamp
        if k < n:
            rest.append((stamp, fz))
            if k < n - 1:
                continue
            # the guard's bias, in its arithmetic: a sum in reading order over n
            baseline = sum(f for _, f in rest) / n
            trip = baseline + protocol.contact_threshold
            if stamp >= t0:
                raise RuntimeError(f"the baseline's {n} wrenches ended at t = {stamp} s, after the profile's "
                                   f"start {t0} s: the simulator publishes slower than publish_rate")
            out.times += [s - t0 for s, _ in rest]
            out.forces += [f - baseline for _, f in rest]
            if baseline - approach.free_force > protocol.contact_threshold:
                out.at_rest = baseline - approach.free_force
                break
            continue
        f = fz - baseline
        out.times.append(stamp - t0)
        out.forces.append(f)
        if math.isnan(out.contact_t) and fz > trip:  # the reading that trips the guard
            out.contact_t = stamp - t0
        if not math.isnan(out.contact_t):
            out.peak = max(out.peak, f)
            if stamp - t0 - out.contact_t >= protocol.hold_time - STAMP_EPS:
                break
            if protocol.early_stop and (out.peak > protocol.f_max or out.contact_t > protocol.tau_max + STAMP_EPS):
                out.early = True   # a failure whatever the rest of the hold shows
                break
        elif stamp - end > 0.2 + STAMP_EPS:
            break
        elif protocol.early_stop and stamp - t0 > protocol.tau_max + STAMP_EPS:
            out.early = True   # no contact within tau_max: a later one fails too
            break
    return out


def impact_profile(speed: float, distance: float, a_max: float, fast: float | None = None,
                   slow_from: float = 0.0, resolution: float = 1e-3) -> VelocityProfile:
    """A calibration approach: up to ``fast`` [m/s] (default ``speed``) at ``a_max`` [m/s^2], down to
    the constant ``speed`` [m/s] by ``slow_from`` [m] (where the surface may first be), on at
    ``speed`` past the nominal surface at ``distance`` [m] (the path runs 50 % further), braking to
    rest at its end.  Every contact within [slow_from, 1.5 distance - braking] is at ``speed``."""
    fast = float(speed) if fast is None else max(float(fast), float(speed))
    if not (speed > 0 and distance > 0 and a_max > 0 and 0.0 <= slow_from < distance):
        raise ValueError(f"impact_profile(speed={speed!r}, distance={distance!r}, a_max={a_max!r}, "
                         f"slow_from={slow_from!r}): need speed, distance, a_max > 0, 0 <= slow_from < distance")
    h = float(resolution)
    s = h * np.arange(int(math.ceil(1.5 * distance / h)) + 1)
    v = np.minimum(np.sqrt(2.0 * a_max * s), fast)
    v = np.minimum(v, np.sqrt(speed**2 + 2.0 * a_max * np.clip(slow_from - s, 0.0, None)))
    v = np.minimum(v, np.sqrt(2.0 * a_max * (s[-1] - s)))
    return VelocityProfile(h, v)


def measure_impacts(trial: Callable[[VelocityProfile, np.ndarray, int | None], TrialRecord], speeds: Sequence[float],
                    repetitions: int, distance: float, seed: int | None = None,
                    direction: Sequence[float] = (0.0, 0.0, -1.0), a_max: float = 1.0, fast: float = 0.25,
                    slow_margin: float = 0.01) -> np.ndarray:
    """Impacts for calibrating the impact model: for each speed (in turn, ``repetitions`` rounds)
    one ``trial(profile, direction, seed)`` (a :func:`run_trial` on some simulator) of
    :func:`impact_profile` (fast to ``distance - slow_margin``, then the constant speed into the
    surface ``distance`` [m] ahead); trial k's seed is ``trial_seed(seed, k)`` (None: the
    simulator's streams continue), so the impacts do not depend on what ran before.  Returns rows (speed [m/s], peak force [N], contact time [s])
    of the trials with an impact (one without, or starting in contact, is dropped)."""
    d = np.asarray(direction, dtype=float)
    out = []
    for r in range(int(repetitions)):
        for i, v in enumerate(speeds):
            profile = impact_profile(float(v), distance, a_max, fast=fast, slow_from=max(distance - slow_margin, 0.0))
            rec = trial(profile, d, None if seed is None else trial_seed(seed, r * len(speeds) + i))
            if rec.contact and not rec.start_in_contact:
                out.append((float(v), rec.peak_force, rec.contact_time))
    return np.array(out).reshape(-1, 3)
