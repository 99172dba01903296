"""One protocol, two transports: the same protocol, seed and world draw give the same trial outcome
through puma_sim over ROS (transport.ros) and in process (transport.in_process), trial by trial:
the velocity-profile trial, the peg-in-hole trial and a star of control lines.

The world is drawn at each reset (the table's height from sigma_w0), the control noise (sigma_m)
and the sensor noise act, and every trial restarts the simulator's streams from its own seed
(protocols.simulator.trial_seed): what the ROS node ran before (as fast as it could) does not
matter.  Stamps are relative to each trial's reset (the two clocks differ), so times agree to
rounding (1e-9 s); forces and positions are the same floating-point numbers.  One simulator of
each kind for the module: the tests set the same parameters on both, in order.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("rclpy")
pytest.importorskip("pybullet")
from puma_uncertainty.transport.ros import PumaSimClient  # noqa: E402
from puma_uncertainty.peg_in_hole import optimiser as op  # noqa: E402
from puma_uncertainty.peg_in_hole import paper_setting as ps  # noqa: E402
from puma_uncertainty.protocols.control import DEFAULT_PLACES, ControlUncertaintyProtocol  # noqa: E402
from puma_uncertainty.protocols.control_lines import LineRunner  # noqa: E402
from puma_uncertainty.protocols.peg_in_hole import PegTrial  # noqa: E402
from puma_uncertainty.protocols.simulator import STREAMS, trial_seed  # noqa: E402
from puma_uncertainty.protocols.velocity_profile import (GuardedApproach, TrialProtocol, impact_profile,  # noqa: E402
                                                         run_trial)
from puma_uncertainty.clients.session import ros_session  # noqa: E402
from puma_uncertainty.suite.calibrate_impact import DISTANCE  # noqa: E402
from puma_uncertainty.paths import node_params_file, read_params_file  # noqa: E402
from puma_uncertainty.transport.in_process import InProcessSim  # noqa: E402

SIM = {"compliant": True, "real_time_factor": 0.0, "sigma_w0": 0.002, "sigma_m": 0.002, "seed": 3}
PROTOCOL = TrialProtocol(trials=3, tau_max=10.0, f_max=1e3, target_force=5.0, contact_threshold=2.0, hold_time=0.1)
APPROACH = GuardedApproach(admittance=1e-3)
DOWN = np.array([0.0, 0.0, -1.0])
CAMPAIGN_SEEDS = {"velocity_profile": 41, "control": 42, "peg_in_hole": 43}
"""one per test: a reset restarts the streams only when the seed changed"""
TIME_TOL = 1e-9  # [s]


@pytest.fixture(scope="module")
def session():
    with ros_session(SIM, planner=None) as s:
        yield s


@pytest.fixture(scope="module")
def both(session):
    """(the ROS transport, the in-process one), puma_sim's parameter file and SIM on both."""
    ros = PumaSimClient(session.node, "/puma_sim", streams=STREAMS)
    local = InProcessSim({**read_params_file(node_params_file("puma_sim"), "puma_sim"), **SIM})
    try:
        yield ros, local
    finally:
        ros.set_paused(False)
        ros.close()
        local.close()


def _configure(sims, values):
    for sim in sims:
        sim.set_parameters(values)


def test_velocity_profile_trials_agree(both):
    _configure(both, APPROACH.guard_parameters(PROTOCOL, DOWN))
    profile = impact_profile(0.05, DISTANCE, 1.0, fast=0.25, slow_from=DISTANCE - 0.01)
    period = 1.0 / float(both[1].get_parameters(["publish_rate"])["publish_rate"])
    contacts = 0
    for i in range(PROTOCOL.trials):
        ros, local = (run_trial(sim, profile, DOWN, PROTOCOL, APPROACH, period,
                                   seed=trial_seed(CAMPAIGN_SEEDS["velocity_profile"], i))
                      for sim in both)
        assert (ros.contact, ros.success) == (local.contact, local.success), i
        assert ros.peak_force == local.peak_force, i
        assert math.isclose(ros.contact_time, local.contact_time, abs_tol=TIME_TOL) or (
            math.isnan(ros.contact_time) and math.isnan(local.contact_time)), i
        np.testing.assert_array_equal(ros.trace_force, local.trace_force)
        np.testing.assert_allclose(ros.trace_time, local.trace_time, rtol=0, atol=TIME_TOL)
        contacts += ros.contact
    assert contacts == PROTOCOL.trials   # the table is within reach: every trial touches it
    _configure(both, {"guard_enabled": False})


def test_control_lines_agree(both):
    middle = tuple(p for p in DEFAULT_PLACES if p[0] == "middle")
    protocol = ControlUncertaintyProtocol(n_directions=4, n_runs=1, places=middle)
    lines = protocol.lines()
    poses = []
    for sim in both:
        runner = LineRunner(sim)
        done = runner.run_segment(lines, protocol, reset=True, seed=trial_seed(CAMPAIGN_SEEDS["control"], 0))
        sim.set_paused(True)
        base, end = runner.last_segment_base, done[-1].t_end
        poses.append([(s.stamp - base, s.values) for s in sim.collected("tool_pose") if s.stamp <= end])
    ros, local = poses
    assert len(local) > 100
    # the sensor stream through ROS is best effort: a reading may be lost, or the last one still in
    # flight when the sim pauses (809 of 810 once in CI), so the poses are matched by their stamps
    assert 0 <= len(local) - len(ros) <= 2, (len(ros), len(local))
    stamps = np.array([t for t, _ in local])
    for t, values in ros:
        i = int(np.argmin(np.abs(stamps - t)))
        assert abs(stamps[i] - t) <= TIME_TOL, t
        assert values == local[i][1], t


def test_peg_in_hole_trials_agree(both):
    scene, model = ps.scene("notch"), ps.PAPER_MODEL
    trial = PegTrial()
    _configure(both, trial.plane.sim_parameters(scene, model))
    directions = np.asarray(op.straight_directions(scene, scene.start))
    rng = np.random.default_rng(5)
    for i in range(2):
        q0 = scene.start + model.sigma_0 * rng.standard_normal(2)
        seed = trial_seed(CAMPAIGN_SEEDS["peg_in_hole"], i)
        ros, local = (trial.run(sim, i, scene, model, q0, directions, seed=seed) for sim in both)
        assert (ros.stuck, ros.success, ros.moves) == (local.stuck, local.success, local.moves), i
        assert ros.final_sim == local.final_sim and ros.start_sim == local.start_sim, i
        assert math.isclose(ros.end_time, local.end_time, abs_tol=TIME_TOL), i
