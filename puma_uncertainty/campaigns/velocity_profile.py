"""The velocity-profile experiment as a campaign adapter: plan, then trials of the plan.

A cell plans the approach with ``planner`` (``dp``: the global programme, ``step_by_step``: the
paper's, ``constant``: the best constant speed; :mod:`puma_uncertainty.velocity_profile.planner`)
and its Psi{S} is the prediction.  Trials (``simulator``): ``core``, the core-level 1-D trial
(``experiments.velocity_profile.simulate_trials``), or ``pybullet``, the ROS-free trial protocol
on a compliant :class:`~puma_uncertainty.sim.simulation.PumaSimulation` (``run_sim_trial``; one
simulator per worker process, reset with each trial's seed, so the table is re-drawn from it).

Defaults are the planner node's (config/planner.yaml: limits, impact model, environment); the
tool starts ``distance`` = 0.10 m above the nominal table top of puma_sim's default world, which
the pybullet trials require.
"""
from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from puma_uncertainty.campaigns.experiment import Experiment, Outcome, Prepared, choice, int_seed
from puma_uncertainty.experiments.processes import read_params_file
from puma_uncertainty.experiments.velocity_profile import TrialProtocol, run_sim_trial, simulate_trials
from puma_uncertainty.paths import config_file
from puma_uncertainty.velocity_profile.impact import ImpactModel
from puma_uncertainty.velocity_profile.model import ApproachModel
from puma_uncertainty.velocity_profile.planner import (PlanningProblem, best_constant_velocity, plan_dp,
                                                       plan_step_by_step)

PLANNERS = {"dp": plan_dp, "step_by_step": plan_step_by_step, "constant": best_constant_velocity}
SIMULATORS = ("core", "pybullet")
DOWN = (0.0, 0.0, -1.0)   # the approach, base frame: straight down onto the table
_PROBLEM_KEYS = ("tau_max", "f_max", "v_max", "a_max", "resolution", "overshoot_sigmas")
_MODEL_KEYS = ("sigma_w0", "sigma_w", "sigma_c", "sigma_m")
_IMPACT_KEYS = ("gain", "offset", "noise", "noise_slope")


def _defaults() -> dict[str, Any]:
    planner = read_params_file(config_file("planner.yaml"), "planner")   # FileNotFoundError says where
    vp = {k.split(".", 1)[1]: v for k, v in planner.items() if k.startswith("velocity_profile.")}
    protocol = TrialProtocol()
    out: dict[str, Any] = {"planner": "dp", "simulator": "core", "distance": 0.10, "sensed_distance": 0.0}
    out.update({k: float(vp[k]) for k in _PROBLEM_KEYS + _MODEL_KEYS if k in vp})
    out.update({f"impact_{k}": float(vp[f"impact_{k}"]) for k in _IMPACT_KEYS})
    out.update(target_force=float(vp.get("target_force", protocol.target_force)),
               contact_threshold=protocol.contact_threshold, hold_time=protocol.hold_time)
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
                         contact_threshold=float(cell["contact_threshold"]), hold_time=float(cell["hold_time"]))


def check(cell: dict[str, Any]) -> None:
    choice(cell, "planner", tuple(PLANNERS))
    if choice(cell, "simulator", SIMULATORS) == "pybullet":
        for name in ("sigma_w", "sigma_c"):
            if float(cell[name]) != 0.0:
                raise ValueError(f"{name}={cell[name]!r}: the pybullet trials draw only sigma_w0 and sigma_m "
                                 f"(the arm starts exactly at home); set it to 0")
    problem(cell)
    protocol(cell)


def prepare(cell: dict[str, Any]) -> Prepared:
    """Plan the cell's approach: its profile and predicted Psi{S}."""
    plan = PLANNERS[cell["planner"]](problem(cell))
    info = {"duration [s]": plan.profile.duration, "peak speed [m/s]": float(np.max(plan.profile.v))}
    return Prepared({"success": float(plan.success)}, info, plan.profile)


def trials(cell: dict[str, Any], prepared: Prepared, seeds: Sequence[np.random.SeedSequence]) -> list[Outcome]:
    """One trial per seed of the planned profile (``core`` or ``pybullet``, module docstring)."""
    profile = prepared.payload
    if cell["simulator"] == "core":
        pb = problem(cell)
        return [{"success": bool(simulate_trials(pb.model, profile, pb.impact, pb.tau_max, pb.f_max, 1,
                                                 np.random.default_rng(s))[0].success)} for s in seeds]
    sim = _simulation(float(cell["sigma_m"]), float(cell["sigma_w0"]))
    series = protocol(cell)
    out = []
    for s in seeds:
        sim.reset(seed=int_seed(s))       # the table re-drawn from this trial's seed
        record = run_sim_trial(sim, profile, np.array(DOWN), series, sim.config.admittance)
        out.append({"success": bool(record.success)})
    return out


_SIMULATIONS: dict[tuple[float, float], Any] = {}


def _simulation(sigma_m: float, sigma_w0: float) -> Any:
    """The worker process's compliant simulator for these noises (built once: ~0.5 s)."""
    key = (sigma_m, sigma_w0)
    if key not in _SIMULATIONS:
        from puma_uncertainty.sim.simulation import PumaSimulation, SimConfig

        for old in _SIMULATIONS.values():
            old.close()
        _SIMULATIONS.clear()
        _SIMULATIONS[key] = PumaSimulation(SimConfig(compliant=True, sigma_m=sigma_m, sigma_w0=sigma_w0))
    return _SIMULATIONS[key]


EXPERIMENT = Experiment("velocity_profile", "planned approach profiles: predicted Psi{S} against trials",
                        _defaults(), check, prepare, trials)
