"""Peg-in-hole trials in ``puma_sim`` through ROS: the thin client of :mod:`puma_uncertainty.protocols.peg_in_hole`.

The client sets puma_sim's parameters (compliant, the plan's mu, sigma_m, the fixture, no
environment noise: :meth:`~puma_uncertainty.protocols.peg_in_hole.PlaneMap.sim_parameters`) and
the planner's (geometry, mu, v, dt, sigma_c = sigma_0, sigma_m), asks the planner for its plan
(``~/plan_peg_in_hole``, nav_msgs/GetPlan), predicts its success, runs the trials
(:class:`~puma_uncertainty.protocols.peg_in_hole.PegTrial` on
:class:`~puma_uncertainty.transport.ros.PumaSimClient`, puma_sim's ``seed`` set per trial from
the client's seed and the trial's index) and restores puma_sim's parameters at the end.
"""
from __future__ import annotations

import json
import math
import time
from typing import Any

import numpy as np
import rclpy
from nav_msgs.srv import GetPlan
from rcl_interfaces.srv import SetParameters
from rclpy.executors import SingleThreadedExecutor

from puma_uncertainty.transport.factory import open_simulator
from puma_uncertainty.peg_in_hole.geometry import Scene
from puma_uncertainty.peg_in_hole.trials import PegModel
from puma_uncertainty.protocols.peg_in_hole import PegTrial, PegTrialResults, PlaneMap, sim_trials
from puma_uncertainty.ros.dds import apply_dds_profile
from puma_uncertainty.ros.parameter_client import refusals, set_parameters_request
from puma_uncertainty.ros.service_call import call_service
from puma_uncertainty.ros.spinning import spin_in_thread

__all__ = ["PegInHoleSimClient", "run_sim_trials", "run_trials"]


class PegInHoleSimClient:
    """Drives the trials through ROS on ``node`` (spun by the caller's executor in another thread);
    ``trial_options``: the :class:`~puma_uncertainty.protocols.peg_in_hole.PegTrial` settings."""

    def __init__(self, node: Any, plane: PlaneMap | None = None, sim: str = "/puma_sim", planner: str = "/planner",
                 timeout: float = 60.0, **trial_options: Any) -> None:
        self.node, self.timeout = node, float(timeout)
        self.protocol = PegTrial(plane or PlaneMap(), **trial_options)
        self.plane = self.protocol.plane
        self.sim = open_simulator(node=node, name=sim, streams=("ground_truth/tool_pose",), timeout=timeout)
        self._planner_set = node.create_client(SetParameters, f"{planner}/set_parameters")
        self._plan_cli = node.create_client(GetPlan, f"{planner}/plan_peg_in_hole")

    def configure(self, scene: Scene, model: PegModel) -> dict[str, Any]:
        """Set puma_sim's and the planner's parameters for the task; returns puma_sim's old values."""
        sim_values = self.plane.sim_parameters(scene, model)
        old = self.sim.get_parameters(list(sim_values) + ["seed", "home"])   # each trial resets at its start
        self.sim.set_parameters(sim_values)
        planner = {"peg_in_hole.geometry": json.dumps(scene.to_config()), "peg_in_hole.mu": float(model.mu),
                   "peg_in_hole.v": float(model.v), "peg_in_hole.dt": float(model.dt),
                   "peg_in_hole.sigma_c": float(max(model.sigma_0, 1e-9)), "peg_in_hole.sigma_m": float(model.sigma_m)}
        refused = refusals(planner, call_service(self._planner_set, set_parameters_request(planner), self.timeout))
        if refused:
            raise RuntimeError(f"{self._planner_set.srv_name} refused {refused}")
        return old

    def plan(self, scene: Scene) -> tuple[np.ndarray, np.ndarray]:
        """(waypoints (k+1, 2), directions (k,)) of the planner's plan from ``scene.start``."""
        req = GetPlan.Request()
        req.start.pose.position.x, req.start.pose.position.y = (float(c) for c in scene.start)
        req.goal.pose.position.x, req.goal.pose.position.y = (float(c) for c in scene.goal_midpoint)
        poses = call_service(self._plan_cli, req, self.timeout).plan.poses
        if len(poses) < 2:
            raise RuntimeError("the planner returned an empty plan (see its log)")
        waypoints = np.array([[p.pose.position.x, p.pose.position.y] for p in poses])
        directions = np.array([2 * math.atan2(p.pose.orientation.z, p.pose.orientation.w) for p in poses[:-1]])
        return waypoints, directions

    def run(self, scene: Scene, model: PegModel, n_trials: int = 30, seed: int = 0, n_predict: int = 20_000,
            progress: Any = None) -> PegTrialResults:
        """Plan, predict and run ``n_trials`` trials (:func:`~puma_uncertainty.protocols.peg_in_hole.sim_trials`);
        ``progress(record)`` after each."""
        if scene.start is None:
            raise ValueError(f"geometry {scene.name!r}: needs a start")
        if n_trials < 1:
            raise ValueError(f"n_trials={n_trials!r}: must be >= 1")
        paused = self.sim.status().paused
        old = self.configure(scene, model)
        try:
            waypoints, directions = self.plan(scene)
            return sim_trials(self.sim, scene, model, directions, n_trials, seed, self.protocol, n_predict, waypoints,
                              progress)
        finally:
            try:
                self.sim.set_paused(paused)   # as it was found (the trials leave it running)
            finally:
                if old:
                    self.sim.set_parameters(old)

    def close(self) -> None:
        self.sim.close()
        for cli in (self._planner_set, self._plan_cli):
            self.node.destroy_client(cli)


def run_sim_trials(node: Any, scene: Scene, model: PegModel, n_trials: int = 30, seed: int = 0,
                   plane: PlaneMap | None = None, n_predict: int = 20_000, progress: Any = None,
                   **client_options: Any) -> PegTrialResults:
    """The suite's entry: ``n_trials`` pybullet trials through ROS on ``node`` (spun by the caller
    in another thread; puma_sim and planner running), with the plan's predicted success.

    Returns :class:`PegTrialResults`: ``records`` (one :class:`PegTrialRecord` per trial), ``successes``,
    ``trials``, ``rate``, ``predicted`` (+ ``predicted_se``), ``p_value`` / ``agrees`` (exact
    binomial test at 3 standard errors), ``directions``, ``waypoints``; ``as_dict()`` for JSON.
    """
    client = PegInHoleSimClient(node, plane, **client_options)
    try:
        return client.run(scene, model, n_trials, seed, n_predict, progress)
    finally:
        client.close()


def run_trials(scene: Scene, model: PegModel, n_trials: int = 30, plane: PlaneMap | None = None, seed: int = 0,
               **options: Any) -> PegTrialResults:
    """:func:`run_sim_trials` on a node of its own (rclpy's default context, initialised if needed)."""
    owns = not rclpy.ok()
    if owns:
        apply_dds_profile()
        rclpy.init()
    node = rclpy.create_node(f"peg_in_hole_client_{int(time.time() * 1e3) % 100000}")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    thread = spin_in_thread(executor)
    try:
        return run_sim_trials(node, scene, model, n_trials, seed, plane, **options)
    finally:
        executor.shutdown(timeout_sec=5.0)
        thread.join(timeout=10.0)
        node.destroy_node()
        if owns:
            rclpy.try_shutdown()
