"""ros.estimate_message: an estimate's DiagnosticStatus keys and back."""
from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("diagnostic_msgs")
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue  # noqa: E402

from puma_uncertainty.estimation.estimator import UncertaintyEstimator  # noqa: E402
from puma_uncertainty.protocols.control import ControlUncertaintyProtocol, simulate  # noqa: E402
from puma_uncertainty.ros.estimate_message import STATUS_NAME, estimate_key_values, parse_estimate  # noqa: E402


def test_keys_round_trip_and_other_statuses_are_ignored():
    protocol = ControlUncertaintyProtocol(n_runs=4, places=(("middle", (0.6, -0.15005, 0.5)),))
    ex = simulate(protocol, 2.54e-4, 1.4e-3, np.random.default_rng(3), lines=protocol.lines(with_ik=False))
    est = UncertaintyEstimator()
    est.add_commands(ex.command_times, ex.command_velocities)
    est.add_poses(ex.pose_times, ex.pose_positions)
    estimate = est.fit()
    pairs = estimate_key_values(estimate)
    keys = [k for k, _ in pairs]
    assert len(keys) == len(set(keys))
    other = DiagnosticStatus(name="something else", values=[KeyValue(key="sigma_c", value="1.0")])
    ours = DiagnosticStatus(name=STATUS_NAME, values=[KeyValue(key=k, value=v) for k, v in pairs])
    values = parse_estimate(DiagnosticArray(status=[other, ours]))
    assert values == dict(pairs)
    assert float(values["sigma_c"]) == estimate.sigma_c and float(values["sigma_m"]) == estimate.sigma_m
    assert int(values["n_poses"]) == estimate.n_poses
    assert math.isclose(float(values["ml.sigma_c.low"]), estimate.ml.sigma_c_interval[0])
    assert parse_estimate(DiagnosticArray(status=[other])) == {}
