"""suite.steps.control: the lost-pose count looks only where the estimator keeps every pose."""
import numpy as np
import pytest

pytest.importorskip("rclpy")
from puma_uncertainty.suite.steps.control import POSE_RATE, ControlStep  # noqa: E402

WINDOW = 0.5   # [s] the hold before each line


def _samples(stamps: np.ndarray) -> dict:
    # (command times, command velocities, pose times, pose positions), as the estimator saves them
    return {"sim_0": (np.zeros(0), np.zeros((0, 3)), stamps, np.zeros((stamps.size, 3)))}


def test_lost_poses_are_counted_in_the_hold_windows_only():
    stamps = np.round(np.arange(0, int(20 * POSE_RATE) + 1) / POSE_RATE, 9)   # 0 .. 20 s at 50 Hz
    segments = [{"namespace": "sim_0", "starts": [2.0, 6.0, 10.0]}]
    assert ControlStep.missing_poses(_samples(stamps), segments, WINDOW) == 0
    # the estimator dropped the idle poses between lines: still nothing missing
    held = stamps[np.any([(stamps >= t0 - WINDOW - 1e-9) & (stamps <= t0 + 1e-9) for t0 in (2.0, 6.0, 10.0)], axis=0)]
    assert held.size == 3 * (int(WINDOW * POSE_RATE) + 1)
    assert ControlStep.missing_poses(_samples(held), segments, WINDOW) == 0
    # a stream that lost 3 poses of one window and 1 on its edge (the line's start)
    lost = held[~np.isin(held, [5.6, 5.7, 5.8, 10.0])]
    assert ControlStep.missing_poses(_samples(lost), segments, WINDOW) == 4
