"""The velocity-profile experiment THROUGH ROS: puma_sim and planner as child processes, the
client of :mod:`puma_uncertainty.clients.velocity_profile`.

1. the impact model of config/planner.yaml (calibrated through the node, see its comment)
   predicts the peak wrist force at held-out speeds: the standardized peaks have mean 0 within
   their standard error (plus the fit's) and a chi-square scatter;
2. 30 trials of the planner's profile, each from its own seed, the table re-drawn at every ~/reset
   (sigma_w0 = 1 cm about its nominal height), agree with the planner's predicted Psi{S} (exact
   binomial test at the 3-sigma level), with the predicted Psi away from 0 and 1 so that the test
   can fail.

puma_sim runs as fast as it can (real_time_factor 0): the client queues each profile
future-stamped while the sim is paused (it stays paused between trials), and puma_sim's guarded
move, biased on the first wrenches after each reset, reacts to the contact a fixed 20 ms of sim
time after the wrench sample that shows it, so the trial is the same at any pace.
"""
from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

pytest.importorskip("rclpy")
pytest.importorskip("pybullet")
from puma_uncertainty.paths import node_params_file, read_params_file  # noqa: E402
from puma_uncertainty.ros.parameter_client import set_remote_parameters  # noqa: E402
from puma_uncertainty.protocols.simulator import trial_seed  # noqa: E402
from puma_uncertainty.protocols.velocity_profile import (STAMP_EPS, TrialProtocol, impact_profile,  # noqa: E402
                                                         measure_impacts, summarize)
from puma_uncertainty.clients.velocity_profile import TrialSeries, VelocityProfileClient  # noqa: E402
from puma_uncertainty.clients.session import ros_session  # noqa: E402
from puma_uncertainty.suite.calibrate_impact import (CALIBRATION, CALIBRATION_SPEEDS, DISTANCE,  # noqa: E402
                                                     HELD_OUT_SPEEDS as HELD_OUT)
from puma_uncertainty.velocity_profile.impact import ImpactModel  # noqa: E402

pytestmark = pytest.mark.ros  # starts ROS 2 nodes

VP = "velocity_profile."
SIGMA_W0 = 0.01          # [m] the table height's scatter about its nominal value (sim and planner)
TRIALS = 30
TRIAL_SEED = 11          # the trials' seeds: protocols.simulator.trial_seed(TRIAL_SEED, i)
PROTOCOL = TrialProtocol(trials=TRIALS, tau_max=0.9, f_max=40.0, target_force=5.0, contact_threshold=2.0,
                         hold_time=0.1)
HELD_OUT_REPS = 5
CALIBRATION_IMPACTS = 280            # how many impacts the coefficients of config/planner.yaml come from
ADMITTANCE = 1e-3                    # puma_sim's default [m/(N s)]


def yaml_model() -> ImpactModel:
    params = read_params_file(node_params_file("planner"), "planner")
    return ImpactModel(params[VP + "impact_gain"], params[VP + "impact_offset"], params[VP + "impact_noise"],
                       params.get(VP + "impact_noise_slope", 0.0))


@pytest.fixture(scope="module")
def session():
    sim = {"compliant": True, "real_time_factor": 0.0, "sigma_w0": SIGMA_W0, "sigma_m": 0.0, "seed": 11}
    planner = {VP + "tau_max": PROTOCOL.tau_max, VP + "f_max": PROTOCOL.f_max,
               VP + "target_force": PROTOCOL.target_force, VP + "sigma_w0": SIGMA_W0, VP + "sigma_w": 0.0,
               VP + "sigma_c": 2e-4, VP + "sigma_m": 0.0, VP + "map_columns": 20, VP + "map_rows": 10}
    with ros_session(sim, planner) as s:
        yield s


def test_calibrated_impact_model_predicts_held_out_speeds(session):
    model = yaml_model()
    assert min(CALIBRATION_SPEEDS) < min(HELD_OUT) and max(HELD_OUT) < max(CALIBRATION_SPEEDS)
    # a 1 mm table scatter: the contact at every phase of the control and publishing loops
    set_remote_parameters(session.node, "/puma_sim", {"sigma_w0": 0.001})
    client = VelocityProfileClient(session.node, CALIBRATION, ADMITTANCE)
    try:
        data = measure_impacts(client.trial, HELD_OUT, HELD_OUT_REPS, DISTANCE, seed=TRIAL_SEED)  # seeded: any pace
    finally:
        client.close()
    assert len(data) == len(HELD_OUT) * HELD_OUT_REPS
    v, peak = data[:, 0], data[:, 1]
    z = (peak - model.peak_force(v)) / model.scatter(v)
    n = z.size
    for speed in HELD_OUT:
        at = peak[v == speed]
        print(f"held out v = {speed} m/s: measured {at.mean():.2f} +- {at.std(ddof=1):.2f} N, "
              f"model {float(model.peak_force(speed)):.2f} +- {float(model.scatter(speed)):.2f} N")
    # mean: within 3 standard errors of the held-out mean plus 3 of the fit's own mean error
    assert abs(z.mean()) < 3.0 / np.sqrt(n) + 3.0 / np.sqrt(CALIBRATION_IMPACTS), z
    lo, hi = stats.chi2.ppf([0.00135, 0.99865], n)
    assert lo < float(np.sum(z**2)) < hi, z


def test_trials_through_ros_agree_with_predicted_success(session):
    set_remote_parameters(session.node, "/puma_sim", {"sigma_w0": SIGMA_W0})
    client = VelocityProfileClient(session.node, PROTOCOL, ADMITTANCE)
    try:
        start = client.home_pose()
        p = start.pose.position
        goal = np.array([p.x, p.y, p.z - DISTANCE])     # straight down onto the nominal table top
        # each trial from a seed of its own (what the campaigns do): its outcome is the same
        # whatever puma_sim ran before and however fast (unseeded, the streams go on from where
        # the last trial's pause left them, which depends on the machine's load)
        profile, direction = client.plan(goal, start)
        records = [client.trial(profile, direction, seed=trial_seed(TRIAL_SEED, i)) for i in range(TRIALS)]
        example = next((i for i, r in enumerate(records) if r.contact), 0)
        series = TrialSeries(profile, direction, float(client.predicted), records,
                             summarize(records, float(client.predicted)), example)
    finally:
        client.close()
    s = series.summary
    hits = [r for r in series.records if r.contact]
    print(f"through ROS: predicted Psi{{S}} {series.predicted:.3f}, measured {s.rate:.3f} "
          f"({s.successes}/{s.trials}), p = {s.p_value:.3g}; contacts {len(hits)}, "
          f"peaks {np.round(sorted(r.peak_force for r in hits), 1).tolist()}")
    assert 0.15 < series.predicted < 0.9                   # the test can fail both ways
    assert s.trials == TRIALS and s.agrees, s
    for r in series.records:
        if r.contact:
            # the trial's rule: contacts fall on the reading grid, tau_max often on it too
            assert r.success == (r.contact_time <= PROTOCOL.tau_max + STAMP_EPS and r.peak_force <= PROTOCOL.f_max)
            assert 0.0 < r.impact_velocity <= 0.25 + 1e-9
    ex = series.example_record
    assert ex.contact and ex.trace_force.size > 10 and ex.trace_position.size > 10
    # the measured approach of the example: the tool travelled about the contact position
    assert abs(np.interp(ex.contact_time, ex.trace_position_time, ex.trace_position) - ex.contact_position) < 0.01


def test_a_table_above_the_start_is_a_start_in_contact_through_ros(session):
    """The table 2 mm into the tool: puma_sim builds it, the client (the tool's weight from puma_sim's
    robot) records a start in contact, not an impact; the table back, a normal impact."""
    nominal = float(read_params_file(node_params_file("puma_sim"), "puma_sim")["table_height"])
    client = VelocityProfileClient(session.node, CALIBRATION, ADMITTANCE)
    profile = impact_profile(0.05, DISTANCE, 1.0, fast=0.25, slow_from=DISTANCE - 0.01)
    down = np.array([0.0, 0.0, -1.0])
    try:
        set_remote_parameters(session.node, "/puma_sim", {"sigma_w0": 0.0, "table_height": nominal + 0.102})
        pressed = client.trial(profile, down, seed=5)
        set_remote_parameters(session.node, "/puma_sim", {"table_height": nominal, "sigma_w0": SIGMA_W0})
        free = client.trial(profile, down, seed=5)
    finally:
        set_remote_parameters(session.node, "/puma_sim", {"table_height": nominal, "sigma_w0": SIGMA_W0})
        client.close()
    assert pressed.start_in_contact and not pressed.success and np.isnan(pressed.impact_velocity)
    assert pressed.peak_force > 10 * CALIBRATION.contact_threshold
    assert free.contact and not free.start_in_contact and free.impact_velocity > 0.0
