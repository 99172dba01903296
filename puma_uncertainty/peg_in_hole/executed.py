"""Plans chosen on what is executed: the whole plan's success probability, optimised over directions.

The per-step planner (:func:`optimiser.plan_path`) maximises eq. 8 at each nominal waypoint, with
the start and end points of a move drawn independently as the paper writes it.  What is executed
is correlated: a move ends at start + step + noise, then compliance, and the next move starts
where that one ended (:func:`trials.open_loop_trials`).  Here the criterion is that execution:

    J(phi_1 .. phi_K) = P{the plan, executed from N(start, sigma_0^2 I), the last direction held
                          for ``HOLD_MOVES`` more moves, ends stuck on the goal edge}

estimated by Monte Carlo with common random numbers (:class:`ExecutedObjective`: one set of draws
for every candidate sequence, so differences between candidates carry little noise), and
maximised by :func:`plan_executed`: the eq. 8 plan (one move longer, the last direction repeated)
and the straight-to-goal direction as starting points, coordinate-wise sweeps of a global grid
over [-pi, pi) for each direction in turn (until a sweep improves nothing), then safeguarded
Newton steps on central differences of the CRN estimate (a step only while the Hessian is
negative definite, within one grid spacing, and not lowering J).  This is a local optimum of a
noisy objective, not a certified global one; its optimisation estimate is biased upwards by the
selection, so the prediction to quote is an independent one (:func:`optimiser.predict_plan_success`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from puma_uncertainty.peg_in_hole import compliance as cp
from puma_uncertainty.peg_in_hole import optimiser as op
from puma_uncertainty.peg_in_hole.geometry import Scene
from puma_uncertainty.peg_in_hole.trials import HOLD_MOVES, PegModel, binomial_se, move, results

# trials per vectorised call: (candidates x samples) motions in lock-step, bounded for memory
CHUNK = 200_000


@dataclass
class ExecutedObjective:
    """J(directions) over ``n`` executed trials with one fixed set of random numbers.

    The draws are those of ``open_loop_trials(scene, model, start, directions, n, seed,
    initial_sigma=sigma_0)`` (start first, then one pair per move and trial), so
    ``evaluate(d)[0]`` is that call's rate, for any ``d`` of length ``horizon``.
    """

    scene: Scene
    model: PegModel
    start: np.ndarray
    sigma_0: float
    horizon: int
    n: int = 2000
    seed: int = 0
    hold_moves: int = HOLD_MOVES
    fd_step: float = 0.05

    def __post_init__(self) -> None:
        self.start = self.scene.check_free(self.start, "start")
        if not (math.isfinite(self.sigma_0) and self.sigma_0 >= 0):
            raise ValueError(f"sigma_0={self.sigma_0!r}: must be finite and >= 0")
        if int(self.horizon) < 1 or int(self.n) < 2:
            raise ValueError(f"horizon={self.horizon!r}, n={self.n!r}: need horizon >= 1, n >= 2")
        rng = np.random.default_rng(self.seed)
        z0 = rng.standard_normal((self.n, 2))
        self.noise = rng.standard_normal((self.horizon + self.hold_moves, self.n, 2))
        self.p0 = self.start + self.sigma_0 * z0

    def successes(self, seqs: np.ndarray) -> np.ndarray:
        """(C, n) bool: trial i of candidate sequence c (of ``seqs`` (C, horizon)) succeeds."""
        seqs = np.atleast_2d(np.asarray(seqs, dtype=float))
        if seqs.shape[1] != self.horizon or not np.all(np.isfinite(seqs)):
            raise ValueError(f"directions shape {seqs.shape}: need (C, {self.horizon}) finite directions")
        # the moves before the first column where the candidates differ are the same for all:
        # run them once on the n trials, then copy the states for each candidate
        same = np.all(seqs == seqs[:1], axis=0)
        k0 = self.horizon - 1 if np.all(same) else int(np.argmin(same))
        state = cp.MotionState.free(self.p0)
        bad = self.scene.inside(self.p0)
        state.mode[bad] = cp.ESCAPED
        moves = np.zeros(self.n, dtype=np.int64)
        for k in range(k0):
            move(self.scene, self.model, state, np.full(self.n, seqs[0, k]), self.noise[k], moves)
        out = np.empty((len(seqs), self.n), dtype=bool)
        per = max(1, CHUNK // self.n)
        for c0 in range(0, len(seqs), per):
            block = seqs[c0:c0 + per]
            c = len(block)
            rows = np.tile(np.arange(self.n), c)
            sub, sub_moves = state.subset(rows), moves[rows]
            for k in range(k0, self.horizon + self.hold_moves):
                phi = np.repeat(block[:, min(k, self.horizon - 1)], self.n)
                if not move(self.scene, self.model, sub, phi, self.noise[k][rows], sub_moves):
                    break
            out[c0:c0 + c] = results(self.scene, sub, sub_moves, bad[rows]).success.reshape(c, self.n)
        return out

    def evaluate(self, seqs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(J, binomial standard error) of each candidate sequence."""
        psi = self.successes(seqs).mean(axis=1)
        return psi, binomial_se(psi, self.n)

    def derivatives(self, phi: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        """(J, gradient, Hessian) at ``phi`` by central differences of step ``fd_step`` on the CRN
        estimate (one vectorised call: 1 + 2K + 2K(K-1) sequences)."""
        phi = np.asarray(phi, dtype=float)
        k_n, h = self.horizon, self.fd_step
        eye = h * np.eye(k_n)
        pairs = [(a, b) for a in range(k_n) for b in range(a + 1, k_n)]
        seqs = [phi] + [phi + s * eye[a] for a in range(k_n) for s in (1, -1)]
        seqs += [phi + sa * eye[a] + sb * eye[b] for a, b in pairs for sa in (1, -1) for sb in (1, -1)]
        f = self.evaluate(np.array(seqs))[0]
        f0, fp, fm = f[0], f[1:1 + 2 * k_n:2], f[2:2 + 2 * k_n:2]
        grad = (fp - fm) / (2 * h)
        hess = np.diag((fp - 2 * f0 + fm) / h ** 2)
        for m, (a, b) in enumerate(pairs):
            pp, pm, mp, mm = f[1 + 2 * k_n + 4 * m: 5 + 2 * k_n + 4 * m]
            hess[a, b] = hess[b, a] = (pp - pm - mp + mm) / (4 * h * h)
        return float(f0), grad, hess


@dataclass
class ExecutedPlan(op.Plan):
    """A :class:`optimiser.Plan` chosen on the executed criterion.  ``psi``/``se``: its
    optimisation-sample estimate of J (selection-biased upwards); ``step_psi``/``step_se``/
    ``decisions`` are empty (there is no per-step criterion); ``reference``: the eq. 8 plan it
    started from."""

    psi: float = math.nan
    se: float = math.nan
    reference: op.Plan | None = None


def nominal_path(scene: Scene, model: PegModel, start: np.ndarray,
                 directions: np.ndarray) -> tuple[np.ndarray, bool]:
    """Noise-free execution of ``directions``: (waypoints: start, the start of each later move,
    the rest point after holding the last direction; whether the rest point is stuck on the goal)."""
    state = cp.MotionState.free(np.asarray(start, dtype=float)[None])
    points = [state.pos[0].copy()]
    for phi in directions:
        if int(state.mode[0]) != cp.STUCK:
            u = np.array([[math.cos(phi), math.sin(phi)]])
            cp.advance(scene, model.mu, cp.resume(state), u, np.array([model.v]), np.array([model.dt]))
        points.append(state.pos[0].copy())
    if int(state.mode[0]) != cp.STUCK:
        cp.final_rest(scene, model.mu, state, float(directions[-1]))
    points[-1] = state.pos[0].copy()
    on_goal = bool(int(state.mode[0]) == cp.STUCK and scene.on_goal(state.pos)[0])
    return np.array(points), on_goal


def optimise(objective: ExecutedObjective, starts: np.ndarray, n_grid: int = 72, max_sweeps: int = 3,
             newton_iters: int = 4) -> tuple[np.ndarray, float, float]:
    """Maximise ``objective`` from the best of ``starts`` (S, K): grid sweeps, then Newton.
    Returns (directions, J, se) on the objective's own sample."""
    psi, _ = objective.evaluate(starts)
    best = np.array(starts[int(np.argmax(psi))], dtype=float)
    f_best = float(psi.max())
    phis = op.grid(n_grid)
    for _ in range(max_sweeps):
        improved = False
        for k in range(objective.horizon):
            cand = np.repeat(best[None], n_grid, axis=0)
            cand[:, k] = phis
            f, _ = objective.evaluate(cand)
            j = int(np.argmax(f))
            if f[j] > f_best:          # strictly better on the common sample
                best, f_best, improved = cand[j].copy(), float(f[j]), True
        if not improved:
            break
    spacing = 2 * math.pi / n_grid
    for _ in range(newton_iters):
        _, grad, hess = objective.derivatives(best)
        if not (np.all(np.isfinite(hess)) and np.all(np.linalg.eigvalsh(hess) < 0)):
            break
        step = -np.linalg.solve(hess, grad)
        norm = float(np.linalg.norm(step))
        if norm > spacing:
            step *= spacing / norm
        cand = np.asarray(op.wrap(best + step), dtype=float)
        f_new = float(objective.evaluate(cand)[0][0])
        if f_new < f_best:
            break
        best, f_best = cand, f_new
        if norm < 1e-4:
            break
    return best, f_best, float(binomial_se(f_best, objective.n))


def plan_executed(scene: Scene, model: PegModel, start: np.ndarray, sigma_0: float | None = None,
                  n_samples: int = 2000, seed: int = 0, horizon: int | None = None, n_grid: int = 72,
                  max_steps: int = 6, reference: op.Plan | None = None, estimator: str = "ring",
                  reference_samples: int = 10_000) -> ExecutedPlan:
    """The executed-optimal plan from ``start`` (see the module docstring).

    ``reference``: the eq. 8 plan to start from (planned here with ``estimator`` and
    ``reference_samples`` when None); ``horizon``: the number of planned moves (default: the
    reference's plus one, at most ``max_steps``).
    """
    q = scene.check_free(start, "start")
    s0 = model.sigma_0 if sigma_0 is None else float(sigma_0)
    if reference is None:
        reference = op.plan_path(scene, model, q, estimator=estimator, n_samples=reference_samples, seed=seed,
                                 max_steps=max_steps, n_grid=n_grid, sigma_0=s0)
    k_n = int(horizon) if horizon is not None else min(max_steps, len(reference.directions) + 1)
    if k_n < 1:
        raise ValueError(f"horizon={horizon!r}: must be >= 1")
    ref = reference.directions[:k_n]
    ref = np.concatenate([ref, np.full(k_n - len(ref), ref[-1])])
    straight = np.full(k_n, op.straight_directions(scene, q)[0])
    objective = ExecutedObjective(scene, model, q, s0, k_n, n=n_samples, seed=seed + 1)
    directions, psi, se = optimise(objective, np.array([ref, straight]), n_grid=n_grid)
    waypoints, on_goal = nominal_path(scene, model, q, directions)
    sigmas = np.sqrt(s0 ** 2 + np.arange(k_n + 1) * model.move_variance)
    return ExecutedPlan(waypoints, directions, sigmas, np.zeros(0), np.zeros(0), [], on_goal,
                        psi=psi, se=se, reference=reference)
