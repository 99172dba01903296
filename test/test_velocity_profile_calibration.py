"""The impact model of config/planner.yaml against puma_sim in process (the trial the ROS path runs,
``protocols.velocity_profile.run_trial`` on ``transport.in_process.InProcessSim``, through
``suite.calibrate_impact``): fresh impacts at held-out speeds between the calibration's.

The peak force grows faster than linearly with the speed, so the linear impact model is a local
one, fitted over the speeds where the planner's impacts and its failures by force lie
(``suite.calibrate_impact.CALIBRATION_SPEEDS``).  That its predicted Psi{S} holds in the world is
shown by the trials through ROS (``test_experiments_velocity_profile_ros.py``) and the validation
sweep (``config/campaigns/velocity_profile_pybullet.yaml``, docs/VALIDATION.md)."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

pytest.importorskip("pybullet")
from puma_uncertainty.paths import node_params_file, read_params_file  # noqa: E402
from puma_uncertainty.protocols.velocity_profile import measure_impacts  # noqa: E402
from puma_uncertainty.suite.calibrate_impact import (CALIBRATION_SIM, CALIBRATION_SPEEDS, DISTANCE,  # noqa: E402
                                                     HELD_OUT_SPEEDS, impact_trials)
from puma_uncertainty.velocity_profile.impact import ImpactModel, scatter_ratio  # noqa: E402


def test_configured_impact_model_holds_on_held_out_speeds_in_process():
    """Fresh impacts (other seeds than the calibration's) at the held-out speeds: the standardized
    peaks have mean 0 and rms 1 within their sampling bands (the scatter ratio, 3-sigma chi-square band)."""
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
