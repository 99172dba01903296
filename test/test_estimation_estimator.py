"""The stateful estimator: input checks, fits, kept estimates, JSON, persistence."""
import json
import math

import numpy as np
import pytest

from puma_uncertainty.estimation.estimator import EstimationError, EstimatorConfig, UncertaintyEstimator
from puma_uncertainty.protocols.control import ControlUncertaintyProtocol, simulate

PROTOCOL = ControlUncertaintyProtocol(n_runs=4, places=(("middle", (0.6, -0.15005, 0.5)),))


@pytest.fixture(scope="module")
def streams():
    ex = simulate(PROTOCOL, 2.54e-4, 1.4e-3, np.random.default_rng(9), lines=PROTOCOL.lines(with_ik=False))
    return ex.command_times, ex.command_velocities, ex.pose_times, ex.pose_positions


def filled(streams, config=None):
    est = UncertaintyEstimator(config)
    ct, cv, pt, pp = streams
    est.add_commands(ct, cv)
    est.add_poses(pt, pp)
    return est


def test_one_by_one_equals_bulk(streams):
    bulk = filled(streams).fit()
    single = UncertaintyEstimator()
    ct, cv, pt, pp = streams
    for t, v in zip(ct, cv):
        single.add_command(t, v)
    for t, p in zip(pt, pp):
        single.add_pose(t, p)
    assert single.fit().sigma_c == bulk.sigma_c


def test_estimate_fields_and_json(streams):
    e = filled(streams).fit()
    assert e.n_runs == 64 and e.n_crossings == 64 * 5 and e.n_rejected_runs == 0
    assert e.sigma_c == e.ml.sigma_c and e.sigma_c_interval == e.ml.sigma_c_interval
    assert [round(d.radius / 0.0254, 9) for d in e.distances] == [1, 2, 3, 4, 5]
    assert all(d.verdict in ("accept", "reject") for d in e.distances)
    text = json.dumps(e.to_dict())
    back = json.loads(text)
    assert back["sigma_m"] == e.sigma_m and back["ols"]["method"] == "ols"
    assert len(back["distances"]) == 5 and "confidence_level" in back["distances"][0]
    assert "sigma_c=" in e.summary()


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_non_finite_input_is_refused_and_counted(streams, bad):
    est = filled(streams)
    n = est.n_poses
    with pytest.raises(ValueError, match="finite"):
        est.add_pose(1.0, (0.1, bad, 0.2))
    with pytest.raises(ValueError, match="finite"):
        est.add_command(bad, (0.1, 0.0, 0.0))
    with pytest.raises(ValueError):
        est.add_poses([1.0, 2.0], [[0, 0, 0], [0, 0, bad]])
    with pytest.raises(ValueError, match="3 numbers"):
        est.add_pose(1.0, (0.1, 0.2))
    assert est.n_poses == n and est.n_invalid == 4
    assert est.fit().n_invalid == 4


def test_failed_fit_keeps_the_previous_estimate(streams):
    est = filled(streams)
    first = est.fit()
    est.config = EstimatorConfig(min_samples=1000)
    with pytest.raises(EstimationError, match="too few samples"):
        est.fit()
    assert est.estimate is first


def test_clear_errors_for_empty_and_short_input():
    est = UncertaintyEstimator()
    with pytest.raises(EstimationError, match="no commands"):
        est.fit()
    est.add_command(0.0, (0.0, 0.0, 0.0))
    with pytest.raises(EstimationError, match="no poses"):
        est.fit()
    short = ControlUncertaintyProtocol(n_runs=1, n_directions=2, length=0.01, places=PROTOCOL.places)
    ex = simulate(short, 1e-4, 1e-3, np.random.default_rng(0), lines=short.lines(with_ik=False))
    est = UncertaintyEstimator()
    est.add_commands(ex.command_times, ex.command_velocities)
    est.add_poses(ex.pose_times, ex.pose_positions)
    with pytest.raises(EstimationError, match="first circle"):
        est.fit()


def test_state_round_trip(streams, tmp_path):
    est = filled(streams)
    e = est.fit()
    path = tmp_path / "sub" / "state.npz"
    est.save_state(path)
    again = UncertaintyEstimator()
    again.load_state(path)
    assert again.n_poses == est.n_poses and again.fit().sigma_c == e.sigma_c
    assert not list(path.parent.glob("*.tmp"))
    with pytest.raises(FileNotFoundError):
        again.load_state(tmp_path / "missing.npz")
    (tmp_path / "junk.npz").write_bytes(b"junk")
    with pytest.raises(ValueError, match="not an estimator state"):
        again.load_state(tmp_path / "junk.npz")


def test_reset_forgets_everything(streams):
    est = filled(streams)
    est.fit()
    est.reset()
    assert est.n_poses == 0 and est.estimate is None


def test_bad_config_names_the_parameter():
    with pytest.raises(ValueError, match="circle_spacing"):
        EstimatorConfig(circle_spacing=-1.0)
    with pytest.raises(ValueError, match="confidence"):
        EstimatorConfig(confidence=1.0)
    with pytest.raises(ValueError, match="ml_interval"):
        EstimatorConfig(ml_interval="bayes")


def test_samples_take_32_bytes_each_and_arrays_are_copies(streams):
    # A 10-minute 1 kHz pose stream is 600 000 poses: held as Python tuples that was ~100 MB, as
    # float64 rows 19 MB.  Same numbers, same estimate (test_one_by_one_equals_bulk).
    import tracemalloc

    ct, cv, pt, pp = streams
    n = 100_000
    est = UncertaintyEstimator(compact_min=n + 1)  # all held: the cost of one row
    est.add_commands(ct, cv)
    tracemalloc.start()
    try:
        before = tracemalloc.get_traced_memory()[0]
        for k in range(n):
            est.add_pose(0.001 * k, (0.6, -0.15, 0.5))
        held = tracemalloc.get_traced_memory()[0] - before
    finally:
        tracemalloc.stop()
    assert est.n_poses == n
    assert held < 2.1 * 32 * n, f"{held / n:.0f} bytes a pose"  # doubling growth: at most 2x
    t, p = est.arrays()[2:]
    assert t.shape == (n,) and p.shape == (n, 3) and t[-1] == pytest.approx(0.001 * (n - 1))
    t[:] = -1.0  # the caller's copy
    assert est.arrays()[2][0] == 0.0


def _back_and_forth(t0: float, n: int, period: float = 0.5, speed: float = 0.01):
    """Commands reversing every ``period`` s without a pause (the soak's): runs with no stationary
    measurements before them."""
    t = t0 + period * np.arange(n)
    v = np.zeros((n, 3))
    v[:, 0] = speed * np.where(np.arange(n) % 2 == 0, 1.0, -1.0)
    return t, v


def _soak_streams(streams, rate=1000.0):
    """The protocol's lines (poses at ``rate``), then 60 s idle, then 60 s of back-and-forth."""
    ct, cv, pt, pp = streams
    end = float(pt.max())
    bt, bv = _back_and_forth(end + 60.0, 120)
    t = np.arange(0.0, end + 60.0 + 60.0, 1.0 / rate)
    # the protocol's measured positions, resampled: runs and stationary windows as before
    p = np.column_stack([np.interp(t, pt, pp[:, k]) for k in range(3)])
    ct2, cv2 = np.concatenate([ct, bt, [bt[-1] + 0.5]]), np.concatenate([cv, bv, [np.zeros(3)]])
    return ct2, cv2, t, p


def test_compaction_drops_unusable_poses_and_keeps_every_number(streams):
    ct, cv, pt, pp = _soak_streams(streams)
    whole = UncertaintyEstimator(compact_min=pt.size + 1)
    small = UncertaintyEstimator(compact_min=1024)
    for est in (whole, small):
        est.add_commands(ct, cv)
    for k in range(0, pt.size, 500):  # in chunks, as a subscriber's bursts would come
        whole.add_poses(pt[k:k + 500], pp[k:k + 500])
        small.add_poses(pt[k:k + 500], pp[k:k + 500])
    assert whole.n_poses_held == pt.size and small.n_poses == whole.n_poses == pt.size
    # the idle minute and the back-and-forth minute (its runs are too short for the first circle;
    # but the last POSE_TAIL s) are dropped
    small.compact()
    assert small.n_poses_held <= pt.size - 1000 * (60 + 60 - 10), small.n_poses_held
    a, b = whole.fit(), small.fit()
    assert (b.sigma_c, b.sigma_m, b.n_runs, b.n_crossings) == (a.sigma_c, a.sigma_m, a.n_runs, a.n_crossings)
    assert b.n_rejected_runs == a.n_rejected_runs >= 100 and b.rejected_reasons == a.rejected_reasons
    assert b.ml.sigma_c_interval == a.ml.sigma_c_interval and b.n_poses == a.n_poses


def test_memory_stays_bounded_on_an_endless_back_and_forth():
    est = UncertaintyEstimator()
    rate, seconds = 1000.0, 600.0
    ct, cv = _back_and_forth(0.0, int(seconds / 0.5))
    est.add_commands(ct, cv)
    peak = 0
    for k in range(int(seconds)):
        t = k + np.arange(int(rate)) / rate
        est.add_poses(t, np.column_stack([t * 0.0 + 0.6, t * 0.0 - 0.15, t * 0.0 + 0.5]))
        peak = max(peak, est.n_poses_held)
    assert est.n_poses == int(rate * seconds)
    # the tail (10 s at 1 kHz) doubled at most before the next compaction: < 1 MB of rows
    assert peak <= 2 * (10.0 * rate + 1) + 8192, peak
