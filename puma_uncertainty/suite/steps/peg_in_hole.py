"""The peg-in-hole step (paper Fig. 8): the success-probability plan against the straight-to-goal baseline."""
from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any

from puma_uncertainty.suite.step_api import ClientStep, Context, StepResult, sim_parameters


class PegInHoleStep(ClientStep):
    """Peg-in-hole (paper Fig. 8): the success-probability plan against the straight-to-goal baseline.

    The ROS-free protocol (:func:`puma_uncertainty.protocols.peg_in_hole.run`) plans on the
    paper's notch with the paper's model, predicts Psi by Monte Carlo and measures it in 2-D
    trials (plan and baseline); then the plan from ``/planner/plan_peg_in_hole`` is executed in
    puma_sim (compliant mode, fixture = the plan's obstacle) by
    :func:`~puma_uncertainty.clients.peg_in_hole.run_trials`.
    """

    name = "peg-in-hole"
    nodes = ("puma_sim", "planner")
    geometry = "notch"

    def node_parameters(self, options: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
        return {"puma_sim": {**sim_parameters(options), "compliant": True}}

    def run(self, context: Context) -> StepResult:
        import rclpy
        from rclpy.signals import SignalHandlerOptions

        from puma_uncertainty.clients import peg_in_hole as peg_client
        from puma_uncertainty.protocols import peg_in_hole as protocol
        from puma_uncertainty.peg_in_hole import paper_setting

        options = context.options
        trials, samples = int(options["peg_in_hole_trials"]), int(options["peg_in_hole_samples"])
        sim_trials = int(options.get("peg_in_hole_sim_trials", trials))
        scene, model = paper_setting.scene(self.geometry), paper_setting.PAPER_MODEL
        planning = peg_planning_settings(context.node_parameters.get("planner", {}))
        context.progress.total(2 + sim_trials)
        context.log(f"planning on {self.geometry} as the planner node does ({planning}), {trials} 2-D trials")
        comparison = protocol.run(scene, model, n_trials=trials, n_predict=max(20 * trials, 2000),
                                  seed=context.seed, **planning)
        context.progress.advance(2)
        context.progress.note(predicted=comparison.predicted, measured_2d=comparison.measured)
        # the client spins its own node on rclpy's default context: one without signal handlers
        owns = not rclpy.ok()
        if owns:
            rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
        try:
            sim = peg_client.run_trials(scene, model, n_trials=sim_trials, seed=context.seed) \
                if sim_trials > 0 else None
        finally:
            if owns:
                rclpy.try_shutdown()
        context.progress.advance(sim_trials)
        rows = [
            {"name": "success-probability plan, 2-D trials", "predicted": comparison.predicted,
             "trials": trials, "successes": int(round(comparison.measured * trials)),
             "measured": comparison.measured},
            {"name": "straight to the goal, 2-D trials", "predicted": None, "trials": trials,
             "successes": int(round(comparison.straight * trials)), "measured": comparison.straight},
        ]
        if sim is not None:
            # the plan puma_sim ran is the planner node's, predicted by the client for that plan
            rows.append({"name": "success-probability plan, puma_sim", "predicted": sim.predicted,
                         "trials": sim.trials, "successes": sim.successes, "measured": sim.rate})
        data = context.data_dir(self.name)
        (data / "comparison.json").write_text(json.dumps(
            {**comparison.as_dict(), "sim": None if sim is None else
             {"successes": sim.successes, "trials": sim.trials, "finals": sim.finals, "predicted": sim.predicted,
              "predicted_se": sim.predicted_se, "directions": sim.directions, "waypoints": sim.waypoints}},
            indent=1, default=float))
        figures = {}
        try:
            from puma_uncertainty.figures import peg_in_hole as peg_figures

            path = context.figures_dir / "peg_in_hole_plan.png"
            peg_figures.figure(scene, model, comparison.plan, path, paper_n=samples)
            figures["planned path A, B, C, ... with uncertainty circles (cf. paper Fig. 8)"] = context.relative(path)
        except Exception as failure:  # a figure must not lose the numbers
            context.log(f"peg-in-hole figure failed: {failure}")
        results = {"planners": rows, "details": {
            "geometry": self.geometry, "planning estimator (as the planner node)": planning["estimator"],
            "planning samples per decision": planning["n_samples"], "Monte-Carlo points of eq. 13 (figure)": samples,
            "predicted standard error": comparison.predicted_se, "agreement z": comparison.agreement_z,
            "improvement over straight z": comparison.improvement_z,
            "waypoints A, B, C, ...": _rounded(comparison.plan.waypoints),
            **({} if sim is None else {"puma_sim: the planner node's waypoints": _rounded(sim.waypoints),
                                       "puma_sim: binomial p of the prediction": sim.p_value}),
            "sigma_0": model.sigma_0, "sigma_m": model.sigma_m, "v": model.v, "dt": model.dt, "mu": model.mu}}
        headline = (f"Psi predicted {comparison.predicted:.2f}, 2-D {comparison.measured:.2f} "
                    f"(straight {comparison.straight:.2f})"
                    + ("" if sim is None else f", puma_sim {sim.successes}/{sim.trials}"))
        return StepResult(results=results, figures=figures, headline=headline)


def peg_planning_settings(planner: Mapping[str, Any]) -> dict[str, Any]:
    """How the planner node plans peg-in-hole (its declared defaults under ``planner``, the
    parameters it was started with): ``estimator``, ``n_samples``, ``n_grid``, ``max_steps``, as
    :func:`~puma_uncertainty.protocols.peg_in_hole.run` takes them.  The suite's 2-D plan uses
    them too, so that the plan it reports is the kind puma_sim runs (with the paper's N = 200
    points the decision is a coin toss on some seeds: the suite's 1992 planned Psi 0.38, worse than
    heading straight, where 10^4 samples plan 0.74)."""
    from puma_uncertainty.ros.peg_in_hole_server import PARAMS, PREFIX

    values = {row.name: row.default for row in PARAMS}
    values.update({name: value for name, value in planner.items() if name in values})
    return {"estimator": str(values[PREFIX + "estimator"]), "n_samples": int(values[PREFIX + "n_samples"]),
            "n_grid": int(values[PREFIX + "n_grid"]), "max_steps": int(values[PREFIX + "max_steps"])}


def _rounded(points: Any) -> list[list[float]]:
    return [[round(float(c), 4) for c in point] for point in points]
