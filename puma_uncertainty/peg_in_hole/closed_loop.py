"""Closed-loop peg-in-hole: after each move, re-plan the next direction from the belief.

A policy built on an executed-optimal plan (:func:`executed.plan_executed`).  Before move k every
trial holds a Gaussian belief N(mean, var I) of its position:

* at the start N(start, sigma_0^2 I);
* after a move, predicted: the mean moved noise-free (compliant) along the commanded direction,
  ``var + sigma_m^2 v dt``; where a position sensor is present (``sensor_sigma``), the measured
  position ``p + sensor_sigma e`` is fused in (the Gaussian product, ignoring the obstacles'
  truncation of the belief).  This is what the planner node receives on ``peg_in_hole/belief``.

The next direction is re-planned from that belief: the executed success probability of the
direction followed by the plan's remaining directions (held at the end), over candidates around the
plan's direction (``OFFSETS``), estimated over ``n_inner`` common random draws per belief (identical
beliefs share the draws of all their trials, up to ``MAX_INNER``); the best candidate that beats
the plan's direction by ``KEEP_Z`` paired standard errors is commanded, else the plan's.  A belief whose mean lies inside an obstacle, or whose predicted mean
made contact (no sensor), is not re-planned: the plan's direction is kept.  After the planned moves
each trial holds its last direction, as in :func:`trials.open_loop_trials`, whose random numbers it
shares (without a sensor and with all re-plans keeping the plan, the two give the same trials).
"""
from __future__ import annotations

import math

import numpy as np

from puma_uncertainty.peg_in_hole import compliance as cp
from puma_uncertainty.peg_in_hole.executed import CHUNK
from puma_uncertainty.peg_in_hole.geometry import Scene
from puma_uncertainty.peg_in_hole.trials import HOLD_MOVES, PegModel, TrialResults, execute, move, results, schedule

# candidate next directions around the plan's [rad]: the re-plan is local to the plan
OFFSETS = np.linspace(-0.5, 0.5, 11)
# a re-planned direction replaces the plan's only when better by this many paired standard errors
KEEP_Z = 2.0
# draws per re-plan: identical beliefs (no sensor) share the budget of all trials, up to this
MAX_INNER = 20_000


def replan_next(scene: Scene, model: PegModel, means: np.ndarray, variances: np.ndarray, tail: np.ndarray,
                n_inner: int = 200, seed: int = 0, hold_moves: int = HOLD_MOVES) -> tuple[np.ndarray, np.ndarray]:
    """For beliefs N(means[t], variances[t] I) (T beliefs), the next direction among ``tail[0] +
    OFFSETS`` followed by ``tail[1:]`` (the best of those beating ``tail[0]`` by ``KEEP_Z`` paired
    standard errors, else ``tail[0]``): (directions (T,), their estimated success (T,))."""
    means = np.asarray(means, dtype=float).reshape(-1, 2)
    sig = np.sqrt(np.asarray(variances, dtype=float).reshape(-1))
    tail = np.asarray(tail, dtype=float)
    rng = np.random.default_rng(seed)
    z0 = rng.standard_normal((n_inner, 2))
    noise = rng.standard_normal((len(tail) + hold_moves, n_inner, 2))
    cand = tail[0] + OFFSETS
    seqs = np.repeat(tail[None], len(cand), axis=0)
    seqs[:, 0] = cand
    sched = schedule(seqs, hold_moves)   # (O, H)
    o_n = len(cand) * n_inner
    rate = np.empty((len(means), len(cand)))
    margin = np.empty_like(rate)
    per = max(1, CHUNK // o_n)
    for t0 in range(0, len(means), per):
        m, s = means[t0:t0 + per], sig[t0:t0 + per]
        b = len(m)
        # rows ordered (belief, candidate, draw)
        p0 = (m[:, None, None, :] + s[:, None, None, None] * z0[None, None]).repeat(len(cand), axis=1)
        rows_sched = np.tile(np.repeat(sched, n_inner, axis=0), (b, 1))
        rows_noise = np.tile(noise, (1, b * len(cand), 1))
        res = execute(scene, model, p0.reshape(-1, 2), rows_sched, rows_noise)
        ok = res.success.reshape(b, len(cand), n_inner).astype(float)
        rate[t0:t0 + b] = ok.mean(axis=2)
        # paired on the common draws: a candidate must beat the plan's direction by KEEP_Z
        # standard errors of the difference (else the noise of n_inner draws picks the winner)
        diff = ok - ok[:, OFFSETS == 0.0]
        se = np.sqrt(np.maximum(diff.var(axis=2, ddof=1), 1.0 / n_inner) / n_inner)
        margin[t0:t0 + b] = diff.mean(axis=2) - KEEP_Z * se
    best = np.where(np.any(margin > 0, axis=1), np.argmax(np.where(margin > 0, rate, -1.0), axis=1),
                    int(np.argmax(OFFSETS == 0.0)))
    return cand[best], rate[np.arange(len(means)), best]


def closed_loop_trials(scene: Scene, model: PegModel, start: np.ndarray, directions: np.ndarray, n_trials: int,
                       seed: int, sensor_sigma: float | None = None, n_inner: int = 200,
                       hold_moves: int = HOLD_MOVES, sigma_0: float | None = None) -> TrialResults:
    """``n_trials`` closed-loop trials of the policy built on the plan ``directions`` (see the
    module docstring)."""
    start = scene.check_free(start, "start")
    directions = np.asarray(directions, dtype=float).reshape(-1)
    if len(directions) == 0 or not np.all(np.isfinite(directions)):
        raise ValueError(f"directions={directions.tolist()}: need at least one finite direction")
    if sensor_sigma is not None and not (math.isfinite(sensor_sigma) and sensor_sigma > 0):
        raise ValueError(f"sensor_sigma={sensor_sigma!r}: must be finite and > 0 (or None: no sensor)")
    n, k_n = int(n_trials), len(directions)
    s0 = model.sigma_0 if sigma_0 is None else float(sigma_0)
    rng = np.random.default_rng(seed)
    z0 = rng.standard_normal((n, 2))               # the draws of open_loop_trials, in its order
    noise = rng.standard_normal((k_n + hold_moves, n, 2))
    sensed = rng.standard_normal((k_n, n, 2))
    p0 = start + s0 * z0
    bad = scene.inside(p0)
    state = cp.MotionState.free(p0)
    state.mode[bad] = cp.ESCAPED
    moves = np.zeros(n, dtype=np.int64)
    belief = cp.MotionState.free(np.repeat(start[None], n, axis=0))   # the belief means, moved nominally
    var = np.full(n, s0 ** 2)
    planning = np.ones(n, dtype=bool)
    phi = np.full(n, directions[0])
    for k in range(k_n):
        phi = np.full(n, directions[k])
        ask = np.nonzero(planning & (state.mode != cp.STUCK) & ~bad & ~scene.inside(belief.pos))[0]
        if len(ask):
            # identical beliefs (no sensor) are re-planned once
            key, inverse = np.unique(np.column_stack([belief.pos[ask], var[ask]]), axis=0, return_inverse=True)
            inner = min(MAX_INNER, max(n_inner, n_inner * len(ask) // len(key)))
            chosen, _ = replan_next(scene, model, key[:, :2], key[:, 2], directions[k:], inner,
                                    seed=seed + 7919 * (k + 1), hold_moves=hold_moves)
            phi[ask] = chosen[inverse.reshape(-1)]
        if not move(scene, model, state, phi, noise[k], moves):
            break
        u = np.column_stack([np.cos(phi), np.sin(phi)])
        cp.advance(scene, model.mu, cp.resume(belief), u, np.full(n, model.v), np.full(n, model.dt))
        var = var + model.move_variance
        if sensor_sigma is None:
            planning &= belief.mode == cp.TIME_FREE
        else:
            measured = state.pos + sensor_sigma * sensed[k]
            post = 1.0 / (1.0 / var + 1.0 / sensor_sigma ** 2)
            mean = post[:, None] * (belief.pos / var[:, None] + measured / sensor_sigma ** 2)
            belief, var = cp.MotionState.free(mean), post
    for k in range(k_n, k_n + hold_moves):
        if not move(scene, model, state, phi, noise[k], moves):
            break
    return results(scene, state, moves, bad)
