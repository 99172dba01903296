"""The offline estimator on bags written with puma_uncertainty.bag: same numbers as the live path."""
import numpy as np
import pytest
from ros_helpers import stream_records, write_bag

from puma_uncertainty.bag.writer import BagWriter
from puma_uncertainty.estimation.estimator import EstimationError, UncertaintyEstimator
from puma_uncertainty.estimation.offline import estimate_from_bag
from puma_uncertainty.protocols.control import ControlUncertaintyProtocol, simulate

PROTOCOL = ControlUncertaintyProtocol(n_runs=2, places=(("middle", (0.6, -0.15005, 0.5)),))
TWIST, POSE = "geometry_msgs/msg/TwistStamped", "geometry_msgs/msg/PoseWithCovarianceStamped"


@pytest.fixture(scope="module")
def streams():
    ex = simulate(PROTOCOL, 2.54e-4, 1.4e-3, np.random.default_rng(4), lines=PROTOCOL.lines(with_ik=False))
    return ex.command_times, ex.command_velocities, ex.pose_times, ex.pose_positions


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_bag_gives_the_estimate_of_its_numbers(tmp_path, streams, storage):
    bag = write_bag(tmp_path / "bag", stream_records(streams), storage)
    offline = estimate_from_bag(bag)
    est = UncertaintyEstimator()
    ct, cv, pt, pp = streams
    est.add_commands(ct, cv)
    est.add_poses(pt, pp)
    live = est.fit()
    assert offline.n_runs == live.n_runs == PROTOCOL.n_lines
    assert offline.sigma_c == pytest.approx(live.sigma_c, rel=1e-9)  # stamps rounded to ns
    assert offline.sigma_m == pytest.approx(live.sigma_m, rel=1e-9)


def test_clear_errors(tmp_path, streams):
    with pytest.raises(FileNotFoundError):
        estimate_from_bag(tmp_path / "missing")
    (tmp_path / "notabag").mkdir()
    with pytest.raises(ValueError, match="not a rosbag2 bag"):
        estimate_from_bag(tmp_path / "notabag")
    bag = write_bag(tmp_path / "bag", stream_records(streams))
    with pytest.raises(ValueError, match="pose_topic='/measured' is not in bag"):
        estimate_from_bag(bag, pose_topic="measured")
    with pytest.raises(ValueError, match="has type"):
        estimate_from_bag(bag, command_topic="tool_pose")
    nan = write_bag(tmp_path / "nan", stream_records(streams, nan_pose=50))
    with pytest.raises(ValueError, match="finite"):
        estimate_from_bag(nan)
    assert estimate_from_bag(nan, skip_invalid=True).n_invalid == 1
    empty = tmp_path / "empty"
    with BagWriter(empty, "mcap") as w:
        w.add_topic("/cmd_vel", TWIST)
        w.add_topic("/tool_pose", POSE)
    with pytest.raises(ValueError, match="no messages"):
        estimate_from_bag(empty)
    ct, cv, pt, pp = streams
    few = write_bag(tmp_path / "few", stream_records((ct[:4], cv[:4], pt[:400], pp[:400])))
    with pytest.raises(EstimationError, match="too few samples"):
        estimate_from_bag(few)
