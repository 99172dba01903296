"""The peg-in-hole experiment as a campaign adapter: a plan's predicted success against 2-D trials.

A cell takes a geometry of :mod:`puma_uncertainty.peg_in_hole.paper_setting` (``notch``: the
paper's, ``pocket``: ours), a belief and motion model (:class:`~.trials.PegModel`: ``sigma_0``,
``sigma_m``, ``v``, ``dt``, ``mu``; defaults the paper's) and a ``plan``: ``optimised``
(``optimiser.plan_path``, the paper's per-step criterion, eq. 8), ``executed`` (the executed-optimal
plan searched from it, ``executed.plan_executed`` with ``executed_samples`` and ``plan_seed``, as
the planner node serves it by default) or ``straight`` (the baseline, straight at the goal's midpoint).  The prediction is the plan's Monte Carlo success over the model
(``optimiser.predict_plan_success`` with ``n_predict`` samples and its own fixed seed, so its
standard error, reported in ``info``, stays well below a campaign's); a pybullet cell's is on the
scene the tool meets there (``PlaneMap.configuration_space``: the fixture built at ``plane_scale``
[m per plan unit] has the obstacle's convex corners rounded by the tool's radius; ``settle`` [s]:
the trial's rest at the start).  Trials (``simulator``):
``core``, one ``trials.open_loop_trials`` run with its own seed, or ``pybullet``: the trial the
ROS path runs (``protocols.peg_in_hole.PegTrial``: the plan's directions open loop on puma_sim's
fixture) on puma_sim in the worker's process
(:class:`~puma_uncertainty.transport.in_process.InProcessSim`), the start drawn from the trial's
seed and the simulator reset with it (:func:`.experiment.sim_seed`); the same trial runs through
ROS for the cross-check (:mod:`.ros_check`).
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import fields
from typing import Any

import numpy as np

from puma_uncertainty.campaigns.experiment import Experiment, Outcome, Prepared, SimTrials, choice, flag, sim_seed
from puma_uncertainty.campaigns.simulators import fresh_reset, run_in_process
from puma_uncertainty.peg_in_hole import optimiser as op
from puma_uncertainty.peg_in_hole import paper_setting as ps
from puma_uncertainty.peg_in_hole.success import ESTIMATORS
from puma_uncertainty.peg_in_hole.trials import PegModel, open_loop_trials
from puma_uncertainty.protocols.peg_in_hole import PegTrial, PlaneMap, plans

PLANS = ("optimised", "executed", "straight")
SIMULATORS = ("core", "pybullet")
_MODEL_KEYS = tuple(f.name for f in fields(PegModel))
DEFAULTS: dict[str, Any] = {"simulator": "core", "geometry": "notch", "plan": "optimised", "estimator": "ring",
                            "n_samples": 10_000,
                            "max_steps": 6, "n_grid": 72, "hold_moves": 10, "n_predict": 100_000,
                            "executed_samples": 2000, "plan_seed": 0,
                            "predict_seed": 12345, "plane_scale": PlaneMap.scale, "settle": PegTrial.settle,
                            "early_stop": True,
                            **{k: getattr(ps.PAPER_MODEL, k) for k in _MODEL_KEYS}}


def model(cell: dict[str, Any]) -> PegModel:
    return PegModel(**{k: float(cell[k]) for k in _MODEL_KEYS})


def check(cell: dict[str, Any]) -> None:
    choice(cell, "plan", PLANS)
    flag(cell, "early_stop")
    pybullet = choice(cell, "simulator", SIMULATORS) == "pybullet"
    choice(cell, "estimator", ESTIMATORS)
    ps.config(str(cell["geometry"]))
    model(cell)
    for name in ("n_samples", "max_steps", "n_grid", "n_predict", "executed_samples"):
        if not (isinstance(cell[name], int) and cell[name] >= 1):
            raise ValueError(f"{name}={cell[name]!r}: must be an integer >= 1")
    for name in ("hold_moves", "plan_seed"):
        if not (isinstance(cell[name], int) and cell[name] >= 0):
            raise ValueError(f"{name}={cell[name]!r}: must be an integer >= 0")
    trial = _trial(cell)  # plane_scale > 0, settle >= 0
    if pybullet:  # one polygon, no part of it thinner than the tool
        trial.plane.fixture_polygon(ps.scene(str(cell["geometry"])))


def prepare(cell: dict[str, Any]) -> Prepared:
    """The cell's direction sequence and its predicted success probability."""
    scene, m = ps.scene(cell["geometry"]), model(cell)
    if cell["plan"] == "optimised":
        plan = op.plan_path(scene, m, scene.start, estimator=cell["estimator"], n_samples=cell["n_samples"],
                            max_steps=cell["max_steps"], n_grid=cell["n_grid"], seed=cell["plan_seed"])
        directions = plan.directions
    elif cell["plan"] == "executed":
        directions = plans(scene, m, scene.start, estimator=cell["estimator"], n_samples=cell["n_samples"],
                           plan_seed=cell["plan_seed"], max_steps=cell["max_steps"], n_grid=cell["n_grid"],
                           executed_samples=cell["executed_samples"])[1].directions
    else:
        directions = op.straight_directions(scene, scene.start)
    return predicted(cell, directions)


def predicted(cell: dict[str, Any], directions: Any) -> Prepared:
    """The plan ``directions`` [rad] of ``cell`` with its predicted success: ``n_predict`` model
    trials from the geometry's start (``predict_seed``); on pybullet on the scene the tool's axis
    meets, the fixture's C-space with its convex corners rounded."""
    scene, m = ps.scene(cell["geometry"]), model(cell)
    world = _trial(cell).plane.configuration_space(scene) if cell["simulator"] == "pybullet" else scene
    pred = op.predict_plan_success(world, m, directions, n=cell["n_predict"], seed=cell["predict_seed"],
                                   hold_moves=cell["hold_moves"], start=scene.start)
    info = {"directions [rad]": [float(d) for d in directions], "predicted_se": pred.se}
    return Prepared({"success": pred.rate}, info, np.asarray(directions, dtype=float))


def trials(cell: dict[str, Any], prepared: Prepared, seeds: Sequence[np.random.SeedSequence]) -> list[Outcome]:
    if cell["simulator"] == "pybullet":
        return run_in_process("peg_in_hole", SIM_TRIALS, cell, prepared, seeds)
    scene, m = ps.scene(cell["geometry"]), model(cell)
    return [{"success": bool(open_loop_trials(scene, m, scene.start, prepared.payload, 1, np.random.default_rng(s),
                                             hold_moves=cell["hold_moves"]).success[0])} for s in seeds]


def _trial(cell: dict[str, Any]) -> PegTrial:
    return PegTrial(plane=PlaneMap(scale=float(cell["plane_scale"])), hold_moves=int(cell["hold_moves"]),
                    settle=float(cell["settle"]), early_stop=cell["early_stop"])


def sim_parameters(cell: dict[str, Any]) -> dict[str, Any]:
    """puma_sim's parameters for the cell: the fixture of its geometry, the model's noise and friction."""
    return _trial(cell).plane.sim_parameters(ps.scene(cell["geometry"]), model(cell))


def sim_trial(sim: Any, cell: dict[str, Any], prepared: Prepared, seed: np.random.SeedSequence) -> Outcome:
    """One trial of the cell's plan on ``sim`` (either transport): the start drawn from ``seed``'s
    generator (as the ROS client draws it from its own), the simulator reset with ``seed``."""
    scene, m = ps.scene(cell["geometry"]), model(cell)
    q0 = scene.start + m.sigma_0 * np.random.default_rng(seed).standard_normal(2)
    s = sim_seed(seed)
    fresh_reset(sim, s)
    record = _trial(cell).run(sim, int(seed.spawn_key[-1]), scene, m, q0, prepared.payload, seed=s)
    return {"success": bool(record.success)}


SIM_TRIALS = SimTrials(lambda cell: cell["simulator"] == "pybullet", sim_parameters, sim_trial)
EXPERIMENT = Experiment("peg_in_hole", "peg-in-hole plans: predicted success against 2-D compliant trials",
                        DEFAULTS, check, prepare, trials, SIM_TRIALS)
