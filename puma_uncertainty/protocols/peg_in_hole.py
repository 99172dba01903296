"""Peg-in-hole protocol (ROS-free): the planners side by side in 2-D trials, and the trial on a simulator.

For each geometry: plan from the start as the planner node plans (:func:`plans`: the paper's
per-step eq. 8 plan and the executed-optimal plan searched from it, with the node's
``peg_in_hole.*`` settings), then :func:`~puma_uncertainty.peg_in_hole.comparison.compare` those
two plans and the closed-loop policy (with and without a position sensor), each predicted by
Monte Carlo over the model with one seed and measured over independent 2-D trials with another,
plus the baseline that heads straight for the goal's midpoint (:func:`run`).  Agreement is
|predicted - measured| <= 3 sqrt(se_p^2 + se_m^2); plans are compared by two-proportion z
statistics of the measured rates.

On a simulator (pybullet, through ROS or in process):

**The 2-D plan on the fixture.**  :class:`PlaneMap` maps the plan's C-space onto a horizontal
plane of the sim: ``xy = origin + scale q`` [m] (q in plan units; default (0.6, 0.25) + 0.05 q).
The fixture (``hole_polygon``, ``hole_position = origin``, ``hole_yaw = 0``) is the plan's single
obstacle shrunk by the tool's radius (``puma560.TOOL.radius`` = 10 mm, a mitred inward offset)
and scaled, so that the C-obstacle of the tool's axis is the plan's obstacle (exactly along edges
and at concave corners; convex corners are rounded with the tool radius, 0.2 plan units: the
trials are predicted on that C-space, :meth:`PlaneMap.configuration_space`; an obstacle with a part
thinner than the tool is refused, :func:`~puma_uncertainty.peg_in_hole.round_tool.fixture`).  It is
extruded ``hole_height`` = 0.1 m up from the table top and the tool tip moves at
``tip_height`` = 0.05 m above the table: its side touches the walls, its tip clears the table,
and the wider F/T sensor above the tool clears the fixture's top, each by 5 cm (the control
noise also acts along z).  The model maps as lengths do: ``sigma_0 -> scale sigma_0`` [m],
``v -> scale v`` [m/s], ``dt`` unchanged, and ``sigma_m -> sqrt(scale) sigma_m`` [m^(1/2)]
(variance per metre of path: ``(sqrt(s) sigma_m)^2 (s L) = s^2 sigma_m^2 L``).

**Strategy: the plan's directions, open loop.**  The planner's plan (``~/plan_peg_in_hole``
from the nominal start A) is executed as its direction sequence, each direction at ``v`` for
``dt``, the last one held for ``hold_moves`` more moves, as future-stamped ``cmd_vel``: exactly
the strategy whose success :func:`~puma_uncertainty.peg_in_hole.optimiser.predict_plan_success`
computes, so the predicted Psi refers to what runs.  Why not the closed loop (the planner's
``peg_in_hole/cmd_vel`` from a ``peg_in_hole/belief`` made of ``tool_pose``): its success is a
different number (each decision sees the sensor's sigma_c, 0.004 plan units, not the plan's
open-loop sigma_t), its prediction is itself a run of the policy (one re-plan per move and
trial), and a decision per move would tie the simulation clock to the client's wall clock instead
of the timing contract.  The closed-loop policy is measured in the 2-D trials (:func:`run`).
:func:`sim_trials` runs the trials on any simulator; 300 of them in process agree with the
prediction (test_experiments_peg_in_hole_sim.py).

**A trial** (:class:`PegTrial`).  Pause the sim, draw the start
offset from N(0, sigma_0^2 I) with the client's seeded RNG (the paper's start drawn from
N(q_t, sigma_t^2)), reset it (at sim time t_r) with the arm at the start (its ``home`` the IK
solution there, tool pointing down: no approach through the fixture to simulate), ``settle`` s
to come to rest, then one ``cmd_vel`` per move, all stamped after t_r; resume.  puma_sim runs
the moves with the model's control noise (``noise_model`` ``aimed``, eq. 7: each move's motion
aimed off its commanded direction by an error drawn when it starts, the same variance
sigma_m^2 v dt at its end as the 2-D model's aim), and its damper decides stick or slide on that
noisy motion as the model does on its aim (:meth:`PlaneMap.sim_parameters`).  The
trial ends at the first *stick*, the guarded move's termination predicate of the 2-D model, which
puma_sim's controller makes (its guard on the damper's stick: the queued moves dropped, the arm
held still, the trip time in ``~/status``); or after the last move.  It **succeeds when it ended
stuck on the goal edge** (within ``goal_tol`` plan units of it, judged from the first
``ground_truth/tool_pose`` at or after the trip, mapped back to the plan).  Nothing
depends on the driver's timing, and the simulator's ``seed`` is set per trial
(:func:`~puma_uncertainty.protocols.simulator.trial_seed`), so a run is reproducible whatever the
latencies, through ROS at any real_time_factor or in process.
"""
from __future__ import annotations

import argparse
import bisect
import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from puma_uncertainty.peg_in_hole import comparison as cmp
from puma_uncertainty.peg_in_hole import executed as ex
from puma_uncertainty.peg_in_hole import optimiser as op
from puma_uncertainty.peg_in_hole import paper_setting as ps
from puma_uncertainty.peg_in_hole import round_tool
from puma_uncertainty.peg_in_hole.geometry import Scene
from puma_uncertainty.peg_in_hole.trials import PegModel, open_loop_trials
from puma_uncertainty.protocols.agreement import agrees, binomial_p_value
from puma_uncertainty.protocols.simulator import Simulator, trial_seed
from puma_uncertainty.robot import puma560
from puma_uncertainty.robot.kinematics import inverse_kinematics
from puma_uncertainty.sim.fixtures import DEFAULT_TABLE_HEIGHT
from puma_uncertainty.uncertainty.checks import check_positive_fields

TOOL_DOWN = np.diag([-1.0, 1.0, -1.0])
"""tool0 pointing straight down (base frame), as puma_sim's home."""


def plans(scene: Scene, model: PegModel, start: np.ndarray, estimator: str = "ring", n_samples: int = 10_000,
          plan_seed: int = 0, max_steps: int = 6, n_grid: int = 72,
          executed_samples: int = 2000) -> tuple[op.Plan, ex.ExecutedPlan]:
    """(the eq. 8 plan, the executed-optimal plan searched from it) from ``start``, as the planner
    node plans them with its ``peg_in_hole.*`` parameters of the same names (``plan_seed``: its
    ``seed``); which of the two it serves is its ``planner``."""
    eq8 = op.plan_path(scene, model, start, estimator=estimator, n_samples=n_samples, seed=plan_seed,
                       max_steps=max_steps, n_grid=n_grid)
    exe = ex.plan_executed(scene, model, start, n_samples=executed_samples, seed=plan_seed, n_grid=n_grid,
                           max_steps=max_steps, reference=eq8)
    return eq8, exe


@dataclass
class Comparison:
    """The planners on one geometry: ``rows`` eq8, executed, closed loop, closed loop with a
    sensor, straight (:class:`~puma_uncertainty.peg_in_hole.comparison.Row`); ``planner``: the one
    the planner node serves (``eq8`` or ``executed``), whose plan is ``plan``."""

    name: str
    planner: str
    eq8: op.Plan
    executed: ex.ExecutedPlan
    rows: list[cmp.Row]

    @property
    def plan(self) -> op.Plan:
        return self.executed if self.planner == "executed" else self.eq8

    def row(self, planner: str) -> cmp.Row:
        return next(r for r in self.rows if r.planner == planner)

    @property
    def served(self) -> cmp.Row:
        return self.row(self.planner)

    @property
    def executed_over_eq8_z(self) -> float:
        return cmp.improvement_z(self.row("executed"), self.row("eq8"))

    @property
    def improvement_z(self) -> float:
        """The served plan against heading straight to the goal."""
        return cmp.improvement_z(self.served, self.row("straight"))

    def as_dict(self) -> dict[str, Any]:
        return {"name": self.name, "planner": self.planner, "eq8": self.eq8.as_dict(),
                "executed": self.executed.as_dict(), "rows": [r.as_dict() for r in self.rows],
                "executed_over_eq8_z": self.executed_over_eq8_z, "improvement_z": self.improvement_z}


def run(scene: Scene, model: PegModel, n_trials: int = 10_000, n_predict: int = 20_000, n_closed: int = 300,
        seed: int = 0, planner: str = "executed", planned: tuple[op.Plan, ex.ExecutedPlan] | None = None,
        **planning: Any) -> Comparison:
    """The side-by-side comparison on ``scene`` from ``scene.start`` (module docstring): the plans
    of :func:`plans` (``planning``: its settings; ``planned``: their result, made before),
    ``n_trials`` 2-D trials per plan (``n_closed`` for the closed-loop policy), predictions from
    ``n_predict`` model samples, trials seeded from ``seed``; ``planner``: the plan the planner
    node serves."""
    if scene.start is None:
        raise ValueError(f"geometry {scene.name!r}: needs a start")
    if planner not in ("executed", "eq8"):
        raise ValueError(f"planner={planner!r}: expected 'executed' or 'eq8'")
    eq8, exe = planned if planned is not None else plans(scene, model, scene.start, **planning)
    rows = cmp.compare(scene, model, scene.start, n_trials=n_trials, n_predict=n_predict, n_closed=n_closed,
                       seed=seed, plans=(eq8, exe))
    straight = op.straight_directions(scene, scene.start)
    pred = op.predict_plan_success(scene, model, straight, n=n_predict, seed=seed + 501, start=scene.start)
    meas = open_loop_trials(scene, model, scene.start, straight, n_trials, seed + 601)
    rows.append(cmp.Row("straight", straight, pred.rate, pred.se, meas.rate, meas.se, n_trials))
    return Comparison(scene.name, planner, eq8, exe, rows)


def run_all(n_trials: int = 10_000, n_predict: int = 20_000, n_closed: int = 300, seed: int = 0,
            out_dir: Path | None = None) -> list[Comparison]:
    """The paper's setting (notch) and ours (pocket); writes peg_in_hole.json to ``out_dir``."""
    results = [run(ps.scene(name), ps.PAPER_MODEL, n_trials, n_predict, n_closed, seed=seed)
               for name in ("notch", "pocket")]
    if out_dir is not None:
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        (out_dir / "peg_in_hole.json").write_text(json.dumps([r.as_dict() for r in results], indent=2))
    return results


# --------------------------------------------------------------------------- on a simulator


@dataclass(frozen=True)
class PlaneMap:
    """Plan units <-> the fixture plane [m]; see the module docstring."""

    origin: tuple[float, float] = (0.6, 0.25)
    scale: float = 0.05
    tool_radius: float = puma560.TOOL.radius
    table_height: float = DEFAULT_TABLE_HEIGHT
    hole_height: float = 0.1
    tip_height: float = 0.05

    def __post_init__(self) -> None:
        if not (math.isfinite(self.scale) and self.scale > 0):
            raise ValueError(f"scale={self.scale!r}: must be > 0")
        if not (math.isfinite(self.tool_radius) and self.tool_radius >= 0):
            raise ValueError(f"tool_radius={self.tool_radius!r}: must be >= 0")
        if not (0 < self.tip_height < self.hole_height):
            raise ValueError(f"tip_height={self.tip_height!r}: must lie in (0, hole_height={self.hole_height!r})")

    @property
    def z(self) -> float:
        """Height of the tool tip during the task [m]."""
        return self.table_height + self.tip_height

    def to_sim(self, q: np.ndarray) -> np.ndarray:
        return np.asarray(self.origin) + self.scale * np.asarray(q, dtype=float)

    def to_plan(self, xy: np.ndarray) -> np.ndarray:
        return (np.asarray(xy, dtype=float)[..., :2] - np.asarray(self.origin)) / self.scale

    def sim_model(self, model: PegModel) -> dict[str, float]:
        return {"sigma_0": self.scale * model.sigma_0, "sigma_m": math.sqrt(self.scale) * model.sigma_m,
                "v": self.scale * model.v, "dt": model.dt}

    def fixture_polygon(self, scene: Scene) -> list[float]:
        """``hole_polygon`` (x0, y0, x1, y1, ... [m], in the frame at ``origin``) of the single
        obstacle: its :func:`~puma_uncertainty.peg_in_hole.round_tool.fixture` for the tool, scaled."""
        if len(scene.obstacles) != 1:
            raise ValueError(f"geometry {scene.name!r}: the sim's fixture is one polygon, got {len(scene.obstacles)}")
        v = round_tool.fixture(scene.obstacles[0], self.tool_radius / self.scale, f"geometry {scene.name!r}")
        return [float(c) for c in (self.scale * v).ravel()]

    def configuration_space(self, scene: Scene) -> Scene:
        """The plan-unit scene the tool's axis really meets on the fixture (convex corners rounded
        with the tool radius, :func:`~puma_uncertainty.peg_in_hole.round_tool.configuration_space`):
        the scene a trial on the sim is predicted on."""
        return round_tool.configuration_space(scene, self.tool_radius / self.scale)

    def sim_parameters(self, scene: Scene, model: PegModel) -> dict[str, Any]:
        """puma_sim parameters of the task (the fixture at the next ~/reset, the rest at once).

        The control noise is the model's, eq. 7's aimed moves (``noise_model`` ``aimed``): one
        command per move, in force for its ``dt`` (``cmd_vel_timeout`` above it, so that the next
        move's command, not the timeout, ends it), in the plane of the task only (``noise_axes``:
        the 2-D model has no vertical noise; with it, the tool drifted some 3 cm up or down in five
        moves, over the fixture's top or onto the table).  The fixtures stay where they are put (no
        environment noise): the 2-D model's uncertainty is the start's and the control's only, and a
        fixture scattered by another step's sigma_w0 (1 cm in the suite's velocity-profile world,
        0.2 plan units) is a task it does not plan for.
        """
        return {"compliant": True, "friction_coefficient": float(model.mu), "noise_model": "aimed",
                "noise_axes": [1.0, 1.0, 0.0], "cmd_vel_timeout": 2.0 * float(model.dt),
                "guard_enabled": True, "guard_on": "stick", "guard_stick_time": STICK_TIME, "guard_delay": 0.0,
                "guard_velocity": [0.0, 0.0, 0.0],
                "sigma_m": float(self.sim_model(model)["sigma_m"]), "table_height": float(self.table_height),
                "sigma_w0": 0.0, "sigma_w": 0.0, "sigma_w_slope": 0.0,
                "hole_enabled": True, "hole_polygon": self.fixture_polygon(scene),
                "hole_position": [float(c) for c in self.origin], "hole_height": float(self.hole_height),
                "hole_yaw": 0.0}


@dataclass
class PegTrialRecord:
    """One pybullet trial (plan units unless ``_sim``: metres, base frame; times: sim s after the first move)."""

    index: int
    start: list[float]            # drawn start q_0 ~ N(A, sigma_0^2 I)
    start_sim: list[float]        # where the tool was at the first move [m] (x, y, z)
    final: list[float]            # where the trial ended
    final_sim: list[float]
    stuck: bool                   # ended by sticking (else: all moves done, still moving)
    success: bool                 # stuck on the goal edge
    end_time: float
    moves: int                    # moves begun before the end
    start_in_obstacle: bool = False
    decided_early: bool = False   # ended by ``PegTrial.early_stop``: the tool cannot come back


@dataclass
class PegTrialResults:
    """N trials of one plan in puma_sim against the plan's predicted success (Monte Carlo, 2-D model)."""

    successes: int
    trials: int
    finals: list[list[float]]
    records: list[PegTrialRecord] = field(default_factory=list)
    predicted: float = float("nan")
    predicted_se: float = float("nan")
    directions: list[float] = field(default_factory=list)
    waypoints: list[list[float]] = field(default_factory=list)

    @property
    def rate(self) -> float:
        return self.successes / self.trials if self.trials else float("nan")

    @property
    def se(self) -> float:
        p = self.rate
        return math.sqrt(max(p * (1 - p), 1.0 / self.trials) / self.trials)

    @property
    def p_value(self) -> float:
        """Exact two-sided binomial test of the successes against ``predicted``."""
        return binomial_p_value(self.successes, self.trials, self.predicted)

    @property
    def agrees(self) -> bool:
        """Within 3 standard errors (:func:`~puma_uncertainty.protocols.agreement.agrees`)."""
        return agrees(self.p_value)

    def as_dict(self) -> dict[str, Any]:
        return {"successes": self.successes, "trials": self.trials, "rate": self.rate, "se": self.se,
                "predicted": self.predicted, "predicted_se": self.predicted_se, "p_value": self.p_value,
                "agrees": self.agrees, "directions": self.directions, "waypoints": self.waypoints,
                "finals": self.finals, "records": [asdict(r) for r in self.records]}


@dataclass(frozen=True)
class PegTrial:
    """How a pybullet trial runs the plan's directions open loop on a simulator (times in s of sim
    time): a reset with the arm at the start (puma_sim's ``home``), ``settle`` to come to rest,
    then each direction at ``v`` for ``dt`` (one command each), the last held
    ``hold_moves`` more moves.  The trial ends at the first stick, the guarded compliant move's
    termination that puma_sim's guard makes in its controller (``guard_on`` ``stick``,
    :meth:`PlaneMap.sim_parameters`: the damper held the tool stuck for ``guard_stick_time``, then
    the queued moves are dropped and the arm holds still), or after the last move; it succeeds
    when stuck within ``goal_tol`` plan units of the goal edge.  ``early_stop``: the trial also
    ends, a failure, once the tool has left the scene in the held direction so far that it comes
    back with a probability below :data:`RETURN_PROBABILITY` (:func:`cannot_return`)."""

    plane: PlaneMap = field(default_factory=PlaneMap)
    hold_moves: int = 10
    goal_tol: float = 0.05
    settle: float = 0.25
    early_stop: bool = False

    def __post_init__(self) -> None:
        check_positive_fields(self, ("goal_tol",))
        if not (math.isfinite(self.settle) and self.settle >= 0):
            raise ValueError(f"settle={self.settle!r}: must be finite and >= 0 [s]")
        if self.hold_moves < 0:
            raise ValueError(f"hold_moves={self.hold_moves!r}: must be >= 0")

    def run(self, sim: Simulator, index: int, scene: Scene, model: PegModel, q0: np.ndarray,
            directions: np.ndarray, seed: int | None = None) -> PegTrialRecord:
        """One trial from the drawn start ``q0`` (plan units) on ``sim`` (``seed``: the simulator's
        for this trial); the simulator is configured with :meth:`PlaneMap.sim_parameters`."""
        plane = self.plane
        if bool(scene.inside(q0[None])[0]):  # the 2-D model counts it a failure without moving
            return PegTrialRecord(index, q0.tolist(), [], q0.tolist(), [], False, False, 0.0, 0, True)
        xy = plane.to_sim(q0)
        p_start = np.array([xy[0], xy[1], plane.z])
        q_start = inverse_kinematics(p_start, TOOL_DOWN, q0=np.array(puma560.HOME), restarts=0)
        if not q_start.success:
            raise RuntimeError(f"start {p_start.round(4).tolist()} m not reachable with the tool pointing down")
        sim.set_parameters({"home": [float(q) for q in q_start.q]})
        t_r = sim.reset(seed)
        t0 = t_r + self.settle
        schedule = list(directions) + [directions[-1]] * self.hold_moves
        v, dt = plane.sim_model(model)["v"], model.dt
        for k, phi in enumerate(schedule):   # one aimed move each (sim_parameters: in force until the next)
            sim.send_twist((v * math.cos(phi), v * math.sin(phi), 0.0), t0 + k * dt)
        t_end = t0 + len(schedule) * dt
        sim.send_twist((0.0, 0.0, 0.0), t_end)
        sim.deliver(1 + len(schedule))
        sim.set_paused(False)
        gone = None
        if self.early_stop:   # from the last planned move on the direction is held to the end
            held = directions[-1]
            gone = (t0 + (len(directions) - 1) * dt, scene_box(scene), (math.cos(held), math.sin(held)),
                    model.sigma_m)
        stuck, end, early = self.watch(sim, t0, t_end, gone)
        sim.send_twist((0.0, 0.0, 0.0), 0.0)  # now: drop what is still queued
        t_s, (x, y, z) = end.stamp, end.values[:3]
        # where the tool was when the moves began: the last pose at or before t0 (the next one may
        # lie up to a publishing period into the first move)
        first = next((s for s in reversed(sim.collected("ground_truth/tool_pose")) if s.stamp <= t0 + 1e-9), None)
        if first is None or np.hypot(first.values[0] - p_start[0], first.values[1] - p_start[1]) > 1e-3:
            got = None if first is None else np.round(first.values[:3], 4).tolist()
            raise RuntimeError(f"trial {index}: the tool was not at the start {p_start.round(4).tolist()} m when the "
                               f"moves began (got {got}): commands arrived late, or the arm had not settled?")
        q_end = plane.to_plan(np.array([x, y]))
        success = stuck and bool(scene.on_goal(q_end[None], self.goal_tol)[0])
        moves = min(len(schedule), int((t_s - t0) // dt) + 1)
        return PegTrialRecord(index, q0.tolist(), list(first.values[:3]), q_end.tolist(), [x, y, z], stuck, success,
                           t_s - t0, moves, decided_early=early)

    def watch(self, sim: Simulator, t0: float, t_end: float, gone: tuple | None = None) -> tuple[bool, Any, bool]:
        """Until the guard's stick or the last move's end: (stuck, the ground-truth pose sample that
        ended it: the first at or after the trip, whether ``gone`` did).  ``gone``: (from when [s],
        scene box, held direction, sigma_m) of :func:`cannot_return`: the first pose from then on
        from which the tool cannot come back ends it, not stuck."""
        seen: list[Any] = []
        stamps: list[float] = []
        for pose in sim.samples("ground_truth/tool_pose"):
            seen.append(pose)
            stamps.append(pose.stamp)
            status = sim.status()   # the trip is in the controller's sim time, whenever the status comes
            if status.guard_tripped and status.guard_trip_time >= t0 - 1e-9:
                i = bisect.bisect_left(stamps, status.guard_trip_time - 1e-9)
                if i < len(seen):
                    return True, seen[i], False
                continue
            if gone is not None and pose.stamp >= gone[0] - 1e-9 and cannot_return(
                    self.plane.to_plan(np.array(pose.values[:2])), *gone[1:]):
                return False, pose, True
            if pose.stamp >= t_end + STICK_TIME + 1e-9:
                return False, pose, False
        raise RuntimeError("ground_truth/tool_pose ended")  # samples() does not end: it raises when none comes


STICK_TIME = 0.02
"""[s sim] how long puma_sim's damper must stick for the guard to end a trial (``guard_stick_time``):
a stick, not the first control period of a contact."""
RETURN_PROBABILITY = 1e-9
"""An early-stopped peg-in-hole trial's outcome differs from the whole trial's with at most this probability."""


def scene_box(scene: Scene) -> tuple[float, float, float, float]:
    """(xmin, xmax, ymin, ymax) [plan units] holding the scene's bounds, obstacles and goal."""
    points = np.vstack([np.array(scene.bounds).reshape(2, 2).T, scene.goal]
                       + [poly.vertices for poly in scene.obstacles])
    (x0, y0), (x1, y1) = points.min(axis=0), points.max(axis=0)
    return float(x0), float(x1), float(y0), float(y1)


def cannot_return(q: np.ndarray, box: tuple[float, float, float, float], direction: tuple[float, float],
                  sigma_m: float, probability: float = RETURN_PROBABILITY) -> bool:
    """Whether a tool at ``q`` (plan units) moving freely along the unit ``direction`` under eq. 1's
    noise (``sigma_m`` [units^(1/2)]) re-enters ``box`` with a probability of at most
    ``probability``.  Outside the box the motion projected on a face's outward normal is a
    Brownian motion in the path length with drift c = direction . n and variance sigma_m^2 per
    unit; from a distance d beyond the face it ever comes back with probability exp(-2 c d /
    sigma_m^2) when c > 0 (and the box cannot be re-entered without crossing that face).  Aimed
    moves (eq. 7) are straight lines between points of such a path: they come back no more often."""
    x, y = float(q[0]), float(q[1])
    x0, x1, y0, y1 = box
    ux, uy = direction
    limit = -math.log(probability) * sigma_m * sigma_m / 2.0   # c d must exceed this
    for d, c in ((x0 - x, -ux), (x - x1, ux), (y0 - y, -uy), (y - y1, uy)):
        if d > 0.0 and c > 0.0 and c * d > limit:
            return True
    return False


def sim_trials(sim: Simulator, scene: Scene, model: PegModel, directions: np.ndarray, n_trials: int, seed: int = 0,
               trial: PegTrial | None = None, n_predict: int = 20_000, waypoints: Any = (),
               progress: Any = None) -> PegTrialResults:
    """``n_trials`` trials (:class:`PegTrial`) of the plan ``directions`` from ``scene.start`` on
    ``sim`` (set up with the trial's :meth:`PlaneMap.sim_parameters`), against the plan's predicted
    success (``n_predict`` model samples on the scene the tool meets there,
    :meth:`PlaneMap.configuration_space`): starts drawn from the RNG seeded with ``seed``, the
    simulator's noise streams restarted per trial from ``trial_seed(seed, i)``, so a trial's noise
    does not depend on how long the sim ran on after the previous one (a client's latency).
    ``progress(record)`` after each trial; ``waypoints``: the plan's, recorded."""
    if scene.start is None:
        raise ValueError(f"geometry {scene.name!r}: needs a start")
    if n_trials < 1:
        raise ValueError(f"n_trials={n_trials!r}: must be >= 1")
    trial = trial or PegTrial()
    directions = np.asarray(directions, dtype=float)
    pred = op.predict_plan_success(trial.plane.configuration_space(scene), model, directions, n=n_predict,
                                   seed=seed + 1, hold_moves=trial.hold_moves, start=scene.start)
    rng = np.random.default_rng(seed)
    records = []
    for i in range(n_trials):
        q0 = scene.start + model.sigma_0 * rng.standard_normal(2)
        records.append(trial.run(sim, i, scene, model, q0, directions, seed=trial_seed(seed, i)))
        if progress is not None:
            progress(records[-1])
    return PegTrialResults(sum(r.success for r in records), len(records), [r.final for r in records], records, pred.rate,
                     pred.se, directions.tolist(), np.asarray(waypoints, dtype=float).tolist())


def main() -> None:  # pragma: no cover - a convenience for `python -m`
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--trials", type=int, default=10_000)
    p.add_argument("--closed", type=int, default=300)
    p.add_argument("--out", type=Path, default=None)
    a = p.parse_args()
    for r in run_all(n_trials=a.trials, n_closed=a.closed, out_dir=a.out):
        print(f"{r.name}: executed vs eq8 z = {r.executed_over_eq8_z:.1f}, "
              f"served vs straight z = {r.improvement_z:.1f}")
        for row in r.rows:
            print(f"  {row.planner:20s} predicted {row.predicted:.4f} +- {row.predicted_se:.4f}, measured "
                  f"{row.measured:.4f} +- {row.measured_se:.4f} ({row.n_trials} trials, z = {row.agreement_z:+.2f})")


if __name__ == "__main__":  # pragma: no cover
    main()
