"""Velocity-profile planning: the problem, simple profiles and the paper's step-by-step rule.

The problem (see :mod:`.events`): choose the speed profile v(s) >= 0 along the approach,
0 <= v <= v_max, |dv/dt| <= a_max, starting at rest and ending at rest at the path's end, that
maximises

    Psi{S} = integral_0^{s_tau} p(s) P(F_peak(v(s)) <= f_max) ds.

The path covers the nominal contact point plus ``overshoot_sigmas`` contact standard
deviations, on nodes s_i = i h (h = ``resolution``) with constant acceleration between them.

Step-by-step (:func:`plan_step_by_step`), the paper's method, on a lattice of speed levels
uniform in v^2 with spacing 2 a_max h (so "accelerate at a_max" is exactly one level per cell)
plus the slow speeds of the impact model and v_max: at each position step choose the reachable
level that maximises the success probability given the past (the elapsed time and the
probability already collected), the future continued by a simple profile.  The search that
beats it is :mod:`.optimiser`.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from .events import EventProbabilities, cell_success, event_probabilities, success_probability
from .impact import ImpactModel
from .model import ApproachModel, ContactDistribution, VelocityProfile

__all__ = ["Lattice", "PlanningProblem", "ProfilePlan", "best_constant_velocity", "constant_velocity_profile",
           "diagnose", "fastest_profile", "plan_step_by_step"]

NOISY_LEVEL_PROBABILITIES = (0.5, 0.9, 0.99, 0.999)
# Psi{S} below this is reported as "~0" with a reason.
NEGLIGIBLE = 1e-3


def _finite_positive(value: float, name: str) -> float:
    x = float(value)
    if not math.isfinite(x) or x <= 0.0:
        raise ValueError(f"{name}={value!r}: must be finite and > 0")
    return x


@dataclass(frozen=True)
class PlanningProblem:
    """Everything a planner needs (SI units).

    ``tau_max`` [s] and ``f_max`` [N]: the task's limits; ``v_max`` [m/s], ``a_max`` [m/s^2]: the
    robot's; ``resolution`` [m]: the position step h; the path runs ``overshoot_sigmas`` contact
    std devs (at least ``min_overshoot`` [m]) past the nominal contact point and ends at rest.
    """

    model: ApproachModel
    impact: ImpactModel
    tau_max: float
    f_max: float
    v_max: float = 0.25
    a_max: float = 1.0
    resolution: float = 1e-3
    overshoot_sigmas: float = 5.0
    min_overshoot: float = 0.005

    def __post_init__(self) -> None:
        for name in ("tau_max", "f_max", "v_max", "a_max", "resolution"):
            _finite_positive(getattr(self, name), name)
        if not (math.isfinite(self.overshoot_sigmas) and self.overshoot_sigmas >= 0):
            raise ValueError(f"overshoot_sigmas={self.overshoot_sigmas!r}: must be finite and >= 0")
        _finite_positive(self.min_overshoot, "min_overshoot")
        if self.length / self.resolution > 2e6:
            raise ValueError(f"resolution={self.resolution!r}: {self.length / self.resolution:.3g} steps, too many")

    # Cached (the problem is frozen): building the contact law costs ~0.3 ms, and every planner
    # and evaluation asks for it (and for ``steps``, through ``length``) several times.
    @cached_property
    def contact(self) -> ContactDistribution:
        return self.model.contact()

    @cached_property
    def length(self) -> float:
        over = max(self.overshoot_sigmas * self.contact.std, self.min_overshoot)
        return self.model.distance + over

    @property
    def steps(self) -> int:
        return int(math.ceil(self.length / self.resolution - 1e-9))

    @property
    def v_safe(self) -> float:
        """Largest impact speed whose mean peak force is <= f_max (negative: none)."""
        return self.impact.safe_velocity(self.f_max)


@dataclass
class ProfilePlan:
    """A planned profile with its event probabilities (:mod:`.events`).

    ``method``: "optimised", "step_by_step", "constant".  ``upper_bound``: a bound on Psi{S} of
    every feasible profile (:func:`.optimiser.upper_bound`; nan for the other methods), ``gap``
    = upper_bound - Psi{S}.  ``reason``: why Psi{S} is ~0 (empty when it is not).
    """

    method: str
    profile: VelocityProfile
    events: EventProbabilities
    upper_bound: float = math.nan
    reason: str = ""
    constant_velocity: float = math.nan
    constant_success: float = math.nan
    extras: dict = field(default_factory=dict)

    @property
    def success(self) -> float:
        return float(self.events.success)

    @property
    def gap(self) -> float:
        return float(self.upper_bound - self.success)


# --------------------------------------------------------------------------- simple profiles


def _finish(problem: PlanningProblem, v: np.ndarray) -> np.ndarray:
    """Clip to v_max and brake at a_max to rest at the end of the path (keeps feasibility)."""
    h = problem.resolution
    s = h * np.arange(v.shape[-1])
    brake = np.sqrt(np.maximum(2.0 * problem.a_max * (s[-1] - s), 0.0))
    return np.minimum(np.minimum(v, problem.v_max), brake)


@functools.lru_cache(maxsize=16)
def _fastest(problem: PlanningProblem) -> np.ndarray:
    """:func:`fastest_profile`, cached (read-only): every constant speed profile is it capped."""
    s = problem.resolution * np.arange(problem.steps + 1)
    out = _finish(problem, np.sqrt(2.0 * problem.a_max * s))
    out.flags.writeable = False
    return out


def constant_velocity_profile(problem: PlanningProblem, speed: np.ndarray | float) -> np.ndarray:
    """Node speeds (..., N + 1): accelerate at a_max from rest to ``speed``, hold, brake at the end."""
    return np.minimum(_fastest(problem), np.asarray(speed, dtype=float)[..., None])


def fastest_profile(problem: PlanningProblem) -> np.ndarray:
    """Full acceleration to v_max: the largest distance any feasible profile covers in any time."""
    return constant_velocity_profile(problem, problem.v_max)


def _profile_events(problem: PlanningProblem, v: np.ndarray) -> EventProbabilities:
    return event_probabilities(v, problem.resolution, problem.contact, problem.impact,
                               problem.tau_max, problem.f_max)


def _success(problem: PlanningProblem, v: np.ndarray) -> np.ndarray:
    """Psi{S} of a batch of candidate profiles: all a choice among them needs (the other events,
    about as much work again, are computed for the chosen one only)."""
    return np.asarray(success_probability(v, problem.resolution, problem.contact, problem.impact,
                                          problem.tau_max, problem.f_max))


def best_constant_velocity(problem: PlanningProblem, candidates: int = 256) -> ProfilePlan:
    """The best constant cruise speed (ramped at a_max from rest), searched on a fine grid of speeds.

    The grid is uniform in (0, v_max] plus the safe speed, the noise-free model's best constant
    speed (slower ones reach less within tau_max, faster ones break f_max).
    """
    speeds = np.linspace(problem.v_max / candidates, problem.v_max, candidates)
    vs = problem.v_safe
    if 0.0 < vs < problem.v_max:
        speeds = np.append(speeds, vs)
    v = constant_velocity_profile(problem, speeds)
    success = _success(problem, v)
    # Ties (e.g. Psi = 1 everywhere below the safe speed): the fastest.
    k = int(np.flatnonzero(success >= success.max() - 1e-12)[np.argmax(speeds[success >= success.max() - 1e-12])])
    plan = ProfilePlan("constant", VelocityProfile(problem.resolution, v[k]), _profile_events(problem, v[k]),
                constant_velocity=float(speeds[k]), constant_success=float(success[k]))
    plan.reason = diagnose(problem, plan)
    return plan


# --------------------------------------------------------------------------- the paper's lattice


class Lattice:
    """The (position, speed-level) lattice of the paper's rule: levels uniform in v^2 with
    spacing 2 a_max h plus the safe speed (noise-free impact model) or the speeds where
    P(F <= f_max) = NOISY_LEVEL_PROBABILITIES (noisy model), and v_max; a move j -> j' over a
    cell is allowed when |v_j'^2 - v_j^2| <= 2 a_max h, takes ``dt`` and collects ``reward``, the
    cell's share of Psi{S} without the time limit (:func:`.events.cell_success`)."""

    def __init__(self, problem: PlanningProblem) -> None:
        self.problem = problem
        h, a = problem.resolution, problem.a_max
        self.n = problem.steps
        step = 2.0 * a * h
        vmax2 = problem.v_max**2
        levels = list(np.arange(0, int(math.floor(vmax2 / step + 1e-9)) + 1) * step) + [vmax2]
        levels += [x * x for x in _slow_speeds(problem)]
        levels = np.unique(np.round(np.asarray(levels), 15))
        keep = np.concatenate([[True], np.diff(levels) > step * 1e-6])
        self.v2 = levels[keep]
        self.v = np.sqrt(self.v2)
        nv = self.v.size
        allowed = np.abs(self.v2[None, :] - self.v2[:, None]) <= step * (1.0 + 1e-9)
        allowed[0, 0] = False  # at rest forever: no progress
        band = int(np.max(np.sum(allowed, axis=1)))
        # Moves of level j: its allowed next levels in ascending order, padded by j itself (invalid).
        order = np.argsort(~allowed, axis=1, kind="stable")[:, :band]
        self.valid = np.take_along_axis(allowed, order, axis=1)
        self.nxt = np.where(self.valid, order, np.arange(nv)[:, None])
        vsum = self.v[:, None] + self.v[self.nxt]
        with np.errstate(divide="ignore"):
            self.dt = np.where(self.valid & (vsum > 0), 2.0 * h / np.where(vsum > 0, vsum, 1.0), np.inf)
        s0 = h * np.arange(self.n)[:, None, None]
        reward = cell_success(self.v[:, None], self.v[self.nxt], s0, h, problem.contact, problem.impact,
                              problem.f_max)
        self.reward = np.where(self.valid[None], reward, 0.0)


def _slow_speeds(problem: PlanningProblem) -> np.ndarray:
    """The safe speed (noise-free impact model) or the speeds where P(F <= f_max) is one of
    NOISY_LEVEL_PROBABILITIES, those in (0, v_max)."""
    imp = problem.impact
    if not imp.noisy:
        slow = np.array([problem.v_safe])
    else:
        slow = np.array([imp.velocity_for_probability(q, problem.f_max) for q in NOISY_LEVEL_PROBABILITIES])
    return slow[(slow > 0.0) & (slow < problem.v_max)]


# --------------------------------------------------------------------------- the paper's rule


def plan_step_by_step(problem: PlanningProblem, switch_points: int = 48) -> ProfilePlan:
    """The paper's planner: at each position step the reachable speed maximising Psi{S} given the past.

    At node i (time t_i, speed level j) each allowed next level j' (speed v') is scored by the
    cell's share of Psi{S} (when reached within tau_max) plus the best *simple continuation* from
    s_{i+1} at time t_{i+1}: either hold v' to the end, or hold v' up to a switch point x, brake
    at a_max to a slow speed w < v' and hold w (w = the safe speed, or for a noisy impact model
    the speeds where P(F <= f_max) = 0.5 ... 0.999), x on ``switch_points`` positions up to the
    path's end.  The continuation's share counts contact at speed v' or w within tau_max
    (while braking: none, a conservative choice).  The probability already collected is common
    to all candidates.  Ties go to the faster speed.  The continuation is a one-step look-ahead
    heuristic: the past is never revised, so the result can fall short of
    :func:`.optimiser.plan_optimised`.
    """
    dp = Lattice(problem)
    h, n, tau, a = problem.resolution, dp.n, problem.tau_max, problem.a_max
    contact = problem.contact
    length = n * h
    imp = problem.impact
    pf = imp.probability_within(dp.v, problem.f_max)
    slow = _slow_speeds(problem)
    pf_slow = imp.probability_within(slow, problem.f_max)
    grid = np.linspace(0.0, 1.0, switch_points)
    j, t = 0, 0.0
    levels = np.empty(n + 1, dtype=int)
    levels[0] = 0
    for i in range(n):
        ok = dp.valid[j] & np.isfinite(dp.dt[j])
        jj = np.where(ok, dp.nxt[j], 0)
        vp = dp.v[jj]                                     # (D,)
        t1 = t + dp.dt[j]
        left = np.clip(tau - t1, 0.0, None)
        cell = np.where(t1 <= tau, dp.reward[i, j], 0.0)
        s1 = (i + 1) * h
        reach = np.minimum(s1 + vp * left, length)
        future = pf[jj] * contact.mass(np.full(jj.shape, s1), reach)   # hold v'
        if slow.size and s1 < length:
            x = s1 + (length - s1) * grid                 # (G,) switch points
            vq = vp[:, None, None]
            w = slow[None, :, None]
            brake = np.clip(vq**2 - w**2, 0.0, None) / (2.0 * a)
            x_f = np.minimum(x[None, None, :], reach[:, None, None])
            fast = pf[jj][:, None, None] * contact.mass(np.full(x_f.shape, s1), np.maximum(x_f, s1))
            with np.errstate(divide="ignore", invalid="ignore"):
                t_b = t1[:, None, None] + (x[None, None, :] - s1) / vq + 2.0 * brake / (vq + w)
            x_b = x[None, None, :] + brake
            end = np.minimum(x_b + w * np.clip(tau - t_b, 0.0, None), length)
            slow_part = pf_slow[None, :, None] * contact.mass(np.minimum(x_b, length), np.maximum(end, x_b))
            two = np.where((vq > w) & (vq > 0), fast + slow_part, 0.0)
            future = np.maximum(future, two.reshape(two.shape[0], -1).max(axis=1))
        score = np.where(ok, cell + future, -np.inf)
        top = np.flatnonzero(score >= score.max() - 1e-15)
        d = int(top[np.argmax(vp[top])])
        j = int(jj[d])
        t = float(t1[d])
        levels[i + 1] = j
    v = _finish(problem, dp.v[levels])
    plan = ProfilePlan("step_by_step", VelocityProfile(h, v), _profile_events(problem, v))
    plan.reason = diagnose(problem, plan)
    return plan


# --------------------------------------------------------------------------- degenerate cases


def diagnose(problem: PlanningProblem, plan: ProfilePlan) -> str:
    """Why Psi{S} is ~0 for this problem (empty when the plan's Psi{S} is not negligible)."""
    if plan.success >= NEGLIGIBLE:
        return ""
    contact = problem.contact
    if problem.v_safe <= 0.0:
        return (f"f_max={problem.f_max:g} N is at or below the impact force at zero speed "
                f"({problem.impact.offset:g} N): no impact speed is safe")
    fast = VelocityProfile(problem.resolution, fastest_profile(problem))
    reach = float(fast.position_at_time(problem.tau_max))
    p_reach = float(contact.cdf(reach))
    if p_reach < NEGLIGIBLE:
        return (f"tau_max={problem.tau_max:g} s is too short: even at full speed (v_max={problem.v_max:g} m/s, "
                f"a_max={problem.a_max:g} m/s^2) the tool covers {reach:.4g} m, the obstacle is at "
                f"{contact.mean:.4g} m +- {contact.std:.3g} m, P(contact within tau_max) <= {p_reach:.2e}")
    slow = min(problem.v_safe, problem.v_max)
    return (f"the limits conflict: within tau_max={problem.tau_max:g} s the obstacle is reached with "
            f"probability <= {p_reach:.3g} only at speeds whose impact exceeds f_max={problem.f_max:g} N "
            f"(safe speed {slow:.4g} m/s); best Psi{{S}} = {plan.success:.2e}")
