"""A velocity-profile search over feasible profiles, and an upper bound on every feasible profile.

Feasible profiles.  Any target speed v*(s) is made feasible by :func:`project`: the largest
profile below it with v <= v_max, |d(v^2)/ds| <= 2 a_max (|dv/dt| <= a_max), at rest at both ends
(min-plus cones, two cumulative minima); so the limits hold by construction, to rounding.

Search (:func:`plan_optimised`).  Candidates from three families, each scored by the events'
Psi{S} (:mod:`.events`, to 1e-6):

* constant cruise speeds (ramped from rest);
* brake profiles: full speed, brake at a_max to a speed w reached at x, hold w (w and x on grids);
* Lagrangian profiles: v*(s) = argmax_v [p(s) G(v) - lambda / v] (G(v) = P(F <= f_max | v),
  p the contact density), the pointwise solution of the relaxation below, shifted by ``delta``
  along the path, then projected (lambda on a log grid, delta on a grid).

The best candidates of each of the last two families are refined by a pattern search in their
parameters, and the best of all is returned (with a noise-free impact model the Lagrangian
profiles are dominated brake profiles and not searched: :func:`plan_optimised`).  The tests and bench/bench_velocity_profile.py
check that the result is at least the paper's step-by-step rule, the best constant speed and
the best brake profile of an independent finer search, within 1e-4, on the sweep of
:mod:`.sweep`; nothing more is claimed.

Upper bound (:func:`upper_bound`).  For a feasible profile with s_tau the length reached at
tau_max, time(s_tau) <= tau_max, so for every lambda >= 0

    Psi{S} = int_0^{s_tau} p G(v) ds <= int_0^{s_tau} [p G(v) - lambda / v] ds + lambda tau_max
           <= int_0^{s_fast} psi_lambda(p(s), s) ds + lambda tau_max,
    psi_lambda(p, s) = max(0, max_{0 < v <= v_cap(s)} [p G(v) - lambda / v]),

v_cap(s) = min(v_max, sqrt(2 a_max s), sqrt(2 a_max (L - s))) and s_fast the length the
fastest profile reaches by tau_max.  Everything is bounded from above on grids: G on a speed
interval by its larger end (G is monotone in v), 1 / v by its value at the interval's top;
psi = p Phi(lambda / p) with Phi convex and non-increasing, bounded by its chords between grid
points of lambda / p; psi being convex in p, its integral over a cell by the chord between the
cell's smallest and largest density.  The minimum over a grid of lambda, plus the events'
TOLERANCE (so that it bounds the computed Psi{S} too), is the reported bound.  It drops the
acceleration limits past the start ramp and the end brake, so it is not tight (the gap is
reported, not claimed small: 0.001 - 0.16 on the sweep).
"""
from __future__ import annotations

import math

import numpy as np

from .events import TOLERANCE
from .planner import Plan, PlanningProblem, _evaluate, _success, best_constant_velocity, diagnose, fastest_profile
from .model import VelocityProfile

__all__ = ["brake_profiles", "lagrangian_profiles", "plan_optimised", "project", "upper_bound"]

# Speed grid of the pointwise problem: geometric from V_LOW * v_max to v_max.
V_LOW, V_POINTS = 1e-3, 600
# lambda / p grid of the bound: 0 and C_POINTS geometric ones.
C_POINTS = 500
# Smallest step of the hold speed in the refinement [m/s].
W_FLOOR = 2e-6


def project(problem: PlanningProblem, target: np.ndarray) -> np.ndarray:
    """The largest feasible profile (module docstring) below ``target`` (..., N + 1) [m/s]."""
    step = 2.0 * problem.a_max * problem.resolution
    w = np.minimum(np.asarray(target, dtype=float) ** 2, problem.v_max**2)
    w[..., 0] = 0.0
    w[..., -1] = 0.0
    ramp = step * np.arange(w.shape[-1])
    w = ramp + np.minimum.accumulate(w - ramp, axis=-1)
    w = np.minimum.accumulate((w + ramp)[..., ::-1], axis=-1)[..., ::-1] - ramp
    return np.sqrt(np.maximum(w, 0.0))


def _nodes(problem: PlanningProblem) -> np.ndarray:
    return problem.resolution * np.arange(problem.steps + 1)


def brake_profiles(problem: PlanningProblem, w: np.ndarray | float, x: np.ndarray | float) -> np.ndarray:
    """Full speed, brake at a_max to ``w`` [m/s] reached at ``x`` [m], hold ``w`` (broadcast over w, x)."""
    s = _nodes(problem)
    w = np.asarray(w, dtype=float)[..., None]
    x = np.asarray(x, dtype=float)[..., None]
    return project(problem, np.sqrt(w**2 + 2.0 * problem.a_max * np.clip(x - s, 0.0, None)))


class _Pointwise:
    """argmax_v [G(v) - c / v] on the speed grid, for c = lambda / p on a geometric grid."""

    def __init__(self, problem: PlanningProblem) -> None:
        self.v = problem.v_max * np.geomspace(V_LOW, 1.0, V_POINTS // 2)
        self.g = problem.impact.probability_within(self.v, problem.f_max)
        self.c = np.geomspace(1e-8, 1e2, 500) * problem.v_max
        score = self.g[None, :] - self.c[:, None] / self.v[None, :]
        self.best = self.v[np.argmax(score, axis=1)]

    def speeds(self, c: np.ndarray) -> np.ndarray:
        i = np.clip(np.searchsorted(self.c, c), 0, self.c.size - 1)
        return self.best[i]


def _density(problem: PlanningProblem, s: np.ndarray) -> np.ndarray:
    contact = problem.contact
    if contact.degenerate:
        return np.where(np.abs(s - contact.mean) <= 0.5 * problem.resolution, 1.0 / problem.resolution, 0.0)
    return contact.pdf(s)


def lagrangian_profiles(problem: PlanningProblem, multipliers: np.ndarray, shifts: np.ndarray,
                        pointwise: _Pointwise | None = None) -> np.ndarray:
    """Projected pointwise solutions (module docstring), shape multipliers.shape (broadcast with shifts) + (N + 1,)."""
    pw = _Pointwise(problem) if pointwise is None else pointwise
    s = _nodes(problem)
    lam = np.asarray(multipliers, dtype=float)[..., None]
    shift = np.asarray(shifts, dtype=float)[..., None]
    p = _density(problem, s + shift)
    with np.errstate(divide="ignore", over="ignore"):
        c = np.where(p > 0, lam / np.where(p > 0, p, 1.0), np.inf)
    return project(problem, pw.speeds(c))


def _pattern_search(score, start: np.ndarray, steps: np.ndarray, floors: np.ndarray, lower: np.ndarray,
                    upper: np.ndarray, rounds: int = 60) -> tuple[np.ndarray, float]:
    """Maximise ``score`` (batch of parameter rows -> values) from ``start``: try +-step on each
    coordinate and the diagonals at once, move to the best improvement (and double the steps, up
    to the first ones), else halve them down to ``floors``; stop when no step at its floor
    improves (or after ``rounds`` rounds)."""
    x = np.asarray(start, dtype=float)
    best = float(score(x[None])[0])
    step = np.asarray(steps, dtype=float).copy()
    dirs = np.array([(i, j) for i in (-1, 0, 1) for j in (-1, 0, 1) if (i, j) != (0, 0)], dtype=float)
    for _ in range(rounds):
        trial = np.clip(x[None] + dirs * step[None], lower, upper)
        trial = np.array(list(dict.fromkeys(map(tuple, trial))))   # without repeats (a step at 0, clipped)
        values = score(trial)
        k = int(np.argmax(values))
        if values[k] > best + 1e-12:
            x, best = trial[k], float(values[k])
            step = np.minimum(step * 2.0, steps)
        elif np.all(step <= floors):
            break
        else:
            step = np.maximum(step / 2.0, floors)
    return x, best


def _refine(score, grid: np.ndarray, steps: np.ndarray, floors: np.ndarray, lower: np.ndarray,
            upper: np.ndarray, starts: int = 2) -> tuple[np.ndarray, float]:
    """Score the parameter rows ``grid``, refine the best ``starts`` by :func:`_pattern_search`."""
    values = score(grid)
    best = (grid[0], -math.inf)
    for k in np.argsort(-values, kind="stable")[:starts]:
        x, value = _pattern_search(score, grid[k], steps, floors, lower, upper)
        if value > best[1]:
            best = (x, value)
    return best


def _best_brake(problem: PlanningProblem, grid: int) -> tuple[float, np.ndarray, tuple]:
    """(Psi{S}, node speeds, (w, x)) of the best brake profile found: grid, then pattern search."""
    contact, length, v_max, h = problem.contact, problem.steps * problem.resolution, problem.v_max, problem.resolution
    spread = max(contact.std, h)
    w_grid, w_step = v_max * np.geomspace(0.02, 1.0, grid), 0.1 * v_max
    if not problem.impact.noisy and 0.0 < problem.v_safe < v_max:
        # Noise-free: holding below the safe speed only loses time, above it fails.
        w_grid, w_step = np.array([problem.v_safe]), 0.0
    ww, xx = np.meshgrid(w_grid, np.linspace(0.0, length, 2 * grid), indexing="ij")

    def score(rows):
        # w reached at a node: between nodes the last braking cell runs above w (v^2 linear),
        # which costs up to ~1e-2 of Psi{S} at the low speeds where one cell spans 0 .. 0.045 m/s.
        return _success(problem, brake_profiles(problem, rows[:, 0], h * np.round(rows[:, 1] / h)))

    (w, x), psi = _refine(score, np.column_stack([ww.ravel(), xx.ravel()]), np.array([w_step, 0.25 * spread]),
                          np.array([min(w_step, W_FLOOR), h]), np.array([1e-4 * v_max, 0.0]),
                          np.array([v_max, length]))
    x = h * round(x / h)
    return psi, brake_profiles(problem, w, x), (float(w), float(x))


def _best_lagrangian(problem: PlanningProblem, grid: int) -> tuple[float, np.ndarray, tuple]:
    """(Psi{S}, node speeds, (lambda, delta)) of the best Lagrangian profile found."""
    contact, v_max = problem.contact, problem.v_max
    spread = max(contact.std, problem.resolution)
    pw = _Pointwise(problem)
    p_peak = float(_density(problem, np.array([contact.mean]))[0])
    log_lam = np.log(p_peak * v_max * np.geomspace(1e-6, 1.0, grid))
    ll, dd = np.meshgrid(log_lam, spread * np.linspace(-1.0, 1.0, 5), indexing="ij")

    def score(rows):
        return _success(problem, lagrangian_profiles(problem, np.exp(rows[:, 0]), rows[:, 1], pw))

    (lam, delta), psi = _refine(score, np.column_stack([ll.ravel(), dd.ravel()]), np.array([0.5, 0.25 * spread]),
                                np.array([1e-3, problem.resolution]),
                                np.array([log_lam[0] - 5.0, -3.0 * spread]), np.array([log_lam[-1] + 3.0, 3.0 * spread]))
    return psi, lagrangian_profiles(problem, math.exp(lam), delta, pw), (math.exp(lam), float(delta))


def plan_optimised(problem: PlanningProblem, grid: int = 16) -> Plan:
    """The best profile of the search of the module docstring, with :func:`upper_bound`.

    ``grid``: points per parameter of the families' grids (the refinement follows).  With a
    noise-free impact model the Lagrangian profiles (speeds v_safe or v_max) are brake profiles
    that speed up again where holding v_safe would still collect: dominated, not searched.
    """
    constant = best_constant_velocity(problem, candidates=64)
    candidates = {"constant": (constant.success, constant.profile.v, (constant.constant_velocity,)),
                  "brake": _best_brake(problem, grid)}
    if problem.impact.noisy:
        candidates["lagrangian"] = _best_lagrangian(problem, grid)
    name = max(candidates, key=lambda key: candidates[key][0])
    v = candidates[name][1]
    plan = Plan("optimised", VelocityProfile(problem.resolution, v), _evaluate(problem, v),
                upper_bound=upper_bound(problem), constant_velocity=constant.constant_velocity,
                constant_success=constant.constant_success)
    plan.extras.update({key: (value[0], value[2]) for key, value in candidates.items()}, family=name)
    plan.reason = diagnose(problem, plan)
    return plan


def upper_bound(problem: PlanningProblem, multipliers: int = 40) -> float:
    """An upper bound on Psi{S} of every feasible profile of ``problem`` (module docstring)."""
    contact, h, a = problem.contact, problem.resolution, problem.a_max
    length = problem.steps * h
    fast = VelocityProfile(h, fastest_profile(problem))
    s_fast = min(float(fast.position_at_time(problem.tau_max)), length)
    # The bound is on the true Psi{S}; the events compute it to TOLERANCE (and rounding).
    slack = TOLERANCE + 1e-12
    trivial = float(contact.mass(0.0, s_fast)) + slack
    if contact.degenerate or s_fast <= 0.0:
        return trivial
    edges = np.append(np.arange(0.0, s_fast, h), s_fast)
    lo_s, hi_s = edges[:-1], edges[1:]
    mass, width = contact.mass(lo_s, hi_s), hi_s - lo_s
    p_hi = contact.pdf(np.clip(contact.mean, lo_s, hi_s))
    p_lo = np.minimum(contact.pdf(lo_s), contact.pdf(hi_s))
    cap = np.minimum.reduce([np.full_like(hi_s, problem.v_max), np.sqrt(2.0 * a * hi_s),
                             np.sqrt(np.maximum(2.0 * a * (length - lo_s), 0.0))])
    # Speed intervals (v_k, v_{k+1}]: G bounded by its larger end, 1 / v by 1 / v_{k+1}; a cell
    # may use the intervals whose lower end is below its cap.
    v = np.concatenate([[0.0], problem.v_max * np.geomspace(V_LOW, 1.0, V_POINTS)])
    g = problem.impact.probability_within(v, problem.f_max)
    g_hi, v_top = np.maximum(g[:-1], g[1:]), v[1:]
    column = np.clip(np.searchsorted(v[:-1], cap, side="left"), 1, v_top.size) - 1
    # Phi(c) = max(0, max_{k <= K} [g_hi_k - c / v_top_k]): convex and non-increasing in c, so
    # its chords between grid points bound it from above, and Phi(c_last) bounds it past c_last.
    c = np.concatenate([[0.0], problem.v_max * np.geomspace(1e-8, 1e3, C_POINTS)])
    phi = np.maximum(np.maximum.accumulate(g_hi[None, :] - c[:, None] / v_top[None, :], axis=1), 0.0)

    def psi(p, lam):
        """psi_lambda(p) bounded from above, at each cell's density p (rows: lambda)."""
        with np.errstate(divide="ignore", over="ignore"):
            cc = np.minimum(np.where(p > 0, lam / np.where(p > 0, p, 1.0), c[-1]), c[-1])
        m = np.clip(np.searchsorted(c, cc, side="right") - 1, 0, c.size - 2)
        f = (cc - c[m]) / (c[m + 1] - c[m])
        return p * ((1.0 - f) * phi[m, column] + f * phi[m + 1, column])

    lam = float(np.max(p_hi)) * problem.v_max * np.geomspace(1e-7, 10.0, multipliers)[:, None]
    lo_v, hi_v = psi(p_lo, lam), psi(p_hi, lam)
    # psi / p = Phi(lambda / p) grows with p: int psi <= mass psi(p_hi) / p_hi; and psi is
    # convex in p: int psi <= the chord between (p_lo, psi(p_lo)) and (p_hi, psi(p_hi)).
    total = mass * hi_v / np.maximum(p_hi, 1e-300)
    dp = p_hi - p_lo
    with np.errstate(divide="ignore", invalid="ignore"):
        chord = width * lo_v + (mass - p_lo * width) / np.where(dp > 0, dp, 1.0) * (hi_v - lo_v)
    total = np.where(dp > 1e-9 * p_hi, np.minimum(total, chord), total)
    best = min(trivial, float(np.min(total.sum(axis=1) + lam[:, 0] * problem.tau_max)) + slack)
    return best
