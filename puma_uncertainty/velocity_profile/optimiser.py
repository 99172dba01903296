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

How the search spends its time (:func:`_search`): the pattern searches of both families run in
lock step, each round's candidates (and the next round's, should it fail: it does not move the
point) in one evaluation; a candidate is made only from the node where it leaves the fastest
profile and evaluated on the window of cells that hold the contact law
(:func:`.events.window_nodes`); of a grid, only the points whose upper bound reaches the lower
bound of the second best are evaluated (:func:`.events.window_bounds`).  The values are those of
the whole profiles to rounding, the decisions the same (test/test_velocity_profile_reference.py).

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

from .events import TOLERANCE, window_bounds, window_nodes, window_start, window_success
from .impact import ImpactModel
from .planner import PlanningProblem, ProfilePlan, _profile_events, best_constant_velocity, diagnose, fastest_profile
from .model import VelocityProfile, cell_times

__all__ = ["brake_profiles", "lagrangian_profiles", "plan_optimised", "project", "upper_bound"]

# Speed grid of the pointwise problem: geometric from V_LOW * v_max to v_max.
V_LOW, V_POINTS = 1e-3, 600
# The bound's capped cells merge this many speed intervals (V_POINTS a multiple of it).
MERGE = 4
# Smallest step of the hold speed in the refinement [m/s].
W_FLOOR = 2e-6
# Rounds of a pattern search evaluated at once (the round and those after it if it fails).
SPECULATE = 2
# Profiles made at once at most, and windows evaluated at once at most (larger arrays cost more in
# page faults than the extra calls; the scores do not depend on how a batch is split).
BATCH = 64
WINDOWS = 256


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
def _envelope(problem: PlanningProblem) -> tuple[np.ndarray, np.ndarray]:
    """(v^2, times) of the fastest feasible profile at the nodes (read-only): v_max, from rest at
    the start and to rest at the end at a_max, the bounds :func:`project` enforces."""
    h = problem.resolution
    ramp = 2.0 * problem.a_max * h * np.arange(problem.steps + 1)
    v2 = np.minimum(np.minimum(ramp, ramp[::-1]), problem.v_max**2)
    t = np.concatenate([[0.0], np.cumsum(cell_times(np.sqrt(v2), h))])
    v2.flags.writeable = t.flags.writeable = False
    return v2, t


def brake_profiles(problem: PlanningProblem, w: np.ndarray | float, x: np.ndarray | float, start: int = 0) -> np.ndarray:
    """Full speed, brake at a_max to ``w`` [m/s] reached at ``x`` [m], hold ``w`` (broadcast over
    w, x): the node speeds from node ``start`` on.

    The projection of that target in closed form (it brakes no harder than a_max, so the
    projection only caps it by the fastest profile); the same to rounding, without its scans."""
    s = _nodes(problem)[start:]
    w = np.asarray(w, dtype=float)[..., None]
    x = np.asarray(x, dtype=float)[..., None]
    v2 = np.maximum(x - s, 0.0)   # in place from here (the batches are large)
    v2 *= 2.0 * problem.a_max
    v2 += w**2
    np.minimum(v2, _envelope(problem)[0][start:], out=v2)
    return np.sqrt(np.maximum(v2, 0.0, out=v2), out=v2)


def _brake_start(problem: PlanningProblem, w: np.ndarray, x: np.ndarray) -> int:
    """A node up to which all brake profiles (w, x) are the fastest profile: their brake curve
    w^2 + 2 a (x - s) is above v_max^2 or above 2 a s there, two cells to spare for rounding."""
    a, w2 = problem.a_max, np.square(w)
    above_v_max = x - (problem.v_max**2 - w2) / (2.0 * a)
    above_ramp = np.minimum(x, (w2 + 2.0 * a * x) / (4.0 * a))
    limit = np.min(np.where(w >= problem.v_max, math.inf, np.maximum(above_v_max, above_ramp)))
    return int(min(max(math.floor(limit / problem.resolution) - 2, 0), problem.steps)) if limit < math.inf \
        else problem.steps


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


def _lagrangian(problem: PlanningProblem, multipliers: np.ndarray, shifts: np.ndarray, pw: _Pointwise,
                latest: int) -> tuple[int, np.ndarray]:
    """(start, node speeds from node ``start`` on) of :func:`lagrangian_profiles`, ``start`` (at
    most ``latest``) a node up to which all are the fastest pointwise profile sqrt(min(2 a s, c)).

    Their targets are the pointwise grid's last speed (c = its square, at most v_max^2) before
    node j0, where c = lambda / p rises above the grid's top; there :func:`project` is known in
    closed form: forwards the target capped by the start ramp, backwards capped by R - 2 a s, R
    the backward pass's minimum from j0 on (w + 2 a s is nondecreasing before j0).  So the
    scans run from j0 on only; the same profiles to rounding."""
    s = _nodes(problem)
    lam = np.asarray(multipliers, dtype=float)[..., None]
    shift = np.asarray(shifts, dtype=float)[..., None]
    shape = np.broadcast_shapes(lam.shape, shift.shape)[:-1]
    step = 2.0 * problem.a_max * problem.resolution
    ramp = step * np.arange(s.size)
    fast = float(pw.speeds(np.inf))
    c_fast = min(fast**2, problem.v_max**2)
    # Where c = lambda / p is above the pointwise grid's top the speed is its last: outside
    # z^2 <= 2 ln(c_top / (lambda sqrt(2 pi) std)) (half a std dev more: rounding).
    j0, j1 = 0, s.size
    contact = problem.contact
    if not contact.degenerate:
        top = 2.0 * math.log(pw.c[-1] / (math.sqrt(2.0 * math.pi) * contact.std)) - 2.0 * np.log(np.min(lam))
        reach = contact.std * (math.sqrt(max(float(top), 0.0)) + 0.5)
        j0, j1 = (int(j) for j in np.searchsorted(s, [contact.mean - reach - np.max(shift),
                                                        contact.mean + reach - np.min(shift)]))
    j0 = min(j0, s.size - 2)
    j1 = max(j1, j0)
    # y = min(target^2, v_max^2) - 2 a s from j0 on, after the forward pass's carry at j0 - 1.
    y = np.full(shape + (s.size - j0 + 1,), fast)
    p = _density(problem, s[j0:j1] + shift)
    with np.errstate(divide="ignore", over="ignore"):
        c = np.where(p > 0, lam / np.where(p > 0, p, 1.0), np.inf)
    y[..., 1:1 + j1 - j0] = pw.speeds(c)
    np.square(y, out=y)
    np.minimum(y, problem.v_max**2, out=y)
    y[..., -1] = 0.0
    if j0 == 0:
        y[..., 1] = 0.0
    y[..., 1:] -= ramp[j0:]
    y[..., 0] = min(0.0, c_fast - ramp[j0 - 1]) if j0 > 0 else np.inf
    np.minimum.accumulate(y, axis=-1, out=y)
    z = y[..., 1:]
    z += ramp[j0:]
    z += ramp[j0:]
    back = z[..., ::-1]
    np.minimum.accumulate(back, axis=-1, out=back)
    head = z[..., :1]
    # Before j0: min(2 a s, c, R - 2 a s); it is the fastest profile up to where R - 2 a s crosses it.
    cross = np.maximum((head - c_fast) / step, head / (2.0 * step))
    start = int(min(max(math.floor(float(np.min(cross))) - 2, 0), j0, latest))
    pre = np.minimum(np.minimum(ramp[start:j0], c_fast), head - ramp[start:j0])
    v2 = np.concatenate([np.broadcast_to(pre, shape + pre.shape[-1:]), z - ramp[j0:]], axis=-1)
    return start, np.sqrt(np.maximum(v2, 0.0, out=v2), out=v2)


@functools.lru_cache(maxsize=16)
def _fastest_times(problem: PlanningProblem, pw: _Pointwise) -> np.ndarray:
    """The node times of the fastest pointwise profile sqrt(min(2 a s, c)) (read-only)."""
    v = np.sqrt(np.minimum(2.0 * problem.a_max * problem.resolution * np.arange(problem.steps + 1),
                           min(float(pw.speeds(np.inf))**2, problem.v_max**2)))
    t = np.concatenate([[0.0], np.cumsum(cell_times(v, problem.resolution))])
    t.flags.writeable = False
    return t


def lagrangian_profiles(problem: PlanningProblem, multipliers: np.ndarray, shifts: np.ndarray,
                        pointwise: _Pointwise | None = None) -> np.ndarray:
    """Projected pointwise solutions (module docstring), shape multipliers.shape (broadcast with shifts) + (N + 1,)."""
    pw = _pointwise(problem.impact, problem.f_max, problem.v_max) if pointwise is None else pointwise
    return _lagrangian(problem, multipliers, shifts, pw, 0)[1]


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
    """Profiles of two parameters (``profiles``: parameter rows -> node speeds; ``windows``: ->
    their :func:`.events.window_nodes`), their grid, and the pattern search's first steps, floors
    and bounds."""

    profiles: Callable[[np.ndarray], np.ndarray]
    windows: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]
    grid: np.ndarray
    steps: np.ndarray
    floors: np.ndarray
    lower: np.ndarray
    upper: np.ndarray


def _search(problem: PlanningProblem, families: dict[str, _Family], starts: int = 2) -> dict[str, tuple[np.ndarray, float]]:
    """(parameters, Psi{S}) of each family's best profile: its grid scored, the best ``starts``
    points refined by :class:`_PatternSearch`; all families' profiles in one evaluation per round."""

    def score(rows: dict[str, list[np.ndarray]]) -> dict[str, list[np.ndarray]]:
        windows = [families[name].windows(np.concatenate(rs)) for name, rs in rows.items()]
        speeds, times = np.concatenate([w[0] for w in windows]), np.concatenate([w[1] for w in windows])
        values = np.concatenate([window_success(speeds[k:k + WINDOWS], times[k:k + WINDOWS], problem.resolution,
                                                problem.steps, problem.contact, problem.impact, problem.tau_max,
                                                problem.f_max) for k in range(0, speeds.shape[0], WINDOWS)])
        sizes = [r.shape[0] for rs in rows.values() for r in rs]
        parts = iter(np.split(values, np.cumsum(sizes)[:-1]))
        return {name: [next(parts) for _ in rs] for name, rs in rows.items()}

    def best_of(family: _Family) -> tuple[np.ndarray, np.ndarray]:
        """(rows, Psi{S}) of the ``starts`` best grid points: only the points whose upper bound
        reaches the lower bounds of ``starts`` others are evaluated (the others cannot be among
        them; ties go to the first point, as among all)."""
        speeds, times = family.windows(family.grid)
        args = (problem.resolution, problem.steps, problem.contact, problem.impact, problem.tau_max, problem.f_max)
        low, high = window_bounds(speeds, times, *args)
        keep = np.arange(low.size) if low.size <= starts else np.flatnonzero(high >= np.sort(low)[-starts])
        values = np.full(low.size, -math.inf)
        values[keep] = np.concatenate([window_success(speeds[part], times[part], *args)
                                       for part in (keep[i:i + WINDOWS] for i in range(0, keep.size, WINDOWS))])
        top = np.argsort(-values, kind="stable")[:starts]
        return family.grid[top], values[top]

    searches = {}
    for name, f in families.items():
        rows, values = best_of(f)
        searches[name] = [_PatternSearch(x, value, f.steps, f.floors, f.lower, f.upper) for x, value in zip(rows, values)]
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

    first = window_start(contact, h, problem.steps)

    def profiles(rows, start=0):
        # w reached at a node: between nodes the last braking cell runs above w (v^2 linear),
        # which costs up to ~1e-2 of Psi{S} at the low speeds where one cell spans 0 .. 0.045 m/s.
        return brake_profiles(problem, rows[:, 0], h * np.round(rows[:, 1] / h), start)

    def windows(rows):
        # In parts of similar x, each made from where its profiles leave the fastest profile.
        order = np.argsort(rows[:, 1], kind="stable")
        speeds, times = [], []
        for k in range(0, order.size, BATCH):
            part = rows[order[k:k + BATCH]]
            start = min(_brake_start(problem, part[:, 0], h * np.round(part[:, 1] / h)), first)
            v, t = window_nodes(profiles(part, start), h, contact, start, _envelope(problem)[1][start])
            speeds.append(v)
            times.append(t)
        out = np.empty((2, rows.shape[0], speeds[0].shape[-1]))
        out[0, order], out[1, order] = np.concatenate(speeds), np.concatenate(times)
        return out[0], out[1]

    return _Family(profiles, windows, np.column_stack([ww.ravel(), xx.ravel()]), np.array([w_step, 0.25 * spread]),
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

    first = window_start(contact, problem.resolution, problem.steps)
    times = _fastest_times(problem, pw)

    def windows(rows):
        # In parts (large arrays cost more in page faults than the extra calls), each made from
        # where its profiles leave the fastest pointwise profile.
        speeds, node_times = [], []
        for k in range(0, rows.shape[0], BATCH):
            start, v = _lagrangian(problem, np.exp(rows[k:k + BATCH, 0]), rows[k:k + BATCH, 1], pw, first)
            v, t = window_nodes(v, problem.resolution, contact, start, times[start])
            speeds.append(v)
            node_times.append(t)
        return np.concatenate(speeds), np.concatenate(node_times)

    return _Family(profiles, windows, np.column_stack([ll.ravel(), dd.ravel()]), np.array([0.5, 0.25 * spread]),
                   np.array([1e-3, problem.resolution]), np.array([log_lam[0] - 5.0, -3.0 * spread]),
                   np.array([log_lam[-1] + 3.0, 3.0 * spread]))


def plan_optimised(problem: PlanningProblem, grid: int = 16) -> ProfilePlan:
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
    plan = ProfilePlan("optimised", VelocityProfile(problem.resolution, v), _profile_events(problem, v),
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
    # phi at the cells' smallest and largest densities at once: the cells twice over.
    n = lo_s.size
    p_both, column, capped = np.concatenate([p_lo, p_hi]), np.tile(column, 2), np.concatenate([capped, capped + n])

    live = np.flatnonzero(p_both > 0.0)

    def envelope(p, lam):
        with np.errstate(divide="ignore", invalid="ignore"):
            x = np.where(lam[:, None] > 0, p[None, :] / np.where(lam[:, None] > 0, lam[:, None], 1.0), np.inf)
        k = np.searchsorted(hx, x)
        return np.where(lam[:, None] > 0, hs[k] * p[None, :] + hb[k] * lam[:, None], np.max(g_hi) * p[None, :])

    def phi(p, lam):
        # Where the density is 0 (most of a long approach) the same value for every cell.
        out = np.broadcast_to(envelope(np.zeros(1), lam), (lam.size, p.size)).copy()
        out[:, live] = envelope(p[live], lam)
        if capped.size:
            # Where the density is 0 the best allowed line is the fastest (1 / v smallest).
            top = column[capped] // MERGE
            zero = p[capped] == 0.0
            out[:, capped[zero]] = g_merged[top[zero]] * 0.0 - lam[:, None] * inv_merged[top[zero]]
            rest, top = capped[~zero], top[~zero]
            barred = np.arange(g_merged.size)[None, :] > top[:, None]
            slopes = g_merged[None, :] * p[rest][:, None]
            for i, value in enumerate(lam):   # lambda by lambda: small arrays
                lines = slopes - value * inv_merged[None, :]
                lines[barred] = -np.inf
                out[i, rest] = lines.max(axis=1)
        return out

    def bound(lam):
        both = phi(p_both, lam)
        lo_v, hi_v = both[:, :n], both[:, n:]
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
