"""Rest and motion from the data: stamp jitter, drops and late commands leave the estimate's statistics alone."""
import dataclasses
import math

import numpy as np
import pytest
from scipy.stats import binom

from puma_uncertainty.estimation.estimator import EstimatorConfig, UncertaintyEstimator
from puma_uncertainty.estimation.rest import sensor_sigma
from puma_uncertainty.protocols.control import ControlUncertaintyProtocol, simulate

PROTOCOL = ControlUncertaintyProtocol(n_directions=16, n_runs=2, places=(("middle", (0.6, -0.15005, 0.5)),
                                                                          ("outer", (0.7, -0.15005, 0.5))),
                                      settle=0.0)
SIGMA_C, SIGMA_M, RATE = 2.54e-4, 1.4e-3, 100.0
SEEDS = range(50)


def robot_log(ex, rng, jitter, drop, latency):
    """simulate's streams as a robot logs them: poses during the moves back to the start too, each
    line's commands stamped up to ``latency`` ahead of its motion, every stamp jittered uniformly over
    ``jitter``, a fraction ``drop`` of the poses lost."""
    n = len(ex.lines)
    t = ex.pose_times.reshape(n, -1)
    truth = ex.true_positions.reshape(n, -1, 3)
    extra_t, extra_x = [], []
    for i in range(1, n):
        a, b = truth[i - 1, -1], truth[i, 0]
        tt = np.arange(t[i - 1, -1] + 1 / RATE, t[i, 0] - 1e-9, 1 / RATE)
        u = np.arange(1, tt.size + 1) / (tt.size + 1)
        extra_t.append(tt)
        extra_x.append(a + (3 * u ** 2 - 2 * u ** 3)[:, None] * (b - a) + rng.normal(0, SIGMA_C, (tt.size, 3)))
    pt = np.concatenate([ex.pose_times] + extra_t)
    pp = np.concatenate([ex.pose_positions] + extra_x)
    ct = ex.command_times - np.repeat(rng.uniform(0, latency, n), 2)
    ct = ct + rng.uniform(-jitter / 2, jitter / 2, ct.size)
    pt = pt + rng.uniform(-jitter / 2, jitter / 2, pt.size)
    keep = rng.random(pt.size) >= drop
    order = np.argsort(pt[keep], kind="stable")  # the bag's order: by arrival
    return ct, ex.command_velocities, pt[keep][order], pp[keep][order]


def _fit(streams, mode):
    est = UncertaintyEstimator(EstimatorConfig(rest_detection=mode))
    est.add_commands(*streams[:2])
    est.add_poses(*streams[2:])
    return est.fit()


@pytest.fixture(scope="module")
def outcomes():
    out = {"clean": [], "jittered": []}
    for seed in SEEDS:
        rng = np.random.default_rng(seed)
        ex = simulate(PROTOCOL, SIGMA_C, SIGMA_M, rng, rate=RATE)
        clean = (ex.command_times, ex.command_velocities, ex.pose_times, ex.pose_positions)
        out["clean"].append(_fit(clean, "data"))
        out["jittered"].append(_fit(robot_log(ex, rng, jitter=0.01, drop=0.01, latency=0.01), "data"))
    return out


def test_intervals_cover_within_the_binomial_band_with_jitter_and_drops(outcomes):
    n = len(SEEDS)
    lo, hi = binom.ppf(0.00135, n, 0.95), binom.ppf(0.99865, n, 0.95)  # 3-sigma two-sided band
    for key, truth in (("sigma_c_interval", SIGMA_C), ("sigma_m_interval", SIGMA_M)):
        covered = sum(getattr(e, key)[0] <= truth <= getattr(e, key)[1] for e in outcomes["jittered"])
        assert lo <= covered <= hi, (key, covered, lo, hi)
    assert all(e.n_runs == PROTOCOL.n_lines for e in outcomes["jittered"])


def test_chi_square_acceptance_rate_is_the_one_without_jitter(outcomes):
    n = len(SEEDS)
    a = sum(bool(e.model_accepted) for e in outcomes["clean"])
    b = sum(bool(e.model_accepted) for e in outcomes["jittered"])
    p = (a + b) / (2 * n)
    band = 3 * math.sqrt(2 * p * (1 - p) / n) * n + 1  # two-proportion 3-sigma, in counts (+1: discreteness)
    assert abs(a - b) <= band, (a, b, band)


def test_data_rule_matches_the_stamp_rule_on_exact_stamps():
    rng = np.random.default_rng(3)
    ex = simulate(PROTOCOL, SIGMA_C, SIGMA_M, rng, rate=RATE)
    clean = (ex.command_times, ex.command_velocities, ex.pose_times, ex.pose_positions)
    stamps, data = _fit(clean, "stamps"), _fit(clean, "data")
    assert data.n_runs == stamps.n_runs
    # the rest cut (4.6 sigma, 3 sigma along the line) drops a few rest poses and the onset lag is
    # measured, not zero: a change far inside the sampling error (5 % of the interval's width)
    for key in ("sigma_c", "sigma_m"):
        lo, hi = getattr(stamps, f"{key}_interval")
        assert abs(getattr(data, key) - getattr(stamps, key)) < 0.05 * (hi - lo), key


def test_rules_reject_and_count_runs_without_rest():
    rng = np.random.default_rng(5)
    ex = simulate(PROTOCOL, SIGMA_C, SIGMA_M, rng, rate=RATE)
    pt, pp = ex.pose_times.copy(), ex.pose_positions.copy()
    before = (pt < ex.t_start[0] - 1e-9)
    pp[before] += rng.normal(0, 0.05, (int(before.sum()), 3))  # the first line's window: the arm still moving
    est = UncertaintyEstimator(EstimatorConfig(rest_detection="data"))
    est.add_commands(ex.command_times, ex.command_velocities)
    est.add_poses(pt, pp)
    result = est.fit()
    assert result.rejected_reasons == {"no rest before the run": 1}
    assert result.n_runs == PROTOCOL.n_lines - 1


def test_sensor_sigma_is_robust_to_a_few_outliers():
    rng = np.random.default_rng(0)
    windows = [rng.normal(0, 1e-3, (50, 3)) for _ in range(40)]
    windows[0][:5] += 0.1
    assert sensor_sigma(windows) == pytest.approx(1e-3, rel=0.05)


def test_late_motion_biases_the_stamp_rule_and_not_the_data_rule():
    """Commands stamped 30-60 ms ahead of the motion they cause (a driver's latency): by the stamps the
    path lengths are 6-12 mm long at the first circle and sigma_m comes out low; the onset from the poses
    takes the lag out.  Against 3 standard errors: the data rule's mean ratio to the truth, and the
    stamp rule's shortfall paired with it on the same logs."""
    ratios = {"stamps": [], "data": []}
    for seed in range(12):
        rng = np.random.default_rng(100 + seed)
        ex = simulate(PROTOCOL, SIGMA_C, SIGMA_M, rng, rate=RATE)
        ex = dataclasses.replace(ex, command_times=ex.command_times - 0.03)
        log = robot_log(ex, rng, jitter=0.01, drop=0.01, latency=0.03)
        for mode, found in ratios.items():
            found.append(_fit(log, mode).sigma_m / SIGMA_M)
    data, gap = np.array(ratios["data"]), np.array(ratios["stamps"]) - np.array(ratios["data"])
    n = data.size
    assert abs(data.mean() - 1) < 3 * data.std(ddof=1) / math.sqrt(n), data
    assert gap.mean() < -3 * gap.std(ddof=1) / math.sqrt(n), gap  # the bias this rule is for
