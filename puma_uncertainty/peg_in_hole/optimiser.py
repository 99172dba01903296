"""Choosing directions: global grid search over phi, Newton refinement, multi-step plans.

The appendix maximises Psi(phi) by Newton's method on dPsi/dphi = 0 and warns that Newton
finds a local extremum; so :func:`best_direction` first evaluates Psi on a grid over
[-pi, pi), then refines the best grid point by safeguarded Newton steps (a step is taken
only while the curvature is negative, stays within one grid spacing, and does not lower Psi;
derivatives analytic for the paper's estimator, central differences of the common-random-
number estimate for the sampling one).

:func:`plan_path` chains decisions A -> B -> C -> ...: at step k the robot is believed at the
nominal waypoint ``q_k`` with std ``sigma_k = sqrt(sigma_0^2 + k sigma_m^2 v dt)``; the next
waypoint is the noise-free compliant result of the chosen move.  The plan ends at the first
move whose nominal motion makes contact (its direction is then held until the robot sticks) or
after ``max_steps`` moves.  When no direction shows any success (Psi = 0 on the whole grid: the
obstacle is out of reach of this move's uncertainty) the criterion is evaluated for a longer
horizon (h moves in the same direction, h = 2 .. max_horizon), and if that still shows nothing
the step heads for the goal's midpoint (``Decision.fallback``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from puma_uncertainty.peg_in_hole import compliance as cp
from puma_uncertainty.peg_in_hole.geometry import Scene
from puma_uncertainty.peg_in_hole.success import make_estimator
from puma_uncertainty.peg_in_hole.trials import HOLD_MOVES, PegModel, TrialResults, open_loop_trials


def wrap(phi: float | np.ndarray) -> float | np.ndarray:
    """Angle(s) into [-pi, pi)."""
    return (np.asarray(phi) + math.pi) % (2 * math.pi) - math.pi


@dataclass
class Decision:
    phi: float
    psi: float
    se: float
    grid_phi: np.ndarray
    grid_psi: np.ndarray
    grid_se: np.ndarray
    newton: list[float] = field(default_factory=list)
    fallback: bool = False
    horizon: int = 1


def grid(n_grid: int) -> np.ndarray:
    return -math.pi + 2 * math.pi * np.arange(n_grid) / n_grid


def best_direction(estimator, n_grid: int = 72, newton_iters: int = 6,
                   fallback_phi: float | None = None) -> Decision:
    """Global grid search over [-pi, pi) refined by safeguarded Newton steps."""
    phis = grid(n_grid)
    psi, se = estimator.evaluate(phis)
    if not np.any(psi > 0):
        if fallback_phi is None:
            return Decision(float(phis[0]), 0.0, 0.0, phis, psi, se)
        f_psi, f_se = estimator.evaluate(np.array([fallback_phi]))
        return Decision(float(wrap(fallback_phi)), float(f_psi[0]), float(f_se[0]), phis, psi, se, fallback=True)
    # ties (CRN plateaus): take the middle of the widest run of maximal values
    top = np.nonzero(psi >= psi.max() - 1e-15)[0]
    k = int(top[len(top) // 2])
    phi, best, spacing = float(phis[k]), float(psi[k]), 2 * math.pi / n_grid
    path = [phi]
    for _ in range(newton_iters):
        f, d1, d2 = estimator.derivatives(phi)
        if not (d2 < 0 and math.isfinite(d1)):
            break
        step = float(np.clip(-d1 / d2, -spacing, spacing))
        cand = float(wrap(phi + step))
        f_new = float(estimator.evaluate(np.array([cand]))[0][0])
        if f_new < best:
            break
        phi, best = cand, f_new
        path.append(phi)
        if abs(step) < 1e-4:
            break
    f, s = estimator.evaluate(np.array([phi]))
    return Decision(phi, float(f[0]), float(s[0]), phis, psi, se, newton=path)


@dataclass
class Plan:
    """Waypoints A, B, ... (nominal), directions of the moves, std at each waypoint, per-step Psi.

    ``waypoints[k]`` is where move k starts, ``directions[k]`` its direction; the last direction
    is held until the robot sticks; ``waypoints[-1]`` is the nominal rest point.
    """

    waypoints: np.ndarray
    directions: np.ndarray
    sigmas: np.ndarray
    step_psi: np.ndarray
    step_se: np.ndarray
    decisions: list[Decision]
    rest_on_goal: bool

    def as_dict(self) -> dict:
        return {"waypoints": self.waypoints.tolist(), "directions": self.directions.tolist(),
                "sigmas": self.sigmas.tolist(), "step_psi": self.step_psi.tolist(),
                "step_se": self.step_se.tolist(), "rest_on_goal": self.rest_on_goal}


def decide(scene: Scene, model: PegModel, q: np.ndarray, sigma_t: float, estimator: str = "ring",
           n_samples: int = 10_000, seed: int = 0, n_grid: int = 72, newton_iters: int = 6,
           max_horizon: int = 4) -> Decision:
    """One direction decision at belief N(q, sigma_t^2 I)."""
    q = scene.check_free(q, "start")
    to_goal = scene.goal_midpoint - q
    goal_phi = math.atan2(to_goal[1], to_goal[0])
    d = None
    if estimator == "guarded":
        max_horizon = 1  # its horizon is already the whole guarded move
    for h in range(1, max_horizon + 1):
        # horizon h: the same criterion for h moves in a row (length h v dt, variance
        # sigma_t^2 + h sigma_m^2 v dt); h > 1 only while Psi vanishes on the whole grid
        m = model if h == 1 else replace(model, dt=model.dt * h)
        est = make_estimator(estimator, scene, m, q, sigma_t, n_samples, seed)
        d = best_direction(est, n_grid, newton_iters, fallback_phi=goal_phi if h == max_horizon else None)
        d.horizon = h
        if np.any(d.grid_psi > 0):
            break
    assert d is not None
    return d


def plan_path(scene: Scene, model: PegModel, start: np.ndarray, estimator: str = "ring",
              n_samples: int = 10_000, seed: int = 0, max_steps: int = 6, n_grid: int = 72,
              newton_iters: int = 6, sigma_0: float | None = None) -> Plan:
    """Plan A -> B -> C -> ... by one direction decision per move (see the module docstring)."""
    q = scene.check_free(start, "start")
    if max_steps < 1:
        raise ValueError(f"max_steps={max_steps!r}: must be >= 1")
    s0 = model.sigma_0 if sigma_0 is None else float(sigma_0)
    waypoints, dirs, sig, psis, ses, decs = [q.copy()], [], [], [], [], []
    contact = False
    state = None
    for k in range(max_steps):
        sigma_k = math.sqrt(s0 ** 2 + k * model.move_variance)
        d = decide(scene, model, q, max(sigma_k, 1e-9), estimator, n_samples, seed + 7919 * k, n_grid, newton_iters)
        decs.append(d)
        dirs.append(d.phi)
        sig.append(sigma_k)
        psis.append(d.psi)
        ses.append(d.se)
        state = cp.MotionState.free(q[None])
        u = np.array([[math.cos(d.phi), math.sin(d.phi)]])
        cp.advance(scene, model.mu, state, u, np.array([model.v]), np.array([model.dt]))
        contact = int(state.mode[0]) != cp.TIME_FREE
        if contact:
            break
        q = state.pos[0].copy()
        waypoints.append(q.copy())
    # nominal rest point: hold the last direction until it sticks
    if state is None:
        raise RuntimeError("no step planned")
    if int(state.mode[0]) != cp.STUCK:
        cp.final_rest(scene, model.mu, state, dirs[-1])
    rest = state.pos[0].copy()
    rest_on_goal = bool(int(state.mode[0]) == cp.STUCK and scene.on_goal(rest[None])[0])
    waypoints.append(rest)
    sig.append(math.sqrt(s0 ** 2 + len(dirs) * model.move_variance))
    return Plan(np.array(waypoints), np.array(dirs), np.array(sig), np.array(psis), np.array(ses), decs, rest_on_goal)


def straight_directions(scene: Scene, start: np.ndarray) -> np.ndarray:
    """The baseline: one direction, from the start straight at the goal's midpoint (held)."""
    d = scene.goal_midpoint - np.asarray(start, dtype=float)
    return np.array([math.atan2(d[1], d[0])])


def predict_plan_success(scene: Scene, model: PegModel, plan: Plan | np.ndarray, n: int = 20_000,
                         seed: int = 12345, hold_moves: int = HOLD_MOVES,
                         start: np.ndarray | None = None) -> TrialResults:
    """Plan success probability (ends stuck on the goal) by Monte Carlo over the model.

    ``plan``: a :class:`Plan` or a direction sequence (then ``start`` or ``scene.start``).
    """
    directions = plan.directions if isinstance(plan, Plan) else np.asarray(plan, dtype=float)
    if start is None:
        start = plan.waypoints[0] if isinstance(plan, Plan) else scene.start
    if start is None:
        raise ValueError("start: needed for a bare direction sequence (the scene has none)")
    return open_loop_trials(scene, model, start, directions, n, seed, hold_moves=hold_moves)
