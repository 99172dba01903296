"""The velocity-profile step: each planner's profile executed on puma_sim against the uncertain table."""
from __future__ import annotations

import json
import time
from collections.abc import Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import Image
from std_msgs.msg import Float64

from puma_uncertainty.campaigns.experiment import Prepared
from puma_uncertainty.clients.velocity_profile import VelocityProfileClient
from puma_uncertainty.figures.velocity_profile import figure_planned_trials, figure_sweep
from puma_uncertainty.nodes.planner import sigmas_from_estimate
from puma_uncertainty.paths import node_params_file, read_params_file
from puma_uncertainty.protocols.simulator import trial_seed
from puma_uncertainty.protocols.velocity_profile import TrialProtocol, summarize
from puma_uncertainty.ros.parameter_client import set_remote_parameters
from puma_uncertainty.ros.qos import LATCHED, SENSOR_STREAM
from puma_uncertainty.ros.velocity_profile_server import PARAMS, planning_problem
from puma_uncertainty.sim.fixtures import TABLE_BELOW_HOME
from puma_uncertainty.suite.in_process import in_process_spec, matched, result_rows, run_plans
from puma_uncertainty.suite.vp_sweep import load_table
from puma_uncertainty.suite.step_api import ClientStep, Context, LatestMessage, StepResult, SuiteError, run_sim_overrides
from puma_uncertainty.velocity_profile.planner import best_constant_velocity
from puma_uncertainty.velocity_profile.success_map import parse_frame_id


def _planner_file_parameters() -> dict[str, Any]:
    return read_params_file(node_params_file("planner"), "planner")


VP = "velocity_profile."
SETTING = {VP + "tau_max": 2.0, VP + "f_max": 14.0}
"""The run's limits [s], [N] over config/planner.yaml's (6 s, 20 N, where every planner predicts
over 0.999 and nothing could disagree): Psi{S} 0.75 optimised, 0.74 step by step, 0.00 at the best
constant speed (with the estimate's sigma_c, sigma_m at seed 1992)."""
WORLD = ("sigma_w0", "sigma_w")
"""the environment's uncertainty, one parameter of each node: puma_sim's ``<key>`` draws the table,
the planner's ``velocity_profile.<key>`` is what it plans against"""


def one_world(file_values: Mapping[str, Any], planner: Mapping[str, Any],
              sim: Mapping[str, Any]) -> tuple[dict[str, float], dict[str, float]]:
    """What to set so that the planner and puma_sim share one environment uncertainty: (puma_sim's
    updates, the planner's).  ``file_values``: config/planner.yaml's (what :meth:`VelocityProfileStep.
    node_parameters` gave puma_sim), ``planner`` / ``sim``: the parameters the nodes started with
    (their files and this run's overrides).  The side whose value differs from the file's was
    overridden and the other follows it; ValueError when both were, differently, or when puma_sim's
    ``sigma_w_slope`` (which the planner has no counterpart for) is not 0."""
    if float(sim.get("sigma_w_slope", 0.0)) != 0.0:
        raise ValueError(f"puma_sim sigma_w_slope={sim['sigma_w_slope']!r}: the planner models no slope; "
                         f"leave it 0 for the velocity-profile step")
    to_sim: dict[str, float] = {}
    to_planner: dict[str, float] = {}
    for key in WORLD:
        if VP + key not in file_values and VP + key not in planner:
            continue
        filed = float(file_values.get(VP + key, planner[VP + key]))
        p, s = float(planner.get(VP + key, filed)), float(sim.get(key, filed))
        if p == s:
            continue
        if s == filed:
            to_sim[key] = p
        elif p == filed:
            to_planner[VP + key] = s
        else:
            raise ValueError(f"one world for the planner and the simulator: -p planner:{VP}{key}={p} and "
                             f"-p puma_sim:{key}={s} differ; override one side only (the other follows) "
                             f"or both alike")
    return to_sim, to_planner


class VelocityProfileStep(ClientStep):
    """Velocity profiles: each planner's profile executed on puma_sim against the uncertain table.

    The setting (:data:`SETTING`, over config/planner.yaml) is one where the planners differ: the
    optimiser (``velocity_profile.method`` ``optimised``, the search over brake and Lagrangian
    profiles) and the paper's ``step_by_step`` predict Psi{S} 0.75 and 0.74, the best constant
    speed 0.00 (it cannot both arrive within tau_max and stay under f_max).  The two methods plan
    through ``/planner/plan_velocity_profile`` (its latched ``~/success_probability`` is the
    predicted Psi{S}, ``~/success_map`` the map of Fig. 6); the constant speed is planned in the
    core on the planner's problem (``ros.velocity_profile_server.planning_problem`` with the
    estimate's sigma_c, sigma_m).  Every plan then runs ``velocity_profile_trials`` trials through
    ROS (:class:`~puma_uncertainty.clients.velocity_profile.VelocityProfileClient`; puma_sim
    re-draws the table at each reset from sigma_w0, the planner's environment model: one world,
    :func:`one_world`) and, at the same time, ``velocity_profile_in_process_trials`` more on the
    run's Dask workers (:mod:`puma_uncertainty.suite.in_process`: the same protocol on puma_sim in
    process), trial i seeded ``trial_seed(seed, i)`` on both, so the first trials are the same
    trials and each ROS row says how many outcomes the in-process trials repeated.  Each row holds
    the trials that started in contact beside the predicted P(s_c <= 0).  The sweep of 36
    scenarios is shown from its cached table (``suite.vp_sweep``: 100 s to compute, not part of the run).
    """

    name = "velocity-profile"
    nodes = ("puma_sim", "planner")   # the estimate comes from the control step (/uncertainty/estimate)
    in_process_option = "velocity_profile_in_process_trials"
    compared = ("optimised", "step_by_step", "constant")
    """the planner node's two methods, then the best constant speed (planned in the core)"""

    def node_parameters(self, options: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
        planner = _planner_file_parameters()
        sim = {**run_sim_overrides(options), "compliant": True}
        # the world the planner believes in: the table's height scatter at the sensed point
        for key in WORLD:
            if VP + key in planner:
                sim[key] = float(planner[VP + key])
        return {"puma_sim": sim, "planner": dict(SETTING)}

    @staticmethod
    def home_start(context: Context, client: Any, timeout: float = 30.0) -> Any:
        """The tool's home pose, from ground truth: the first ``/ground_truth/tool_pose`` stamped at
        or after a ``/puma_sim/reset``.  Not the measured ``tool_pose``: its noise, read at a
        wall-clock-dependent moment, made the goal (and Psi{S}) differ between runs of one seed."""
        truth = LatestMessage(context.node, PoseStamped, "/ground_truth/tool_pose", SENSOR_STREAM)
        try:
            truth.wait_matched(timeout)  # before the reset: its first pose after it is not missed
            t_reset = client.sim.reset()
            client.sim.set_paused(False)
            deadline = time.monotonic() + timeout
            seen = truth.count
            while True:
                msg = truth.wait_newer(seen, max(0.1, deadline - time.monotonic()))
                seen = truth.count
                t = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
                if t >= t_reset - 1e-9:
                    break
            client.sim.set_paused(True)   # nothing to run until the trials
        finally:
            truth.close()
        frame = msg.header.frame_id
        out = PoseStamped()
        out.header.frame_id = frame
        out.header.stamp = msg.header.stamp
        out.pose = msg.pose
        return out

    def run(self, context: Context) -> StepResult:
        planner = dict(context.node_parameters.get("planner", {}))
        sim = dict(context.node_parameters.get("puma_sim", {}))
        try:
            to_sim, to_planner = one_world(_planner_file_parameters(), planner, sim)
        except ValueError as error:
            raise SuiteError(str(error)) from None
        for name, values in (("/puma_sim", to_sim), ("/planner", to_planner)):
            if values:   # puma_sim draws the table at each trial's reset: in force from the first
                set_remote_parameters(context.node, name, values)
                context.log(f"velocity-profile: {name} follows the other side's world: {values}")
        sim.update(to_sim)
        planner = {**{row.name: row.default for row in PARAMS}, **planner, **to_planner}
        trials = int(context.options["velocity_profile_trials"])
        protocol = TrialProtocol(trials=trials, tau_max=float(planner[VP + "tau_max"]),
                                 f_max=float(planner[VP + "f_max"]), target_force=float(planner[VP + "target_force"]),
                                 seed=context.seed)
        client = VelocityProfileClient(context.node, protocol, float(sim.get("admittance", 1e-3)))
        try:
            planned, goal, contact = self._plan(context, client, planner, sim)
            spec, reason = self._in_process_spec(context, protocol, sim)
            context.progress.total(len(planned) * (trials + (spec.trials if spec is not None else 0)))
            if spec is not None:
                context.campaigns()   # started here: a Dask client is closed in the thread that opened it
            with ThreadPoolExecutor(max_workers=1) as pool:
                # the Dask workers run the plans' trials in process while puma_sim runs them through ROS,
                # before the peg-in-hole step's (which runs in the background from the start)
                running = None if spec is None else pool.submit(
                    run_plans, context, spec, [Prepared({"success": p}, {}, profile)
                                               for profile, _, p, _ in planned.values()], 1)
                series, timing = self._ros_trials(context, client, planned, trials)
                campaign = None if running is None else running.result()
        finally:
            client.close()   # the guard disarmed, the sim running again
        rows = []
        for c, (method, (records, summary)) in enumerate(series.items()):
            row = {"name": method, "transport": "ROS", "predicted": summary.predicted, "trials": summary.trials,
                   "successes": summary.successes, "measured": summary.rate, "binomial_p_value": summary.p_value,
                   "agrees_3_sigma": summary.agrees, "start_in_contact": summary.start_in_contact,
                   "predicted_start_in_contact": contact}
            if campaign is not None:
                row["same_outcome_in_process"] = matched(campaign, c, [r.success for r in records])
            rows.append(row)
        if campaign is not None:
            rows += [{**r, "transport": "in process"} for r in
                     result_rows(campaign, [f"{m}, in process" for m in planned])]
            timing["in process: trials per second"] = campaign.trials_per_second
        return self._results(context, protocol, planned, series, rows, timing, goal, sim, planner, reason)

    def _plan(self, context: Context, client: Any, planner: Mapping[str, Any], sim: Mapping[str, Any]
              ) -> tuple[dict[str, tuple[Any, Any, float, Any]], np.ndarray, float]:
        """Each compared planner's (profile, direction, predicted Psi{S}, success map or None) from
        home, the goal, and the predicted P(s_c <= 0)."""
        psi = LatestMessage(context.node, Float64, "/planner/success_probability", LATCHED)
        maps = LatestMessage(context.node, Image, "/planner/success_map", LATCHED)
        planned = {}
        try:
            # plan from home (where every trial starts after its reset), not where the last step left the arm
            start = self.home_start(context, client)
            p = start.pose.position
            # the nominal contact point: straight down onto the nominal table top
            goal = np.array([p.x, p.y, float(sim.get("table_height", p.z - TABLE_BELOW_HOME))])
            # the planner's problem in the core, for the constant-speed baseline and Psi{C0}
            problem = planning_problem(planner, float(p.z - goal[2]), *self.robot_sigmas(context, planner))
            for method in self.compared[:-1]:
                set_remote_parameters(context.node, "/planner", {VP + "method": method})
                seen_psi, seen_map = psi.count, maps.count
                profile, direction = client.plan(goal, start)
                planned[method] = (profile, direction, float(psi.wait_newer(seen_psi, 30.0).data),
                                   success_map_image(maps.wait_newer(seen_map, 30.0)))
            plan = best_constant_velocity(problem)
            planned["constant"] = (plan.profile, direction, float(plan.success), None)
        finally:
            psi.close()
            maps.close()
        return planned, goal, float(problem.contact.cdf(0.0))

    def _in_process_spec(self, context: Context, protocol: Any, sim: Mapping[str, Any]
                         ) -> tuple[Any, str | None]:
        """The campaign of the plans' in-process trials (None and why not, when there is none)."""
        settings = {"simulator": "pybullet", "sigma_m": float(sim.get("sigma_m", 0.0)),
                    "sigma_w0": float(sim.get("sigma_w0", 0.0)), "tau_max": protocol.tau_max,
                    "f_max": protocol.f_max, "target_force": protocol.target_force,
                    "contact_threshold": protocol.contact_threshold, "hold_time": protocol.hold_time}
        return in_process_spec(context, "velocity_profile_in_process_trials", "velocity_profile", settings,
                               "planner", self.compared, sim)

    def _ros_trials(self, context: Context, client: Any, planned: Mapping[str, Any], trials: int
                    ) -> tuple[dict[str, Any], dict[str, float]]:
        """Each plan's trials on puma_sim through ROS, trial i seeded ``trial_seed(seed, i)`` as the
        in-process campaign's trial i: {method: (records, summary)} and the wall time per trial."""
        series, timing = {}, {}
        for method, (profile, direction, predicted, _) in planned.items():
            records, began = [], time.monotonic()
            for i in range(trials):
                records.append(client.trial(profile, direction, trial_seed(context.seed, i)))
                context.progress.advance()
                done = sum(r.success for r in records)
                context.progress.note(planner=method, success=f"{done}/{len(records)}", predicted=predicted)
            timing[f"{method}: wall per trial through ROS [s]"] = (time.monotonic() - began) / max(trials, 1)
            series[method] = (records, summarize(records, predicted))
        return series, timing

    def _results(self, context: Context, protocol: Any, planned: Mapping[str, Any], series: Mapping[str, Any],
                 rows: list[dict[str, Any]], timing: dict[str, float], goal: np.ndarray, sim: Mapping[str, Any],
                 planner: Mapping[str, Any], no_in_process: str | None) -> StepResult:
        data = context.data_dir(self.name)
        (data / "trials.json").write_text(json.dumps({m: [{
            "contact": r.contact, "contact_time": r.contact_time, "contact_position": r.contact_position,
            "impact_velocity": r.impact_velocity, "peak_force": r.peak_force, "success": r.success,
            "start_in_contact": r.start_in_contact} for r in recs] for m, (recs, _) in series.items()},
            indent=1, default=float))
        figures = {}
        for method, (profile, _, predicted, smap) in planned.items():
            path = figure_planned_trials(context.figures_dir / f"velocity_profile_{method}.png", method, profile,
                                         series[method][0], smap, predicted, protocol.f_max, protocol.tau_max)
            figures[f"{method}: success map, profile and trials (cf. paper Figs. 6-7)"] = context.relative(path)
        results = {"planners": rows, "details": {
            "tau_max [s]": protocol.tau_max, "f_max [N]": protocol.f_max, "target_force [N]": protocol.target_force,
            "trials per planner through ROS": protocol.trials, "goal [m]": [float(x) for x in goal],
            "best constant speed [m/s]": float(np.max(planned["constant"][0].v)),
            "sigma_w0 (sim) [m]": sim.get("sigma_w0"), "sigma_w0 (planner) [m]": planner.get(VP + "sigma_w0"),
            "in-process trials": no_in_process or "pybullet on the run's Dask workers, trial i seeded as "
                                                  "trial i through ROS"},
            "timing": timing}
        sweep = load_table()
        if sweep is not None:
            results["sweep"] = [asdict(r) for r in sweep]
            path = figure_sweep(context.figures_dir / "velocity_profile_sweep.png", sweep)
            figures["the sweep of 36 scenarios: each planner's and baseline's Psi{S} (cached: "
                    "python -m puma_uncertainty.suite.vp_sweep)"] = context.relative(path)
        headline = ", ".join(f"{r['name']}: {r['successes']}/{r['trials']} (pred. {r['predicted']:.2f})"
                             for r in rows)
        return StepResult(results=results, figures=figures, headline=headline)

    @staticmethod
    def robot_sigmas(context: Context, planner: Mapping[str, Any], timeout: float = 2.0) -> tuple[float, float]:
        """(sigma_c, sigma_m) the planner plans with: the latched ``/uncertainty/estimate``'s, else
        (no estimate: the control step did not run) the planner's parameters."""
        estimate = LatestMessage(context.node, DiagnosticArray, "/uncertainty/estimate", LATCHED)
        try:
            sigmas = sigmas_from_estimate(estimate.wait_newer(0, timeout))
        except SuiteError:
            sigmas = None
        finally:
            estimate.close()
        return sigmas if sigmas is not None else (float(planner[VP + "sigma_c"]), float(planner[VP + "sigma_m"]))


def success_map_image(smap: Any) -> tuple[np.ndarray, tuple[float, float, float, float]] | None:
    """The planner's ``~/success_map`` (sensor_msgs/Image, 32FC1, its frame_id naming the axes'
    ranges, :func:`~puma_uncertainty.velocity_profile.success_map.parse_frame_id`) as (values, extent);
    None when it cannot be read."""
    try:
        values = np.frombuffer(bytes(smap.data), dtype=np.float32).reshape(smap.height, smap.width)
        (s0, s1), (v0, v1) = parse_frame_id(smap.header.frame_id)
    except ValueError:
        return None
    return values, (s0, s1, v0, v1)
