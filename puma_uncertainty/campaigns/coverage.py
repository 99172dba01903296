"""The estimator's coverage as a campaign adapter: do its intervals cover the injected sigmas?

A trial is one run of the control-uncertainty protocol (``n_directions`` x ``n_runs`` lines at the
first ``n_places`` places, sensor ``sigma_c`` [m] with ``quantization`` [m], control ``sigma_m``
[m^(1/2)]) fitted by ``method`` (``ml``: maximum likelihood with profile intervals, ``wls`` /
``ols``: weighted / plain least squares); its events say whether the ``level`` interval of each
sigma covers the injected value (sigma_c: the effective one, quantization included).  The
prediction of both events is ``level``.

``simulator``: ``core``, the core-level protocol (``protocols.control.simulate``, the sensor read
at ``rate`` Hz), or ``pybullet``: the lines the suite's control step runs
(``protocols.control_lines.LineRunner``) on puma_sim in the worker's process
(:class:`~puma_uncertainty.transport.in_process.InProcessSim`) with the control step's simulator
settings (``control_lines.simulator_parameters``; tool_pose at ``rate`` Hz, which puma_sim must
accept), each place's lines from a reset seeded from the trial's seed
(:func:`~puma_uncertainty.protocols.simulator.trial_seed` of :func:`.experiment.sim_seed` and the
place), cut into runs and fitted by the estimator the suite and the node use
(``estimation.merge``: ``segment_runs``, ``fit_runs``) with the suite's config (the estimator
node's parameter file, its stationary window the protocol's): one fit gives all three methods.
"""
from __future__ import annotations

import itertools
from collections.abc import Sequence
from typing import Any

import numpy as np

from puma_uncertainty.campaigns.experiment import Experiment, Outcome, Prepared, SimTrials, choice, sim_seed
from puma_uncertainty.campaigns.simulators import base_parameters, fresh_reset, run_in_process
from puma_uncertainty.estimation.fit import FitResult, least_squares, maximum_likelihood
from puma_uncertainty.estimation.merge import Segment, fit_runs, segment_runs
from puma_uncertainty.estimation.settings import estimator_config as from_values
from puma_uncertainty.paths import node_params_file, read_params_file
from puma_uncertainty.protocols.control import (DEFAULT_PLACES, NOISE_MODELS, ControlUncertaintyProtocol,
                                                effective_sigma_c, simulate)
from puma_uncertainty.protocols.control_lines import LineRunner, commands, simulator_parameters, stationary_window
from puma_uncertainty.protocols.simulator import trial_seed

METHODS = ("ml", "wls", "ols")
SIMULATORS = ("core", "pybullet")
_PROTOCOL = ControlUncertaintyProtocol()
DEFAULTS: dict[str, Any] = {"sigma_c": 2.54e-4, "sigma_m": 1.4e-3, "quantization": 0.0, "noise_model": "sde",
                            "method": "ml", "level": 0.95, "rate": 25.0, "n_directions": _PROTOCOL.n_directions,
                            "n_runs": _PROTOCOL.n_runs, "n_places": len(DEFAULT_PLACES),
                            "speed": _PROTOCOL.speed, "length": _PROTOCOL.length, "simulator": "core"}


def protocol(cell: dict[str, Any]) -> ControlUncertaintyProtocol:
    n_places = cell["n_places"]
    if not (isinstance(n_places, int) and 1 <= n_places <= len(DEFAULT_PLACES)):
        raise ValueError(f"n_places={n_places!r}: must be an integer in 1 .. {len(DEFAULT_PLACES)}")
    return ControlUncertaintyProtocol(n_directions=int(cell["n_directions"]), n_runs=int(cell["n_runs"]),
                                      places=DEFAULT_PLACES[:n_places], speed=float(cell["speed"]),
                                      length=float(cell["length"]))


def check(cell: dict[str, Any]) -> None:
    choice(cell, "method", METHODS)
    choice(cell, "noise_model", NOISE_MODELS)
    for name in ("sigma_c", "sigma_m", "quantization"):
        if not (np.isfinite(float(cell[name])) and float(cell[name]) >= 0):
            raise ValueError(f"{name}={cell[name]!r}: must be finite and >= 0")
    if not 0.0 < float(cell["level"]) < 1.0:
        raise ValueError(f"level={cell['level']!r}: must lie in (0, 1)")
    if not float(cell["rate"]) > 0:
        raise ValueError(f"rate={cell['rate']!r}: must be > 0 [Hz]")
    protocol(cell)
    if choice(cell, "simulator", SIMULATORS) == "pybullet":
        physics = float(base_parameters()["physics_rate"])
        steps = physics / float(cell["rate"])
        if abs(steps - round(steps)) > 1e-9:
            raise ValueError(f"rate={cell['rate']!r}: puma_sim publishes tool_pose every whole number of "
                             f"physics steps; must divide physics_rate={physics:g}")


def prepare(cell: dict[str, Any]) -> Prepared:
    """The prediction (``level`` for both events); a pybullet cell's lines with their start
    configurations (the IK once per cell, not per trial)."""
    level = float(cell["level"])
    lines = protocol(cell).lines() if cell["simulator"] == "pybullet" else None
    return Prepared({"sigma_c": level, "sigma_m": level}, payload=lines)


def _outcome(fit: FitResult, cell: dict[str, Any]) -> Outcome:
    truth_c = effective_sigma_c(float(cell["sigma_c"]), float(cell["quantization"]))
    c, m = fit.covers(truth_c, float(cell["sigma_m"]))
    return {"sigma_c": bool(c), "sigma_m": bool(m)}


def trials(cell: dict[str, Any], prepared: Prepared, seeds: Sequence[np.random.SeedSequence]) -> list[Outcome]:
    """One estimate per seed (``core`` or ``pybullet``, module docstring)."""
    if cell["simulator"] == "pybullet":
        return run_in_process("estimator_coverage", SIM_TRIALS, cell, prepared, seeds)
    p = protocol(cell)
    lines = p.lines(with_ik=False)
    level, q = float(cell["level"]), float(cell["quantization"])
    out = []
    for s in seeds:
        data = simulate(p, float(cell["sigma_c"]), float(cell["sigma_m"]), np.random.default_rng(s), quantization=q,
                        noise_model=cell["noise_model"], rate=float(cell["rate"]), lines=lines).crossings().data
        if cell["method"] == "ml":
            fit = maximum_likelihood(data, level=level)
        else:
            fit = least_squares(data, weighted=cell["method"] == "wls", level=level)
        out.append(_outcome(fit, cell))
    return out


def sim_parameters(cell: dict[str, Any]) -> dict[str, Any]:
    """puma_sim's parameters for the cell: the control step's rates and acceleration limit, tool_pose
    at ``rate``, the cell's noises."""
    return {**simulator_parameters(protocol(cell)), "publish_rate": float(cell["rate"]),
            "sigma_c": float(cell["sigma_c"]), "quantization": float(cell["quantization"]),
            "sigma_m": float(cell["sigma_m"]), "noise_model": cell["noise_model"]}


def cell_estimator_config(cell: dict[str, Any]) -> Any:
    """The suite's estimator config (the node's parameter file, the protocol's stationary window) at
    the cell's interval level."""
    parameters = read_params_file(node_params_file("uncertainty_estimator"), "uncertainty_estimator")
    return from_values({**parameters, "stationary_window": stationary_window(protocol(cell)),
                        "interval_level": float(cell["level"])})


def sim_estimate(sim: Any, cell: dict[str, Any], prepared: Prepared, seed: np.random.SeedSequence) -> Any:
    """The estimate (``estimation.estimator.Estimate``) of the cell's lines on ``sim`` (either
    transport), each place's lines from a reset of their own (module docstring)."""
    p, config = protocol(cell), cell_estimator_config(cell)
    runner = LineRunner(sim)
    keyed, rejected = [], []
    for place, group in itertools.groupby(prepared.payload, key=lambda line: line.place_index):
        lines = list(group)
        s = trial_seed(sim_seed(seed), place)
        fresh_reset(sim, s)
        done = runner.run_segment(lines, p, reset=True, seed=s)
        sim.set_paused(True)
        ct, cv = commands(done)
        poses = sim.collected("tool_pose")
        pt = np.array([x.stamp for x in poses])
        pp = np.array([x.values[:3] for x in poses]).reshape(-1, 3)
        segment = Segment(runner.last_segment_base, done[-1].t_end + runner.grid, tuple(c.t_start for c in done),
                          tuple(c.line.index for c in done))
        k, r = segment_runs(segment, ct, cv, pt, pp, config)
        keyed += k
        rejected += r
    return fit_runs(keyed, rejected, config)


def sim_trial(sim: Any, cell: dict[str, Any], prepared: Prepared, seed: np.random.SeedSequence) -> Outcome:
    """One trial on ``sim``: whether the intervals of :func:`sim_estimate` by ``method`` cover."""
    estimate = sim_estimate(sim, cell, prepared, seed)
    return _outcome({"ml": estimate.ml, "wls": estimate.wls, "ols": estimate.ols}[cell["method"]], cell)


SIM_TRIALS = SimTrials(lambda cell: cell["simulator"] == "pybullet", sim_parameters, sim_trial)
EXPERIMENT = Experiment("estimator_coverage", "the estimator's intervals: coverage of the injected sigmas",
                        DEFAULTS, check, prepare, trials, SIM_TRIALS)
