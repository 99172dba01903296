"""The peg-in-hole step (paper Fig. 8): the eq. 8 plan, the executed-optimal plan and the closed-loop
policy side by side, predicted and measured, and the plan the planner node serves run in puma_sim."""
from __future__ import annotations

import json
import math
import threading
from collections.abc import Mapping
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

import numpy as np
import rclpy
from rclpy.signals import SignalHandlerOptions

from puma_uncertainty.campaigns import peg_in_hole as peg_adapter
from puma_uncertainty.clients import peg_in_hole as peg_client
from puma_uncertainty.figures import peg_in_hole as peg_figures
from puma_uncertainty.peg_in_hole import optimiser as op, paper_setting
from puma_uncertainty.peg_in_hole.comparison import Row
from puma_uncertainty.protocols import peg_in_hole as protocol
from puma_uncertainty.ros.peg_in_hole_server import PARAMS, PREFIX
from puma_uncertainty.suite.in_process import in_process_spec, result_rows, run_plans
from puma_uncertainty.suite.step_api import ClientStep, Context, StepResult, run_sim_overrides

# closed-loop trials per run (prediction and measurement): the policy re-plans every move of every
# trial, about 100 x the cost of an open-loop 2-D trial
MAX_CLOSED = 300


class PegInHoleStep(ClientStep):
    """Peg-in-hole (paper Fig. 8): the planners side by side, and the served plan in puma_sim.

    The ROS-free protocol (:func:`puma_uncertainty.protocols.peg_in_hole.run`) plans on the
    paper's notch with the paper's model as the planner node does (its ``peg_in_hole.*``
    parameters: :func:`peg_planning_settings`), and predicts and measures in 2-D trials the eq. 8
    plan, the executed-optimal plan, the closed-loop policy on it (with and without a position
    sensor) and heading straight to the goal; then the plan from ``/planner/plan_peg_in_hole``
    (the one the node serves, ``peg_in_hole.planner``) is executed in puma_sim (compliant mode,
    fixture = the plan's obstacle) by :func:`~puma_uncertainty.clients.peg_in_hole.run_trials`
    against its prediction.  Then the open-loop plans (eq. 8, executed-optimal, straight) run
    ``peg_in_hole_in_process_trials`` trials each on pybullet on the run's Dask workers
    (:mod:`puma_uncertainty.suite.in_process`: puma_sim's trial protocol in process, each trial's
    start and noise from its own seed) against the 2-D model's predictions on the scene the round
    tool meets there (the fixture's C-space, as the served plan's trials through ROS).
    """

    name = "peg-in-hole"
    nodes = ("puma_sim", "planner")
    geometry = "notch"
    in_process_option = "peg_in_hole_in_process_trials"

    def __init__(self) -> None:
        self._plans: Future | None = None      # the eq. 8 and executed-optimal plans, from :meth:`start`
        self._campaign: Future | None = None   # their trials in process: (result or None, why none)

    def node_parameters(self, options: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
        return {"puma_sim": {**run_sim_overrides(options), "compliant": True}}

    def start(self, context: Context) -> None:
        """Plan, then run the plans' trials in process, from the start of the run on (the plans need
        nothing the other steps measure): the workers fill the cores the ROS steps leave."""
        self._plans, self._campaign = Future(), Future()
        threading.Thread(target=self._plans_in_process, args=(context,), name="peg-in-process", daemon=True).start()

    def _plans_in_process(self, context: Context) -> None:
        """Into :attr:`_plans` the eq. 8 and executed-optimal plans, into :attr:`_campaign` their
        campaign's result (or None) and why none (or None); an error into whichever was next."""
        plans, campaign = self._plans, self._campaign
        try:
            scene, model = paper_setting.scene(self.geometry), paper_setting.PAPER_MODEL
            planning = peg_planning_settings(context.node_parameters.get("planner", {}))
            settings = {k: v for k, v in planning.items() if k != "planner"}
            planned = protocol.plans(scene, model, scene.start, **settings)
            plans.set_result(planned)
            spec, no_in_process = self._in_process_spec(context, planning)
            if spec is None:
                campaign.set_result((None, no_in_process))
                return
            directions = {"optimised": planned[0].directions, "executed": planned[1].directions,
                          "straight": op.straight_directions(scene, scene.start)}
            # predicted on the scene the round tool meets in pybullet (its C-space), not the 2-D trials'
            given = [peg_adapter.predicted(cell, directions[cell["plan"]]) for cell in spec.cells]
            campaign.set_result((run_plans(context, spec, given), None))
        except BaseException as error:  # noqa: BLE001 - raised again in run()
            (plans if not plans.done() else campaign).set_exception(error)

    def run(self, context: Context) -> StepResult:
        options = context.options
        trials, samples = int(options["peg_in_hole_trials"]), int(options["peg_in_hole_samples"])
        sim_trials = int(options.get("peg_in_hole_sim_trials", trials))
        n_in_process = int(options.get(self.in_process_option, 0))
        scene, model = paper_setting.scene(self.geometry), paper_setting.PAPER_MODEL
        planning = peg_planning_settings(context.node_parameters.get("planner", {}))
        context.progress.total(2 + sim_trials + 3 * n_in_process)
        context.log(f"planning on {self.geometry} as the planner node does ({planning}), {trials} 2-D trials")
        if self._plans is None:   # not started with the run: now
            self.start(context)
        # the puma_sim trials (other processes: the planner node plans, puma_sim runs) go on while
        # this process computes the 2-D comparison
        with ThreadPoolExecutor(max_workers=1) as pool:
            running = pool.submit(_sim_trials, scene, model, sim_trials, context.seed) if sim_trials > 0 else None
            planned = self._plans.result()
            comparison = protocol.run(scene, model, n_trials=trials, n_predict=max(20 * trials, 2000),
                                      n_closed=min(MAX_CLOSED, trials), seed=context.seed, planned=planned, **planning)
            context.progress.advance(2)
            served = comparison.served
            context.progress.note(predicted=served.predicted, measured_2d=served.measured)
            sim = None if running is None else running.result()
        context.progress.advance(sim_trials)
        campaign, no_in_process = self._campaign.result()
        self._plans = self._campaign = None
        spec = None if campaign is None else campaign.spec
        rows = [_row(r, _LABELS[r.planner]) for r in comparison.rows]
        if spec is not None:
            names = [f"{_LABELS[_ROW_OF[plan]]}, pybullet in process" for plan in spec.grid["plan"]]
            rows += [_in_process_row(r, cell.prepared.info["predicted_se"])
                     for r, cell in zip(result_rows(campaign, names), campaign.cells)]
        sim_row = None
        if sim is not None:
            # the plan puma_sim ran is the planner node's, predicted by the client for that plan
            sim_row = Row(f"{comparison.planner}, puma_sim", sim.directions, sim.predicted, sim.predicted_se,
                          sim.rate, sim.se, sim.trials)
            rows.append({**_row(sim_row, f"{_LABELS[comparison.planner]}, served, puma_sim"),
                         "successes": sim.successes, "binomial_p": sim.p_value, "agrees": sim.agrees})
        data = context.data_dir(self.name)
        (data / "comparison.json").write_text(json.dumps(
            {**comparison.as_dict(), "sim": None if sim is None else sim.as_dict()}, indent=1, default=float))
        figures = self._figures(context, comparison, sim_row, samples)
        details = _details(self.geometry, comparison, planning, samples, model, sim)
        details["in-process trials"] = no_in_process or (
            "the 2-D plans' directions open loop on pybullet (the puma_sim trial protocol) on the run's Dask workers")
        details["pybullet rows predicted on"] = (
            "the scene the round tool's axis meets on the fixture (its C-space: the obstacle's convex corners "
            "rounded by the tool's radius), not the 2-D rows' sharp polygon: a pybullet trial meets that scene")
        return StepResult(results={"side_by_side": rows, "details": details}, figures=figures,
                          headline=_headline(comparison, sim))

    def _in_process_spec(self, context: Context, planning: Mapping[str, Any]) -> tuple[Any, str | None]:
        """The campaign of the open-loop plans' pybullet trials in process (None and why not)."""
        n = int(context.options.get("peg_in_hole_in_process_trials", 0))
        settings = {"simulator": "pybullet", "geometry": self.geometry, "estimator": planning["estimator"],
                    "n_samples": planning["n_samples"], "n_grid": planning["n_grid"],
                    "max_steps": planning["max_steps"], "executed_samples": planning["executed_samples"],
                    "plan_seed": planning["plan_seed"], "n_predict": max(20 * n, 2000)}
        # the trial sets its fixture, noise and friction on puma_sim itself
        return in_process_spec(context, "peg_in_hole_in_process_trials", "peg_in_hole", settings, "plan",
                               tuple(_ROW_OF), context.node_parameters.get("puma_sim", {}), trial_sets_cell=True)

    def _figures(self, context: Context, comparison: Any, sim_row: Any, samples: int) -> dict[str, str]:
        figures = {}
        try:  # a figure must not lose the numbers
            scene, model = paper_setting.scene(self.geometry), paper_setting.PAPER_MODEL
            path = context.figures_dir / "peg_in_hole_plan.png"
            peg_figures.figure(scene, model, comparison.eq8, path, paper_n=samples)
            figures["eq. 8 plan A, B, C, ... with uncertainty circles (cf. paper Fig. 8)"] = context.relative(path)
            path = context.figures_dir / "peg_in_hole_comparison.png"
            rows = comparison.rows + ([] if sim_row is None else [sim_row])
            peg_figures.comparison_figure({self.geometry: rows}, path,
                                          plans={"eq8": comparison.eq8, "executed": comparison.executed},
                                          scene=scene)
            figures["the planners side by side: paths, predicted and measured success"] = context.relative(path)
        except Exception as failure:
            context.log(f"peg-in-hole figure failed: {failure}")
        return figures


def _details(geometry: str, comparison: Any, planning: Mapping[str, Any], samples: int, model: Any,
             sim: Any) -> dict[str, Any]:
    plan = comparison.plan
    details = {
        "geometry": geometry, "served plan (planner node's peg_in_hole.planner)": comparison.planner,
        "planning estimator (as the planner node)": planning["estimator"],
        "planning samples per decision": planning["n_samples"],
        "executed-plan samples (common random numbers)": planning["executed_samples"],
        "Monte-Carlo points of eq. 13 (figure)": samples,
        "executed over eq. 8: z (2-D trials)": comparison.executed_over_eq8_z,
        "served over straight: z (2-D trials)": comparison.improvement_z,
        "eq. 8 waypoints A, B, C, ...": _rounded(comparison.eq8.waypoints),
        "executed-optimal waypoints": _rounded(comparison.executed.waypoints),
        "waypoints A, B, C, ...": _rounded(plan.waypoints),
        "sigma_0": model.sigma_0, "sigma_m": model.sigma_m, "v": model.v, "dt": model.dt, "mu": model.mu}
    if sim is not None:
        details.update({"puma_sim: the planner node's waypoints": _rounded(sim.waypoints),
                        "puma_sim: largest direction difference from the suite's plan [rad]":
                            _largest_difference(sim.directions, plan.directions),
                        "puma_sim: binomial p of the prediction": sim.p_value})
    return details


def _headline(comparison: Any, sim: Any) -> str:
    measured = {name: comparison.row(name).measured for name in ("eq8", "executed", "closed loop")}
    return (f"Psi eq. 8 {measured['eq8']:.2f}, executed {measured['executed']:.2f}, closed loop "
            f"{measured['closed loop']:.2f} (2-D, predicted {comparison.served.predicted:.2f} for the served plan)"
            + ("" if sim is None else f", puma_sim {sim.successes}/{sim.trials} (pred. {sim.predicted:.2f})"))


_ROW_OF = {"optimised": "eq8", "executed": "executed", "straight": "straight"}
"""the campaign's open-loop plans and the comparison's rows that hold them"""


def _in_process_row(row: Mapping[str, Any], predicted_se: float) -> dict[str, Any]:
    """A side-by-side row of a plan's in-process trials (:func:`.in_process.result_rows`'s row)."""
    return {"name": row["name"], "trials": row["trials"], "successes": row["successes"],
            "predicted": row["predicted"], "predicted_se": predicted_se, "measured": row["measured"],
            "measured_se": math.sqrt(row["measured"] * (1 - row["measured"]) / row["trials"]),
            "z": row["z"], "binomial_p": row["binomial_p_value"], "agrees": row["agrees_3_sigma"]}


_LABELS = {"eq8": "eq. 8 plan (paper)", "executed": "executed-optimal plan", "closed loop": "closed loop",
           "closed loop, sensor": "closed loop, position sensor", "straight": "straight to the goal"}


def _sim_trials(scene: Any, model: Any, n_trials: int, seed: int) -> Any:
    # the client spins its own node on rclpy's default context: one without signal handlers
    owns = not rclpy.ok()
    if owns:
        rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    try:
        return peg_client.run_trials(scene, model, n_trials=n_trials, seed=seed)
    finally:
        if owns:
            rclpy.try_shutdown()


def _row(row: Any, name: str) -> dict[str, Any]:
    """A results row: the comparison's numbers, 2-D successes from the measured rate."""
    return {"name": name, "trials": row.n_trials, "successes": int(round(row.measured * row.n_trials)),
            "predicted": row.predicted, "predicted_se": row.predicted_se, "measured": row.measured,
            "measured_se": row.measured_se, "z": row.agreement_z, "agrees": bool(abs(row.agreement_z) <= 3.0)}


def peg_planning_settings(planner: Mapping[str, Any]) -> dict[str, Any]:
    """How the planner node plans peg-in-hole (its declared defaults under ``planner``, the
    parameters it was started with): ``planner`` (the plan it serves), ``estimator``,
    ``n_samples``, ``n_grid``, ``max_steps``, ``executed_samples`` and its ``seed`` as
    ``plan_seed``, as :func:`~puma_uncertainty.protocols.peg_in_hole.run` takes them.  The suite
    plans with them, so that the plans it reports are the ones the node serves (with the paper's
    N = 200 points the eq. 8 decision is a coin toss on some seeds: a planned Psi 0.38, worse than
    heading straight, where 10^4 samples plan 0.74)."""
    values = {row.name: row.default for row in PARAMS}
    values.update({name: value for name, value in planner.items() if name in values})
    return {"planner": str(values[PREFIX + "planner"]), "estimator": str(values[PREFIX + "estimator"]),
            "n_samples": int(values[PREFIX + "n_samples"]), "n_grid": int(values[PREFIX + "n_grid"]),
            "max_steps": int(values[PREFIX + "max_steps"]),
            "executed_samples": int(values[PREFIX + "executed_samples"]), "plan_seed": int(values[PREFIX + "seed"])}


def _largest_difference(a: Any, b: Any) -> float:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.shape != b.shape:
        return float("inf")
    return float(np.max(np.abs(np.angle(np.exp(1j * (a - b)))))) if a.size else 0.0


def _rounded(points: Any) -> list[list[float]]:
    return [[round(float(c), 4) for c in point] for point in points]
