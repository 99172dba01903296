"""A velocity-profile search over feasible profiles, and an upper bound on every feasible profile.

Feasible profiles.  Any target speed v*(s) is made feasible by :func:`project`: the largest
profile below it with v <= v_max, |d(v^2)/ds| <= 2 a_max (|dv/dt| <= a_max), at rest at both ends
(min-plus cones, two cumulative minima); so the limits hold by construction, to rounding.

Search (:func:`plan_optimised`).  Candidates from three families, each scored by the events'
Psi{S} (:mod:`.events`, to 1e-6):

* constant cruise speeds (ramped from rest; a noisy impact model only, see :func:`plan_optimised`);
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
           <= max_{S <= s_fast} int_0^S phi_lambda(p(s), s) ds + lambda tau_max,
    phi_lambda(p, s) = max_{0 < v <= v_cap(s)} [p G(v) - lambda / v],

v_cap(s) = min(v_max, sqrt(2 a_max s), sqrt(2 a_max (L - s))) and s_fast the length the
fastest profile reaches by tau_max.  Everything is bounded from above on grids: G on a speed
interval by its larger end (G is monotone in v), 1 / v by its value at the interval's top (then
phi is the upper envelope of lines in p); phi being convex in p, its integral over a cell
by the chord between the cell's smallest and largest density; S in a cell: that cell by the
chord of max(0, phi).  The minimum over a grid of lambda, plus the events' TOLERANCE (so that
it bounds the computed Psi{S} too), is the reported bound.  It drops the acceleration limits
past the start ramp and the end brake, so it is not tight (the gap is reported, not claimed
small).
"""
from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .events import TOLERANCE, window_nodes, window_success
from .impact import ImpactModel
from .planner import Plan, PlanningProblem, _evaluate, best_constant_velocity, diagnose, fastest_profile
from .model import VelocityProfile

__all__ = ["brake_profiles", "lagrangian_profiles", "plan_optimised", "project", "upper_bound"]

# Speed grid of the pointwise problem: geometric from V_LOW * v_max to v_max.
V_LOW, V_POINTS = 1e-3, 600
# The bound's capped cells merge this many speed intervals (V_POINTS a multiple of it).
MERGE = 4
# Smallest step of the hold speed in the refinement [m/s].
W_FLOOR = 2e-6
# Rounds of a pattern search evaluated at once (the round and those after it if it fails).
SPECULATE = 2
# Profiles evaluated at once at most (the scores do not depend on how a batch is split).
BATCH = 64


def project(problem: PlanningProblem, target: np.ndarray) -> np.ndarray:
    """The largest feasible profile (module docstring) below ``target`` (..., N + 1) [m/s]."""
    step = 2.0 * problem.a_max * problem.resolution
    w = np.square(np.asarray(target, dtype=float))
    np.minimum(w, problem.v_max**2, out=w)
    w[..., 0] = 0.0
    w[..., -1] = 0.0
    ramp = step * np.arange(w.shape[-1])
    # In place (the batches are large): w = ramp + cummin(w - ramp), then the same backwards.
    w -= ramp
    np.minimum.accumulate(w, axis=-1, out=w)
    w += ramp
    w += ramp
    back = w[..., ::-1]
    np.minimum.accumulate(back, axis=-1, out=back)
    w -= ramp
    return np.sqrt(np.maximum(w, 0.0, out=w), out=w)


def _nodes(problem: PlanningProblem) -> np.ndarray:
    return problem.resolution * np.arange(problem.steps + 1)


@functools.lru_cache(maxsize=16)
def _envelope(problem: PlanningProblem) -> np.ndarray:
    """v^2 of the fastest feasible profile at the nodes (read-only): v_max, from rest at the start
    and to rest at the end at a_max, the bounds :func:`project` enforces."""
    ramp = 2.0 * problem.a_max * problem.resolution * np.arange(problem.steps + 1)
    out = np.minimum(np.minimum(ramp, ramp[::-1]), problem.v_max**2)
    out.flags.writeable = False
    return out


def brake_profiles(problem: PlanningProblem, w: np.ndarray | float, x: np.ndarray | float) -> np.ndarray:
    """Full speed, brake at a_max to ``w`` [m/s] reached at ``x`` [m], hold ``w`` (broadcast over w, x).

    The projection of that target in closed form (it brakes no harder than a_max, so the
    projection only caps it by the fastest profile); the same to rounding, without its scans."""
    s = _nodes(problem)
    w = np.asarray(w, dtype=float)[..., None]
    x = np.asarray(x, dtype=float)[..., None]
    v2 = np.maximum(x - s, 0.0)   # in place from here (the batches are large)
    v2 *= 2.0 * problem.a_max
    v2 += w**2
    np.minimum(v2, _envelope(problem), out=v2)
    return np.sqrt(np.maximum(v2, 0.0, out=v2), out=v2)


class _Pointwise:
    """argmax_v [G(v) - c / v] on the speed grid, for c = lambda / p on a geometric grid."""

    def __init__(self, v_max: float, impact: ImpactModel, f_max: float) -> None:
        self.v = v_max * np.geomspace(V_LOW, 1.0, V_POINTS // 2)
        self.g = impact.probability_within(self.v, f_max)
        self.c = np.geomspace(1e-8, 1e2, 500) * v_max
        score = self.g[None, :] - self.c[:, None] / self.v[None, :]
        self.best = self.v[np.argmax(score, axis=1)]

    def speeds(self, c: np.ndarray) -> np.ndarray:
        i = np.clip(np.searchsorted(self.c, c), 0, self.c.size - 1)
        return self.best[i]


@functools.lru_cache(maxsize=16)
def _pointwise(impact: ImpactModel, f_max: float, v_max: float) -> _Pointwise:
    """:class:`_Pointwise` of the problems with this impact model and these limits (cached: the
    same for every request of a node)."""
    return _Pointwise(v_max, impact, f_max)


def _density(problem: PlanningProblem, s: np.ndarray) -> np.ndarray:
    contact = problem.contact
    if contact.degenerate:
        return np.where(np.abs(s - contact.mean) <= 0.5 * problem.resolution, 1.0 / problem.resolution, 0.0)
    return contact.pdf(s)


def lagrangian_profiles(problem: PlanningProblem, multipliers: np.ndarray, shifts: np.ndarray,
                        pointwise: _Pointwise | None = None) -> np.ndarray:
    """Projected pointwise solutions (module docstring), shape multipliers.shape (broadcast with shifts) + (N + 1,)."""
    pw = _pointwise(problem.impact, problem.f_max, problem.v_max) if pointwise is None else pointwise
    s = _nodes(problem)
    lam = np.asarray(multipliers, dtype=float)[..., None]
    shift = np.asarray(shifts, dtype=float)[..., None]
    # Where c = lambda / p is above the pointwise grid's top the speed is its last: outside
    # z^2 <= 2 ln(c_top / (lambda sqrt(2 pi) std)) (half a std dev more: rounding).
    j0, j1 = 0, s.size
    contact = problem.contact
    if not contact.degenerate:
        top = 2.0 * math.log(pw.c[-1] / (math.sqrt(2.0 * math.pi) * contact.std)) - 2.0 * np.log(np.min(lam))
        reach = contact.std * (math.sqrt(max(float(top), 0.0)) + 0.5)
        j0, j1 = np.searchsorted(s, [contact.mean - reach - np.max(shift), contact.mean + reach - np.min(shift)])
    target = np.full(np.broadcast_shapes(lam.shape, shift.shape)[:-1] + s.shape, pw.speeds(np.inf))
    p = _density(problem, s[j0:j1] + shift)
    with np.errstate(divide="ignore", over="ignore"):
        c = np.where(p > 0, lam / np.where(p > 0, p, 1.0), np.inf)
    target[..., j0:j1] = pw.speeds(c)
    return project(problem, target)


_DIRECTIONS = np.array([(i, j) for i in (-1, 0, 1) for j in (-1, 0, 1) if (i, j) != (0, 0)], dtype=float)


class _PatternSearch:
    """Maximise a score over two parameters from ``start`` (scored ``value``): try +-step on each
    coordinate and the diagonals at once, move to the best improvement (and double the steps, up
    to the first ones), else halve them down to ``floors``; stop when no step at its floor
    improves (or after ``rounds`` rounds).  Driven from outside (:meth:`trial`, then
    :meth:`update` with the trial's scores), so that several searches share each evaluation,
    and a round's failure can be followed in the same evaluation: a failed round leaves the point
    where it is and halves the steps, so the rounds after it are known in advance."""

    def __init__(self, start: np.ndarray, value: float, steps: np.ndarray, floors: np.ndarray, lower: np.ndarray,
                 upper: np.ndarray, rounds: int = 60) -> None:
        self.x, self.best = np.asarray(start, dtype=float), float(value)
        self.steps, self.floors, self.lower, self.upper = steps, floors, lower, upper
        self.step = np.asarray(steps, dtype=float).copy()
        self.rounds, self.done = rounds, False
        self.levels: list[tuple[np.ndarray, np.ndarray]] = []

    def trial(self, depth: int = 1) -> np.ndarray:
        """The rows of the next round and of the up to ``depth - 1`` rounds that follow it if it
        and they fail."""
        self.levels, step = [], self.step
        for _ in range(min(depth, self.rounds)):
            trial = np.minimum(np.maximum(self.x + _DIRECTIONS * step, self.lower), self.upper)
            self.levels.append((step, np.array(list(dict.fromkeys(map(tuple, trial.tolist()))))))   # no repeats
            if np.all(step <= self.floors):
                break   # a failure here ends the search
            step = np.maximum(step / 2.0, self.floors)
        return np.concatenate([rows for _, rows in self.levels])

    def update(self, values: np.ndarray) -> None:
        """Take the scores of :meth:`trial`'s rows: its rounds in turn, up to the first that moves."""
        for step, rows in self.levels:
            here, values = values[:rows.shape[0]], values[rows.shape[0]:]
            self.rounds -= 1
            k = int(np.argmax(here))
            if here[k] > self.best + 1e-12:
                self.x, self.best = rows[k], float(here[k])
                self.step = np.minimum(step * 2.0, self.steps)
                break
            if np.all(step <= self.floors):
                self.done = True
                break
            self.step = np.maximum(step / 2.0, self.floors)
            if self.rounds <= 0:
                break
        self.done = self.done or self.rounds <= 0


@dataclass
class _Family:
    """Profiles of two parameters (``profiles``: parameter rows -> node speeds), their grid, and the
    pattern search's first steps, floors and bounds."""

    profiles: Callable[[np.ndarray], np.ndarray]
    grid: np.ndarray
    steps: np.ndarray
    floors: np.ndarray
    lower: np.ndarray
    upper: np.ndarray


def _search(problem: PlanningProblem, families: dict[str, _Family], starts: int = 2) -> dict[str, tuple[np.ndarray, float]]:
    """(parameters, Psi{S}) of each family's best profile: its grid scored, the best ``starts``
    points refined by :class:`_PatternSearch`; all families' profiles in one evaluation per round."""

    h, contact = problem.resolution, problem.contact

    def score(rows: dict[str, list[np.ndarray]]) -> dict[str, list[np.ndarray]]:
        batches = [(name, r) for name, rs in rows.items() for r in rs]
        # Made in parts and cut down to their windows (large arrays cost more in page faults than
        # the extra calls), evaluated at once.
        windows = [window_nodes(families[name].profiles(r[i:i + BATCH]), h, contact)
                   for name, r in batches for i in range(0, r.shape[0], BATCH)]
        values = window_success(np.concatenate([w[0] for w in windows]), np.concatenate([w[1] for w in windows]), h,
                                problem.steps, contact, problem.impact, problem.tau_max, problem.f_max)
        out: dict[str, list[np.ndarray]] = {name: [] for name in rows}
        for (name, r), part in zip(batches, np.split(values, np.cumsum([r.shape[0] for _, r in batches])[:-1])):
            out[name].append(part)
        return out

    grid_values = score({name: [f.grid] for name, f in families.items()})
    searches = {name: [_PatternSearch(f.grid[k], grid_values[name][0][k], f.steps, f.floors, f.lower, f.upper)
                       for k in np.argsort(-grid_values[name][0], kind="stable")[:starts]]
                for name, f in families.items()}
    while True:
        active = {name: [s for s in ss if not s.done] for name, ss in searches.items()}
        active = {name: ss for name, ss in active.items() if ss}
        if not active:
            break
        values = score({name: [s.trial(SPECULATE) for s in ss] for name, ss in active.items()})
        for name, ss in active.items():
            for s, v in zip(ss, values[name]):
                s.update(v)
    best = {}
    for name, ss in searches.items():
        best[name] = (families[name].grid[0], -math.inf)
        for s in ss:
            if s.best > best[name][1]:
                best[name] = (s.x, s.best)
    return best


def _brake_family(problem: PlanningProblem, grid: int) -> _Family:
    """Brake profiles (w, x) on a grid of ``grid`` hold speeds w by 2 ``grid`` points x."""
    contact, length, v_max, h = problem.contact, problem.steps * problem.resolution, problem.v_max, problem.resolution
    spread = max(contact.std, h)
    w_grid, w_step = v_max * np.geomspace(0.02, 1.0, grid), 0.1 * v_max
    if not problem.impact.noisy and 0.0 < problem.v_safe < v_max:
        # Noise-free: holding below the safe speed only loses time, above it fails.
        w_grid, w_step = np.array([problem.v_safe]), 0.0
    ww, xx = np.meshgrid(w_grid, np.linspace(0.0, length, 2 * grid), indexing="ij")

    def profiles(rows):
        # w reached at a node: between nodes the last braking cell runs above w (v^2 linear),
        # which costs up to ~1e-2 of Psi{S} at the low speeds where one cell spans 0 .. 0.045 m/s.
        return brake_profiles(problem, rows[:, 0], h * np.round(rows[:, 1] / h))

    return _Family(profiles, np.column_stack([ww.ravel(), xx.ravel()]), np.array([w_step, 0.25 * spread]),
                   np.array([min(w_step, W_FLOOR), h]), np.array([1e-4 * v_max, 0.0]), np.array([v_max, length]))


def _lagrangian_family(problem: PlanningProblem, grid: int, pw: _Pointwise) -> _Family:
    """Lagrangian profiles (log lambda, delta) on a grid of ``grid`` multipliers by 5 shifts."""
    contact, v_max = problem.contact, problem.v_max
    spread = max(contact.std, problem.resolution)
    p_peak = float(_density(problem, np.array([contact.mean]))[0])
    log_lam = np.log(p_peak * v_max * np.geomspace(1e-6, 1.0, grid))
    ll, dd = np.meshgrid(log_lam, spread * np.linspace(-1.0, 1.0, 5), indexing="ij")

    def profiles(rows):
        return lagrangian_profiles(problem, np.exp(rows[:, 0]), rows[:, 1], pw)

    return _Family(profiles, np.column_stack([ll.ravel(), dd.ravel()]), np.array([0.5, 0.25 * spread]),
                   np.array([1e-3, problem.resolution]), np.array([log_lam[0] - 5.0, -3.0 * spread]),
                   np.array([log_lam[-1] + 3.0, 3.0 * spread]))


def plan_optimised(problem: PlanningProblem, grid: int = 16) -> Plan:
    """The best profile of the search of the module docstring, with :func:`upper_bound`.

    ``grid``: points per parameter of the families' grids (the refinement follows).  With a
    noise-free impact model the constant speeds (the best is v_safe: a brake profile with x = 0)
    and the Lagrangian profiles (speeds v_safe or v_max: brake profiles that speed up again where
    holding v_safe would still collect) are dominated by brake profiles, and not searched.
    """
    h = problem.resolution
    families = {"brake": _brake_family(problem, grid)}
    if problem.impact.noisy:
        pw = _pointwise(problem.impact, problem.f_max, problem.v_max)
        families["lagrangian"] = _lagrangian_family(problem, grid, pw)
    found = _search(problem, families)
    (w, x), psi = found["brake"]
    x = h * round(x / h)
    candidates = {"brake": (psi, brake_profiles(problem, w, x), (float(w), float(x)))}
    if problem.impact.noisy:
        constant = best_constant_velocity(problem, candidates=64)
        candidates["constant"] = (constant.success, constant.profile.v, (constant.constant_velocity,))
        (lam, delta), psi = found["lagrangian"]
        candidates["lagrangian"] = (psi, lagrangian_profiles(problem, math.exp(lam), delta, pw),
                                    (math.exp(lam), float(delta)))
    name = max(candidates, key=lambda key: candidates[key][0])
    v = candidates[name][1]
    plan = Plan("optimised", VelocityProfile(problem.resolution, v), _evaluate(problem, v),
                upper_bound=upper_bound(problem))
    plan.extras.update({key: (value[0], value[2]) for key, value in candidates.items()}, family=name)
    plan.reason = diagnose(problem, plan)
    return plan


def _upper_hull(slope: np.ndarray, intercept: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Upper envelope of the lines y = slope x + intercept: (its lines' slopes, intercepts, and
    the x where each line after the first takes over)."""
    hull: list[int] = []
    for k in np.lexsort((intercept, slope)):
        if hull and slope[hull[-1]] == slope[k]:
            hull.pop()     # the same slope, a lower intercept (sorted)
        while len(hull) >= 2:
            i, j = hull[-2], hull[-1]
            # j is never on top when k overtakes i no later than j does
            if (intercept[i] - intercept[k]) * (slope[j] - slope[i]) <= (intercept[i] - intercept[j]) * (slope[k] - slope[i]):
                hull.pop()
            else:
                break
        hull.append(int(k))
    s, b = slope[hull], intercept[hull]
    return s, b, (b[:-1] - b[1:]) / (s[1:] - s[:-1])


@functools.lru_cache(maxsize=16)
def _speed_lines(impact: ImpactModel, f_max: float, v_max: float) -> tuple:
    """The bound's speed intervals (v_k, v_{k+1}] (``v``): G bounded by its larger end (``g_hi``),
    1 / v by 1 / v_{k+1} (``inv_v``); the upper envelope (:func:`_upper_hull`) of the lines
    phi = p g_hi_k - lambda inv_v_k in x = p / lambda; and the intervals merged by MERGE (G by
    the largest, 1 / v by the top's).  The same for every request of a node, hence cached."""
    v = np.concatenate([[0.0], v_max * np.geomspace(V_LOW, 1.0, V_POINTS)])
    g = impact.probability_within(v, f_max)
    g_hi, inv_v = np.maximum(g[:-1], g[1:]), 1.0 / v[1:]
    return (v, g_hi, inv_v, _upper_hull(g_hi, -inv_v), g_hi.reshape(-1, MERGE).max(axis=1),
            inv_v.reshape(-1, MERGE).min(axis=1))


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
    theta = np.where(p_hi > p_lo, np.clip((mass / width - p_lo) / np.where(p_hi > p_lo, p_hi - p_lo, 1.0), 0.0, 1.0),
                     1.0)
    cap = np.minimum.reduce([np.full_like(hi_s, problem.v_max), np.sqrt(2.0 * a * hi_s),
                             np.sqrt(np.maximum(2.0 * a * (length - lo_s), 0.0))])
    v, g_hi, inv_v, (hs, hb, hx), g_merged, inv_merged = _speed_lines(problem.impact, problem.f_max, problem.v_max)
    column = np.clip(np.searchsorted(v[:-1], cap, side="left"), 1, inv_v.size) - 1
    capped = np.flatnonzero(column < inv_v.size - 1)

    # phi(p) = max_k [p g_hi_k - lambda / v_k]: over all intervals by their upper envelope in
    # x = p / lambda; the capped cells (start ramp, end brake, where a cell may use only the
    # intervals whose lower end is below its cap) directly, on the merged intervals.
    def phi(p, lam):
        with np.errstate(divide="ignore", invalid="ignore"):
            x = np.where(lam[:, None] > 0, p[None, :] / np.where(lam[:, None] > 0, lam[:, None], 1.0), np.inf)
        k = np.searchsorted(hx, x)
        out = np.where(lam[:, None] > 0, hs[k] * p[None, :] + hb[k] * lam[:, None], np.max(g_hi) * p[None, :])
        if capped.size:
            barred = np.arange(g_merged.size)[None, :] > column[capped, None] // MERGE
            slopes = g_merged[None, :] * p[capped][:, None]
            for i, value in enumerate(lam):   # lambda by lambda: small arrays
                lines = slopes - value * inv_merged[None, :]
                lines[barred] = -np.inf
                out[i, capped] = lines.max(axis=1)
        return out

    def bound(lam):
        lo_v, hi_v = phi(p_lo, lam), phi(p_hi, lam)
        # phi is convex in p: its integral over a cell is at most the chord's (theta: where the
        # cell's mean density lies between its smallest and largest); the same for max(0, phi).
        cell = width * ((1.0 - theta) * lo_v + theta * hi_v)
        part = width * ((1.0 - theta) * np.maximum(lo_v, 0.0) + theta * np.maximum(hi_v, 0.0))
        # s_tau in cell c + 1: the whole cells before it, the part of cell c + 1 at most max(0, phi).
        before = np.concatenate([np.zeros((lam.size, 1)), np.cumsum(cell, axis=1)[:, :-1]], axis=1)
        return np.max(before + part, axis=1) + lam * problem.tau_max

    # Convex in lambda (a max of sums of maxima of affine functions): a log grid, then a linear
    # grid between the neighbours of its best point.
    lam = float(np.max(p_hi)) * problem.v_max * np.concatenate([[0.0], np.geomspace(1e-6, 10.0, multipliers // 2 - 1)])
    values = bound(lam)
    k = int(np.argmin(values))
    fine = np.linspace(lam[max(k - 1, 0)], lam[min(k + 1, lam.size - 1)], multipliers // 2)
    best = min(float(np.min(values)), float(np.min(bound(fine))))
    return min(trivial, best + slack)
