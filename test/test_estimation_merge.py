"""Merging the runs of several simulators: the estimate does not depend on who ran which star, or when."""
import numpy as np
import pytest

from puma_uncertainty.estimation.estimator import EstimatorConfig, UncertaintyEstimator
from puma_uncertainty.estimation.merge import Segment, fit_runs, segment_runs
from puma_uncertainty.protocols.control import ControlUncertaintyProtocol, simulate

PROTOCOL = ControlUncertaintyProtocol(n_directions=8, n_runs=4, places=(("middle", (0.6, -0.15005, 0.5)),))


def _stars():
    """Each star (repetition) simulated on its own, from time 0, with its own generator: a 'segment'."""
    lines = PROTOCOL.lines(with_ik=False)
    out = []
    for rep in range(PROTOCOL.n_runs):
        star = [ln for ln in lines if ln.repetition == rep]
        ex = simulate(PROTOCOL, 2.54e-4, 1.4e-3, np.random.default_rng(100 + rep), rate=50.0, lines=star)
        out.append((star, ex))
    return out


def _streams(assignment, offsets):
    """Concatenate the stars assigned to each simulator, each shifted to start at that sim's offset."""
    streams = {}
    segments = []
    for (star, ex), (sim, offset) in zip(_stars(), zip(assignment, offsets)):
        ct, cv, pt, pp = streams.setdefault(sim, ([], [], [], []))
        base = offset
        ct += list(ex.command_times + base)
        cv += list(ex.command_velocities)
        pt += list(ex.pose_times + base)
        pp += list(ex.pose_positions)
        end = base + float(ex.pose_times.max()) + 0.02
        segments.append((sim, Segment(base, end, tuple(ex.t_start + base), tuple(ln.index for ln in star))))
    return streams, segments


def _merged(assignment, offsets, config=None):
    streams, segments = _streams(assignment, offsets)
    keyed, rejected = [], []
    config = config or EstimatorConfig()
    for sim, seg in segments:
        ct, cv, pt, pp = (np.asarray(x, dtype=float) for x in streams[sim])
        k, r = segment_runs(seg, ct, cv.reshape(-1, 3), pt, pp.reshape(-1, 3), config)
        keyed += k
        rejected += r
    return fit_runs(keyed, rejected, config)


def test_one_or_three_simulators_give_the_same_estimate_to_the_last_bit():
    one = _merged([0, 0, 0, 0], [0.0, 40.0, 80.0, 120.0])
    # other simulators, other orders, other clock readings (stamps on the 20 ms grid, as the client's)
    three = _merged([2, 0, 1, 0], [3.46, 0.0, 1234.56, 60.02])
    assert one.n_runs == three.n_runs == PROTOCOL.n_lines
    assert (one.sigma_c, one.sigma_m) == (three.sigma_c, three.sigma_m)
    assert one.ml.sigma_m_interval == three.ml.sigma_m_interval
    assert [d.variance for d in one.distances] == [d.variance for d in three.distances]


def test_the_merge_equals_the_plain_estimator_on_one_stream():
    # a window edge between two samples: on a sample, float rounding of absolute times decides
    # whether it is in (the merge works on integer nanoseconds relative to the segment: exact)
    config = EstimatorConfig(stationary_window=0.49)
    streams, _ = _streams([0, 0, 0, 0], [0.0, 40.0, 80.0, 120.0])
    est = UncertaintyEstimator(config)
    ct, cv, pt, pp = streams[0]
    est.add_commands(ct, cv)
    est.add_poses(pt, pp)
    plain = est.fit()
    merged = _merged([0, 0, 0, 0], [0.0, 40.0, 80.0, 120.0], config)
    assert merged.sigma_c == pytest.approx(plain.sigma_c, rel=1e-9)
    assert merged.sigma_m == pytest.approx(plain.sigma_m, rel=1e-9)


def test_a_run_no_line_started_is_rejected_not_counted():
    (star, ex), *_ = _stars()
    seg = Segment(0.0, float(ex.pose_times.max()) + 0.02, tuple(ex.t_start[1:]), tuple(ln.index for ln in star[1:]))
    keyed, rejected = segment_runs(seg, ex.command_times, ex.command_velocities, ex.pose_times, ex.pose_positions)
    assert len(keyed) == len(star) - 1
    assert any("no commanded line" in r.reason for r in rejected)
