"""Issue 15's acceptance in pybullet: 300 trials of the executed-optimal plan on the paper's notch
(the planner node's default plan, planned with its default settings) agree with its prediction.

The trials run through :class:`~puma_uncertainty.transport.in_process.InProcessSim` with the
peg-in-hole protocol (:func:`~puma_uncertainty.protocols.peg_in_hole.sim_trials`): the same
pybullet simulation and protocol as through ROS (identical outcomes trial by trial,
test_experiments_transports.py), without the ROS latency.  Agreement: the exact binomial test of
the successes against the predicted Psi at the 3-standard-error level (two-sided p > 0.0027).
About 0.7 s of wall time per trial on one free core.
"""
from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pybullet")
from puma_uncertainty.peg_in_hole import optimiser as op  # noqa: E402
from puma_uncertainty.peg_in_hole import paper_setting as ps  # noqa: E402
from puma_uncertainty.protocols.agreement import agrees, binomial_p_value  # noqa: E402
from puma_uncertainty.protocols import peg_in_hole as protocol  # noqa: E402
from puma_uncertainty.paths import node_params_file, read_params_file  # noqa: E402
from puma_uncertainty.suite.steps.peg_in_hole import peg_planning_settings  # noqa: E402
from puma_uncertainty.transport.in_process import InProcessSim  # noqa: E402

N_TRIALS = 300
SEED = 11


def _sim_trials(scene, model, directions, n_trials, trial, **options):
    """``protocol.sim_trials`` on a fresh in-process puma_sim set up for ``trial``."""
    sim = InProcessSim({**read_params_file(node_params_file("puma_sim"), "puma_sim"), "real_time_factor": 0.0},
                       streams=("ground_truth/tool_pose",))
    try:
        sim.set_parameters(trial.plane.sim_parameters(scene, model))
        return protocol.sim_trials(sim, scene, model, directions, n_trials, seed=SEED, trial=trial,
                                   n_predict=100_000, **options)
    finally:
        sim.close()


@pytest.mark.slow
@pytest.mark.timeout(1800)  # about 4 min on a free core; a loaded machine takes longer
def test_300_pybullet_trials_of_the_executed_optimal_plan_agree_with_its_prediction():
    scene, model = ps.scene("notch"), ps.PAPER_MODEL
    settings = peg_planning_settings({})
    assert settings.pop("planner") == "executed"  # what the node serves
    _, plan = protocol.plans(scene, model, scene.start, **settings)
    trial = protocol.PegTrial()
    result = _sim_trials(scene, model, plan.directions, N_TRIALS, trial, waypoints=plan.waypoints)
    print(f"\npuma_sim in process: {result.successes}/{result.trials} = {result.rate:.4f} +- {result.se:.4f}, "
          f"predicted {result.predicted:.4f} +- {result.predicted_se:.4f}, binomial p = {result.p_value:.3g}; "
          f"{sum(r.stuck for r in result.records)} ended stuck; directions {np.round(plan.directions, 4).tolist()}")
    assert result.trials == N_TRIALS
    for r in result.records:  # a success ended stuck on the mapped goal edge, judged from the ground truth
        assert not r.success or (r.stuck and scene.on_goal(np.array([r.final]), trial.goal_tol)[0])
    assert result.agrees, {k: v for k, v in result.as_dict().items() if k not in ("records", "finals")}


@pytest.mark.slow
@pytest.mark.timeout(1200)  # about 1 min on a free core
def test_the_straight_plan_meets_the_round_tools_rim_not_the_sharp_notch():
    """The straight baseline on the notch (26 deg off the top face's normal, inside the friction
    cone): the 2-D model on the planned (sharp) notch sticks it on the top face next to the hole
    far more often than pybullet does, where the tool's axis meets the fixture's C-space, the rim
    rounded by the tool radius (0.2 plan units), and slides in.  150 trials agree with the
    prediction on that C-space (what sim_trials predicts on) within 3 standard errors, and lie
    more than 3 away from the sharp notch's."""
    scene, model = ps.scene("notch"), ps.PAPER_MODEL
    trial = protocol.PegTrial()
    straight = op.straight_directions(scene, scene.start)
    result = _sim_trials(scene, model, straight, 150, trial)
    sharp = op.predict_plan_success(scene, model, straight, n=100_000, seed=SEED + 1, start=scene.start)
    print(f"\nstraight on pybullet: {result.successes}/{result.trials}, predicted on the tool's C-space "
          f"{result.predicted:.4f}, on the sharp notch {sharp.rate:.4f}")
    assert result.agrees, result.as_dict()["p_value"]
    assert not agrees(binomial_p_value(result.successes, result.trials, sharp.rate))
