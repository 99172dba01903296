"""Whole peg-in-hole trials under the continuous uncertainty model, vectorised over trials.

Model (eq. 6–7 in this project's sigma convention, see docs/ARCHITECTURE.md):

* the start is drawn from ``N(q_0, sigma_0^2 I)`` (``sigma_0``: initial std [m]);
* move k commands the direction ``phi_k`` at speed ``v`` for ``dt`` seconds.  Its displacement
  target is ``v dt (cos phi_k, sin phi_k) + sigma_m sqrt(v dt) z_k``, ``z_k ~ N(0, I)``, so each
  move adds the control variance ``sigma_m^2 ||v|| dt`` per axis (``sigma_m`` [m^(1/2)]; the
  paper's peg-in-hole ``sigma^m = 0.03`` is ``sigma_m = sqrt(0.03)``);
* the robot is aimed at that target: it moves along the effective direction
  ``u_k = target / |target|`` at speed ``|target| / dt`` (the paper's "aimed towards q'"), and
  the contact is compliant (:mod:`compliance`) with friction coefficient ``mu``;
* after the planned moves the last direction is held (``hold_moves`` more moves, fresh noise
  each) until the robot sticks.  A trial terminates when the robot first sticks (the guarded
  move's termination predicate) and **succeeds iff it sticks on the goal edge**.  A start drawn
  inside an obstacle is a failure (reported in ``start_in_obstacle``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from puma_uncertainty.peg_in_hole import compliance as cp
from puma_uncertainty.peg_in_hole.geometry import Scene

# moves the last direction is held after a plan's planned moves (the guarded move's budget)
HOLD_MOVES = 10


@dataclass(frozen=True)
class PegModel:
    """Uncertainty and motion parameters of the 2-D task.

    sigma_0: initial position std [m] (the paper's sigma = 0.1); sigma_m: control noise
    [m^(1/2)], variance sigma_m^2 v dt per move; v [m/s] > 0; dt [s] > 0; mu >= 0.
    """

    sigma_0: float = 0.1
    sigma_m: float = math.sqrt(0.03)
    v: float = 1.0
    dt: float = 1.0
    mu: float = 0.5

    def __post_init__(self) -> None:
        for name in ("sigma_0", "sigma_m", "v", "dt", "mu"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"{name}={value!r}: must be a finite number")
        if self.v <= 0:
            raise ValueError(f"v={self.v!r}: the speed must be > 0")
        if self.dt <= 0:
            raise ValueError(f"dt={self.dt!r}: the move duration must be > 0")
        if self.mu < 0:
            raise ValueError(f"mu={self.mu!r}: the friction coefficient must be >= 0")
        if self.sigma_0 < 0 or self.sigma_m < 0:
            raise ValueError(f"sigma_0={self.sigma_0!r}, sigma_m={self.sigma_m!r}: must be >= 0")

    @property
    def step(self) -> float:
        """Nominal length of one move, v dt [m]."""
        return self.v * self.dt

    @property
    def move_variance(self) -> float:
        """Variance added per axis by one move, sigma_m^2 v dt [m^2]."""
        return self.sigma_m ** 2 * self.v * self.dt


@dataclass
class TrialResults:
    success: np.ndarray          # (n,) bool: stuck on the goal edge
    final: np.ndarray            # (n, 2) final position
    mode: np.ndarray             # (n,) terminal compliance mode (STUCK, TIME_FREE, ...)
    moves: np.ndarray            # (n,) number of moves executed
    start_in_obstacle: np.ndarray

    @property
    def rate(self) -> float:
        return float(np.mean(self.success))

    @property
    def se(self) -> float:
        return float(binomial_se(self.rate, len(self.success)))


def binomial_se(p: float | np.ndarray, n: int) -> np.ndarray:
    """Standard error of a Bernoulli mean over n draws, p(1 - p) floored at 1/n (as if one
    success, or failure, had been drawn: 0 and 1 are not reported as exact)."""
    p = np.asarray(p, dtype=float)
    return np.sqrt(np.maximum(p * (1 - p), 1.0 / n) / n)


def open_loop_trials(scene: Scene, model: PegModel, start: np.ndarray, directions: np.ndarray,
                    n_trials: int, rng: np.random.Generator | int, hold_moves: int = HOLD_MOVES,
                    initial_sigma: float | None = None) -> TrialResults:
    """Run ``n_trials`` open-loop trials of the direction sequence ``directions`` [rad].

    ``directions``: (K,) for all trials, or (n_trials, K) one sequence per trial.  The random
    numbers are drawn up front (start, then one pair per move and trial), so two calls with the
    same seed and ``n_trials`` share them whatever the directions: common random numbers.
    """
    rng = np.random.default_rng(rng)
    n = int(n_trials)
    if n < 1:
        raise ValueError(f"n_trials={n_trials!r}: must be >= 1")
    directions = np.asarray(directions, dtype=float)
    if directions.ndim == 1:
        directions = np.broadcast_to(directions, (n, len(directions)))
    if directions.ndim != 2 or directions.shape[0] != n or directions.shape[1] == 0 \
            or not np.all(np.isfinite(directions)):
        raise ValueError(f"directions shape {directions.shape}: need (K,) or (n_trials, K) finite directions, K >= 1")
    start = np.asarray(start, dtype=float)
    sigma0 = model.sigma_0 if initial_sigma is None else float(initial_sigma)
    sched = schedule(directions, hold_moves)
    z0 = rng.standard_normal((n, 2))
    noise = rng.standard_normal((sched.shape[1], n, 2))
    return execute(scene, model, start + sigma0 * z0, sched, noise)


def schedule(directions: np.ndarray, hold_moves: int) -> np.ndarray:
    """Direction sequences (n, K) followed by ``hold_moves`` repeats of their last: (n, K + hold)."""
    return np.concatenate([directions, np.repeat(directions[:, -1:], hold_moves, axis=1)], axis=1)


def execute(scene: Scene, model: PegModel, p0: np.ndarray, sched: np.ndarray, noise: np.ndarray) -> TrialResults:
    """Run trials from the starts ``p0`` (n, 2) through the move schedule ``sched`` (n, H) [rad]
    (planned moves, then the held ones) with the standard-normal move noise ``noise`` (H, n, 2)."""
    n = len(p0)
    bad = scene.inside(p0)
    state = cp.MotionState.free(p0)
    state.mode[bad] = cp.ESCAPED  # terminal: counted as failure
    moves = np.zeros(n, dtype=np.int64)
    for k in range(sched.shape[1]):
        if not move(scene, model, state, sched[:, k], noise[k], moves):
            break
    return results(scene, state, moves, bad)


def move(scene: Scene, model: PegModel, state: cp.MotionState, phi: np.ndarray, noise: np.ndarray,
         moves: np.ndarray) -> bool:
    """One move of every trial not yet stuck (nor failed at the start): direction ``phi`` (n,),
    standard-normal noise ``noise`` (n, 2); ``state`` and the move counts updated in place.
    False when no trial was left to move."""
    live = np.nonzero((state.mode != cp.STUCK) & (state.mode != cp.ESCAPED))[0]
    if len(live) == 0:
        return False
    scale = model.sigma_m * math.sqrt(model.step)
    phi = phi[live]
    target = model.step * np.column_stack([np.cos(phi), np.sin(phi)]) + scale * noise[live]
    dist = np.linalg.norm(target, axis=1)
    u = target / np.maximum(dist, 1e-300)[:, None]
    sub = cp.resume(state.subset(live))
    cp.advance(scene, model.mu, sub, u, dist / model.dt, np.full(len(live), model.dt))
    state.assign(live, sub)
    moves[live] += 1
    return True


def results(scene: Scene, state: cp.MotionState, moves: np.ndarray, bad: np.ndarray) -> TrialResults:
    """The verdicts of finished trials: success iff stuck on the goal edge."""
    success = (state.mode == cp.STUCK) & scene.on_goal(state.pos) & ~bad
    return TrialResults(success=success, final=state.pos, mode=state.mode, moves=moves, start_in_obstacle=bad)
