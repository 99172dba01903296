"""The control-uncertainty protocol and its core-level runs (no ROS): recovery, coverage, chi-square.

The core-level simulation draws the protocol's measured paths with the project's own uncertainty
models (ControlModel / UniformConeModel, SensorModel), as puma_sim does, and the estimator sees the
same streams the node would.
"""
import math

import numpy as np
import pytest
from scipy import stats

from puma_uncertainty.estimation.estimator import EstimatorConfig, UncertaintyEstimator
from puma_uncertainty.estimation.fit import least_squares, maximum_likelihood
from puma_uncertainty.protocols.control import (
    TOOL_DOWN, ControlUncertaintyProtocol, check_reachable, effective_sigma_c, simulate)

QUANTIZATION = 1.778e-4  # the paper's mouse pad: 0.007 in
SETTINGS = {  # name: (sigma_c [m], sigma_m [m^0.5], quantization [m])
    "sde": (2.54e-4, 1.4e-3, 0.0),
    "sde_quantized": (1.5e-4, 1.4e-3, QUANTIZATION),
}


@pytest.fixture(scope="module")
def protocol():
    # the paper's sizes at 0.05 m/s with a 0.6 s hold (the draws these seeded checks were written
    # against); the default's faster line is checked for bias over many seeds below
    return ControlUncertaintyProtocol(speed=0.05, hold=0.6)


def test_the_default_speed_gives_unbiased_estimates_over_seeds():
    """At the default 0.2 m/s (4 mm between 50 Hz samples) the mean estimates over 12 seeds are
    within 3 standard errors of the truth (no sampling or crossing bias from the faster line)."""
    p = ControlUncertaintyProtocol()
    assert p.speed == 0.2
    lines = p.lines(with_ik=False)
    sigma_c, sigma_m = 2.54e-4, 1.4e-3
    c, m = [], []
    for seed in range(12):
        ex = simulate(p, sigma_c, sigma_m, np.random.default_rng(300 + seed), rate=50.0, lines=lines)
        est = UncertaintyEstimator()
        est.add_commands(ex.command_times, ex.command_velocities)
        est.add_poses(ex.pose_times, ex.pose_positions)
        e = est.fit()
        c.append(e.sigma_c / sigma_c)
        m.append(e.sigma_m / sigma_m)
    for ratios in (c, m):
        se = np.std(ratios, ddof=1) / math.sqrt(len(ratios))
        assert abs(np.mean(ratios) - 1.0) < 3.0 * se + 1e-3, (np.mean(ratios), se)


@pytest.fixture(scope="module")
def lines(protocol):
    return protocol.lines(with_ik=False)


def test_default_protocol_is_the_papers(protocol):
    assert protocol.n_lines == 720
    lines = protocol.lines()
    assert len(lines) == 720
    angles = sorted({round(ln.angle, 12) for ln in lines})
    np.testing.assert_allclose(np.diff(angles), math.pi / 8)
    assert {ln.place for ln in lines} == {"inner", "middle", "outer"}
    assert protocol.length > 5 * 0.0254
    # every line of a place starts at its start pose, reached with the tool pointing down
    from puma_uncertainty.robot.kinematics import tool_pose

    for ln in lines[::16 * 15]:
        pose = tool_pose(ln.q_start)
        np.testing.assert_allclose(pose[:3, 3], ln.start, atol=1e-6)
        np.testing.assert_allclose(pose[:3, :3], TOOL_DOWN, atol=1e-6)


def test_whole_star_is_reachable_away_from_singularities(protocol):
    assert check_reachable(protocol) == []


def test_counts_and_speed_are_parameters():
    p = ControlUncertaintyProtocol(n_directions=8, n_runs=2, places=(("only", (0.6, -0.15005, 0.5)),), speed=0.1)
    lines = p.lines(with_ik=False)
    assert len(lines) == 16 and lines[0].duration == pytest.approx(p.length / 0.1)
    with pytest.raises(ValueError, match="speed"):
        ControlUncertaintyProtocol(speed=0.0)
    with pytest.raises(ValueError, match="not reachable"):
        ControlUncertaintyProtocol(places=(("far", (2.0, 0.0, 0.5)),)).lines()


@pytest.mark.parametrize("setting", sorted(SETTINGS))
def test_720_lines_recover_both_sigmas_within_their_95_intervals(protocol, lines, setting):
    sigma_c, sigma_m, q = SETTINGS[setting]
    ex = simulate(protocol, sigma_c, sigma_m, np.random.default_rng(20 + len(setting)), quantization=q, lines=lines)
    est = UncertaintyEstimator()
    est.add_commands(ex.command_times, ex.command_velocities)
    est.add_poses(ex.pose_times, ex.pose_positions)
    e = est.fit()
    assert e.n_runs == 720 and e.n_crossings == 720 * 5
    truth_c = effective_sigma_c(sigma_c, q)
    for fit in (e.ml, e.wls, e.ols):
        assert fit.covers(truth_c, sigma_m) == (True, True), (setting, fit)
    assert_ls_and_ml_agree(e.ml, e.ols)
    assert_ls_and_ml_agree(e.ml, e.wls)


def assert_ls_and_ml_agree(ml, ls):
    """Least squares and maximum likelihood agree within their intervals.

    The ML estimate lies in the LS interval and the intervals overlap; and, ML being efficient, the
    difference of the two (variance scale) is within 3.29 of its standard deviation
    sqrt(var_LS - var_ML) (Hausman).  An LS estimate need not lie inside the much narrower ML
    interval of sigma_c: ML uses the within-run correlations that the per-distance variances lose.
    """
    assert ls.covers(ml.sigma_c, ml.sigma_m) == (True, True), (ls, ml)
    for i, (a, b) in enumerate(((ls.sigma_c_interval, ml.sigma_c_interval), (ls.sigma_m_interval, ml.sigma_m_interval))):
        assert a[0] <= b[1] and b[0] <= a[1]
        diff = (ls.sigma_c, ls.sigma_m)[i] ** 2 - (ml.sigma_c, ml.sigma_m)[i] ** 2
        spread = math.sqrt(max(ls.covariance[i, i] - ml.covariance[i, i], 0.0))
        assert abs(diff) <= 3.29 * spread, (i, diff, spread)


def test_90_percent_intervals_cover_the_truth_90_percent_of_the_time(protocol, lines):
    """400 seeds: the coverage count must lie in the central 99.9 % of Binomial(400, 0.9) and
    within the issue's 85-95 % (for 400 seeds the binomial band lies inside it)."""
    sigma_c, sigma_m, _ = SETTINGS["sde"]
    n_seeds = 400
    hits = {"ml": np.zeros(2, int), "wls": np.zeros(2, int), "ols": np.zeros(2, int)}
    for seed in range(n_seeds):
        data = simulate(protocol, sigma_c, sigma_m, np.random.default_rng([1992, seed]), rate=25.0,
                        lines=lines).crossings().data
        hits["ml"] += maximum_likelihood(data, level=0.9).covers(sigma_c, sigma_m)
        hits["wls"] += least_squares(data, weighted=True, level=0.9).covers(sigma_c, sigma_m)
        hits["ols"] += least_squares(data, weighted=False, level=0.9).covers(sigma_c, sigma_m)
    lo, hi = stats.binom.ppf([0.0005, 0.9995], n_seeds, 0.9)
    for method, (c, m) in hits.items():
        for name, count in (("sigma_c", c), ("sigma_m", m)):
            assert lo <= count <= hi, f"{method} {name}: {count}/{n_seeds} outside the binomial band [{lo}, {hi}]"
            assert 0.85 <= count / n_seeds <= 0.95, f"{method} {name}: coverage {count / n_seeds:.3f}"


@pytest.mark.parametrize("noise_model", ["sde", "uniform_cone"])
def test_chi_square_accepts_the_sde_and_rejects_the_matched_cone(protocol, lines, noise_model):
    ex = simulate(protocol, 1.0e-4, 1.4e-3, np.random.default_rng(5), noise_model=noise_model, lines=lines)
    est = UncertaintyEstimator(EstimatorConfig(confidence=0.9))
    est.add_commands(ex.command_times, ex.command_velocities)
    est.add_poses(ex.pose_times, ex.pose_positions)
    e = est.fit()
    assert e.n_distances_tested == 5
    if noise_model == "sde":
        assert e.model_accepted and e.n_distances_accepted >= 4
    else:
        assert e.model_accepted is False and e.n_distances_accepted <= 1


def test_cone_is_matched_to_the_same_variance_at_5_in(protocol, lines):
    """The rejection is about the shape, not a larger spread: same variance at the 5-in circle."""
    sigma_c, sigma_m = 1.0e-4, 1.4e-3
    v = {}
    for model in ("sde", "uniform_cone"):
        data = simulate(protocol, sigma_c, sigma_m, np.random.default_rng(6), noise_model=model,
                        lines=lines).crossings().data
        v[model] = np.var(data.displacement[:, -1], ddof=1)
    # sample variances of 720 values: relative sd <= sqrt(2/719) (normal); 5-sigma band on the ratio
    assert v["uniform_cone"] / v["sde"] == pytest.approx(1.0, abs=5 * math.sqrt(2 * 2 / 719))
