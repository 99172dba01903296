"""Impact model against puma_sim (ROS-free PumaSimulation): calibration, held-out speeds, and
predicted Psi{S} against pybullet trials with the table re-drawn every trial.

The peak force grows faster than linearly with the speed (with the hemispherical tip: about 3 N at
0.02 m/s, 9 N at 0.04, 25 N at 0.08, 62 N at 0.15), so the linear impact model is a local one: a fit
over 0.02 .. 0.15 m/s overstates the peak and its scatter near f_max (10.1 +- 3.0 N modelled against
8.5 +- 2 N measured at 0.042 m/s), and the planner's Psi{S} came out too pessimistic (0.75 against
38/40).  So the calibration is taken about the speed v_f where the current simulation's mean peak
reaches f_max (found by a coarse sweep): that is where the planner's impacts and its failures by
force lie."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

pytest.importorskip("pybullet")
from puma_uncertainty.protocols.velocity_profile import (TrialProtocol, measure_impact, measure_impacts,  # noqa: E402
                                                         run_sim_trial, summarize)
from puma_uncertainty.sim.simulation import PumaSimulation, SimConfig  # noqa: E402
from puma_uncertainty.suite.calibrate_impact import (CALIBRATION_SIM, CALIBRATION_SPEEDS, HELD_OUT_SPEEDS,  # noqa: E402
                                                     impact_trials)
from puma_uncertainty.paths import node_params_file, read_params_file  # noqa: E402
from puma_uncertainty.velocity_profile.impact import ImpactModel, calibrate, scatter_ratio  # noqa: E402
from puma_uncertainty.velocity_profile.model import ApproachModel  # noqa: E402
from puma_uncertainty.velocity_profile.optimiser import plan_optimised  # noqa: E402
from puma_uncertainty.velocity_profile.planner import PlanningProblem  # noqa: E402

# The tool starts 0.10 m above the nominal table top (config/puma_sim.yaml defaults).
DISTANCE = 0.100
PROTOCOL = TrialProtocol(trials=40, tau_max=1.2, f_max=14.0, target_force=3.0, contact_threshold=1.0,
                         hold_time=0.2)
COARSE_SPEEDS = [0.02, 0.04, 0.06, 0.08, 0.10, 0.12, 0.15]   # [m/s] the sweep that finds v_f
CAL_FRACTIONS = np.linspace(0.5, 1.2, 7)                      # calibration speeds / v_f
HELD_OUT_FRACTIONS = (CAL_FRACTIONS[:-1:2] + CAL_FRACTIONS[1::2]) / 2.0   # between them


@pytest.fixture(scope="module")
def calibration():
    # A small table-height scatter puts the contact at every phase of the control loop.
    sim = PumaSimulation(SimConfig(compliant=True, sigma_m=0.0, sigma_w0=0.002, seed=3))
    try:
        def peaks(speeds, reps):
            out = []
            for v in speeds:
                for _ in range(reps):
                    sim.reset(seed=None)
                    rec = measure_impact(sim, v, 1.0, DISTANCE, PROTOCOL, sim.config.admittance)
                    assert rec.contact
                    out.append((v, rec.peak_force))
            return np.array(out)
        coarse = peaks(COARSE_SPEEDS, 3)
        means = np.maximum.accumulate([coarse[coarse[:, 0] == v, 1].mean() for v in COARSE_SPEEDS])
        assert means[0] < PROTOCOL.f_max < means[-1], means     # v_f inside the sweep
        v_f = float(np.interp(PROTOCOL.f_max, means, COARSE_SPEEDS))
        train = peaks(v_f * CAL_FRACTIONS, 6)
        test = peaks(v_f * HELD_OUT_FRACTIONS, 8)
    finally:
        sim.close()
    print(f"coarse sweep: mean peaks {np.round(means, 2).tolist()} N at {COARSE_SPEEDS} m/s; "
          f"v_f = {v_f:.4f} m/s (mean peak = f_max = {PROTOCOL.f_max} N)")
    return calibrate(train[:, 0], train[:, 1], heteroscedastic=True), train, test


def test_calibrated_model_predicts_held_out_speeds(calibration):
    model, train, test = calibration
    print(f"calibrated: {model}")
    assert model.gain > 0
    z = (test[:, 1] - model.peak_force(test[:, 0])) / model.scatter(test[:, 0])
    # the standardized held-out peaks: mean 0 and variance 1 within their sampling bands
    n = z.size
    assert abs(z.mean()) < 3.0 / np.sqrt(n) + 0.25       # + the fit's own uncertainty of the mean
    lo, hi = stats.chi2.ppf([0.0015, 0.9985], n)
    assert lo / n < np.mean(z**2) < 1.5 * hi / n


def test_pybullet_trials_agree_with_predicted_success(calibration):
    model, _, _ = calibration
    approach = ApproachModel(DISTANCE, sigma_w0=0.01, sigma_m=1e-3)
    problem = PlanningProblem(approach, model, tau_max=PROTOCOL.tau_max, f_max=PROTOCOL.f_max, v_max=0.25,
                              a_max=1.0, resolution=1e-3)
    plan = plan_optimised(problem)
    assert 0.1 < plan.success < 0.95
    sim = PumaSimulation(SimConfig(compliant=True, sigma_m=1e-3, sigma_w0=0.01, seed=11))
    try:
        records = []
        for _ in range(PROTOCOL.trials):
            sim.reset(seed=None)           # the table is re-drawn from its uncertainty
            records.append(run_sim_trial(sim, plan.profile, np.array([0.0, 0.0, -1.0]), PROTOCOL,
                                         sim.config.admittance))
    finally:
        sim.close()
    summary = summarize(records, plan.success)
    print(f"pybullet trials: predicted {plan.success:.3f}, measured {summary.rate:.3f} "
          f"({summary.successes}/{summary.trials}), p = {summary.p_value:.3g}")
    assert summary.agrees, summary


def test_configured_impact_model_holds_on_held_out_speeds_in_process():
    """config/planner.yaml's impact model (calibrated in process) against fresh impacts
    (other seeds) at the held-out speeds between the calibration's: the standardized peaks have mean 0
    and rms 1 within their sampling bands (the scatter ratio, 3-sigma chi-square band)."""
    vp = read_params_file(node_params_file("planner"), "planner")
    model = ImpactModel(*(vp["velocity_profile." + k] for k in ("impact_gain", "impact_offset", "impact_noise",
                                                                 "impact_noise_slope")))
    assert min(CALIBRATION_SPEEDS) < min(HELD_OUT_SPEEDS) and max(HELD_OUT_SPEEDS) < max(CALIBRATION_SPEEDS)
    with impact_trials(CALIBRATION_SIM) as trial:
        data = measure_impacts(trial, HELD_OUT_SPEEDS, 20, DISTANCE, seed=13)
    assert len(data) == 20 * len(HELD_OUT_SPEEDS)
    v, peak = data[:, 0], data[:, 1]
    z = (peak - model.peak_force(v)) / model.scatter(v)
    n = z.size
    ratio = scatter_ratio(model, v, peak)
    print(f"held out in process: scatter ratio {ratio:.3f} on {n} impacts, mean z {z.mean():.3f}")
    assert abs(z.mean()) < 3.0 / np.sqrt(n) + 3.0 / np.sqrt(280), z   # + the fit's own error of the mean
    lo, hi = stats.chi2.ppf([0.00135, 0.99865], n)
    assert np.sqrt(lo / n) < ratio < np.sqrt(hi / n), ratio
