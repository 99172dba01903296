"""The velocity-profile experiment as a campaign adapter: plan, then trials of the plan.

A cell plans the approach with ``planner`` (``optimised``: the planner node's default search,
:mod:`puma_uncertainty.velocity_profile.optimiser`; ``step_by_step``: the paper's; ``constant``:
the best constant speed; :mod:`puma_uncertainty.velocity_profile.planner`)
and its Psi{S} is the prediction.  Trials (``simulator``): ``core``, the core-level 1-D trial
(``protocols.velocity_profile.simulate_trials``), or ``pybullet``: the trial the ROS path runs
(``protocols.velocity_profile.run_trial``, puma_sim's guarded move reacting ``REACTION_DELAY``
after the tripping reading) on puma_sim in the worker's process
(:class:`~puma_uncertainty.transport.in_process.InProcessSim`, compliant, the cell's sigma_m and
sigma_w0), reset with each trial's seed (:func:`.experiment.sim_seed`), so the table's height
is re-drawn from it; the same trial runs through ROS for the cross-check (:mod:`.ros_check`).

Defaults are the planner node's (config/planner.yaml: limits, impact model, environment); the
tool starts ``distance`` = 0.10 m above the nominal table top of puma_sim's default world, which
the pybullet trials require.
"""
from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from puma_uncertainty.campaigns.experiment import Experiment, Outcome, Prepared, SimTrials, choice, flag, sim_seed
from puma_uncertainty.campaigns.simulators import base_parameters, fresh_reset, run_in_process
from puma_uncertainty.paths import config_file
from puma_uncertainty.protocols.velocity_profile import GuardedApproach, TrialProtocol, run_trial, simulate_trials
from puma_uncertainty.paths import read_params_file
from puma_uncertainty.sim.fixtures import TABLE_BELOW_HOME
from puma_uncertainty.velocity_profile.impact import ImpactModel
from puma_uncertainty.velocity_profile.model import ApproachModel
from puma_uncertainty.velocity_profile.optimiser import plan_optimised
from puma_uncertainty.velocity_profile.planner import PlanningProblem, best_constant_velocity, plan_step_by_step

PLANNERS = {"optimised": plan_optimised, "step_by_step": plan_step_by_step, "constant": best_constant_velocity}
SIMULATORS = ("core", "pybullet")
DOWN = (0.0, 0.0, -1.0)   # the approach, base frame: straight down onto the table
PYBULLET_DISTANCE = TABLE_BELOW_HOME  # [m] home tool0 to the nominal table top of config/puma_sim.yaml
_PROBLEM_KEYS = ("tau_max", "f_max", "v_max", "a_max", "resolution", "overshoot_sigmas")
_MODEL_KEYS = ("sigma_w0", "sigma_w", "sigma_c", "sigma_m")
_IMPACT_KEYS = ("gain", "offset", "noise", "noise_slope")


def _defaults() -> dict[str, Any]:
    planner = read_params_file(config_file("planner.yaml"), "planner")   # FileNotFoundError says where
    vp = {k.split(".", 1)[1]: v for k, v in planner.items() if k.startswith("velocity_profile.")}
    protocol = TrialProtocol()
    out: dict[str, Any] = {"planner": "optimised", "simulator": "core", "distance": PYBULLET_DISTANCE,
                           "sensed_distance": 0.0}
    out.update({k: float(vp[k]) for k in _PROBLEM_KEYS + _MODEL_KEYS if k in vp})
    out.update({f"impact_{k}": float(vp[f"impact_{k}"]) for k in _IMPACT_KEYS})
    out.update(target_force=float(vp.get("target_force", protocol.target_force)),
               contact_threshold=protocol.contact_threshold, hold_time=protocol.hold_time, early_stop=True)
    return out


def problem(cell: dict[str, Any]) -> PlanningProblem:
    """The cell's planning problem (ValueError naming a bad parameter)."""
    model = ApproachModel(float(cell["distance"]), sensed_distance=float(cell["sensed_distance"]),
                          **{k: float(cell[k]) for k in _MODEL_KEYS})
    impact = ImpactModel(**{k: float(cell[f"impact_{k}"]) for k in _IMPACT_KEYS})
    return PlanningProblem(model, impact, **{k: float(cell[k]) for k in _PROBLEM_KEYS})


def protocol(cell: dict[str, Any]) -> TrialProtocol:
    return TrialProtocol(trials=1, tau_max=float(cell["tau_max"]), f_max=float(cell["f_max"]),
                         target_force=float(cell["target_force"]),
                         contact_threshold=float(cell["contact_threshold"]), hold_time=float(cell["hold_time"]),
                         early_stop=cell["early_stop"])


def check(cell: dict[str, Any]) -> None:
    choice(cell, "planner", tuple(PLANNERS))
    flag(cell, "early_stop")
    if choice(cell, "simulator", SIMULATORS) == "pybullet":
        for name in ("sigma_w", "sigma_c"):
            if float(cell[name]) != 0.0:
                raise ValueError(f"{name}={cell[name]!r}: the pybullet trials draw only sigma_w0 and sigma_m "
                                 f"(the arm starts exactly at home); set it to 0")
        if float(cell["distance"]) != PYBULLET_DISTANCE:
            raise ValueError(f"distance={cell['distance']!r}: puma_sim's table top lies {PYBULLET_DISTANCE} m "
                             f"below home")
    problem(cell)
    protocol(cell)


def prepare(cell: dict[str, Any]) -> Prepared:
    """Plan the cell's approach: its profile and predicted Psi{S}."""
    plan = PLANNERS[cell["planner"]](problem(cell))
    info = {"duration [s]": plan.profile.duration, "peak speed [m/s]": float(np.max(plan.profile.v))}
    return Prepared({"success": float(plan.success)}, info, plan.profile)


def trials(cell: dict[str, Any], prepared: Prepared, seeds: Sequence[np.random.SeedSequence]) -> list[Outcome]:
    """One trial per seed of the planned profile (``core`` or ``pybullet``, module docstring)."""
    if cell["simulator"] == "pybullet":
        return run_in_process("velocity_profile", SIM_TRIALS, cell, prepared, seeds)
    pb = problem(cell)
    return [{"success": bool(simulate_trials(pb.model, prepared.payload, pb.impact, pb.tau_max, pb.f_max, 1,
                                             np.random.default_rng(s))[0].success)} for s in seeds]


def _approach() -> tuple[GuardedApproach, float]:
    """The suite's guarded approach with puma_sim's admittance, and its wrench period [s]."""
    base = base_parameters()
    return GuardedApproach(float(base["admittance"])), 1.0 / float(base["publish_rate"])


def sim_parameters(cell: dict[str, Any]) -> dict[str, Any]:
    """puma_sim's parameters for the cell: compliant, its noises, the guard armed straight down."""
    approach, _ = _approach()
    return {"compliant": True, "sigma_m": float(cell["sigma_m"]), "sigma_w0": float(cell["sigma_w0"]),
            "sigma_w": 0.0, "sigma_w_slope": 0.0, **approach.guard_parameters(protocol(cell), np.array(DOWN))}


def sim_trial(sim: Any, cell: dict[str, Any], prepared: Prepared, seed: np.random.SeedSequence) -> Outcome:
    """One trial of the cell's profile on ``sim`` (either transport), the table drawn from ``seed``."""
    approach, period = _approach()
    s = sim_seed(seed)
    fresh_reset(sim, s)
    record = run_trial(sim, prepared.payload, np.array(DOWN), protocol(cell), approach, period, seed=s)
    return {"success": bool(record.success)}


SIM_TRIALS = SimTrials(lambda cell: cell["simulator"] == "pybullet", sim_parameters, sim_trial)
EXPERIMENT = Experiment("velocity_profile", "planned approach profiles: predicted Psi{S} against trials",
                        _defaults(), check, prepare, trials, SIM_TRIALS)
