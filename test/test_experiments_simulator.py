"""The simulator interface's ROS-free parts: the status as data, stamps, trial seeds, the one
3-sigma agreement test, and the in-process simulator's parameters, pause and determinism."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from puma_uncertainty.protocols.agreement import SIGMA_LEVEL, agrees, binomial_p_value
from puma_uncertainty.protocols.simulator import SimStatus, stamp_seconds, trial_seed


def test_status_round_trips_through_its_key_values() -> None:
    status = SimStatus(sim_time=12.345678901234, paused=True, queued=152, resets=3, reset_time=0.1 + 0.2,
                       requests=9, guard_tripped=True, guard_trip_time=12.3, guard_trip_force=2.5000000001)
    values = dict(status.key_values())
    assert values["paused"] == "true" and values["queued"] == "152"
    assert SimStatus.from_key_values(values) == status   # floats in full precision
    untripped = SimStatus(1.0, False, 0, 0, math.nan, 0)
    back = SimStatus.from_key_values(dict(untripped.key_values()))
    assert not back.guard_tripped and math.isnan(back.guard_trip_time) and math.isnan(back.reset_time)


def test_a_bad_status_is_refused_naming_the_key() -> None:
    values = dict(SimStatus(1.0, False, 0, 0, 0.0, 0).key_values())
    with pytest.raises(ValueError, match="queued"):
        SimStatus.from_key_values({**values, "queued": "many"})
    with pytest.raises(ValueError, match="paused"):
        SimStatus.from_key_values({**values, "paused": "yes"})
    del values["resets"]
    with pytest.raises(ValueError, match="resets"):
        SimStatus.from_key_values(values)


def test_stamps_are_whole_nanoseconds_as_ros_carries_them() -> None:
    assert stamp_seconds(2.9999999999999996) == 3.0
    assert stamp_seconds(1.0000000004) == 1.0
    assert stamp_seconds(1.0000000006) == 1.000000001
    assert stamp_seconds(12.34) == 12 + 340_000_000 * 1e-9


def test_trial_seeds_depend_on_the_campaign_seed_and_index_only() -> None:
    seeds = {trial_seed(c, i) for c in range(5) for i in range(200)}
    assert len(seeds) == 1000 and all(0 <= s < 2 ** 31 - 1 for s in seeds)
    # pinned: a changed mapping would silently change every campaign's trials
    assert trial_seed(3, 7) == 3_055_443 and trial_seed(0, 0) == 1


def test_one_three_sigma_binomial_check() -> None:
    assert SIGMA_LEVEL == pytest.approx(0.0027, abs=1e-6)
    assert agrees(SIGMA_LEVEL) and not agrees(SIGMA_LEVEL * 0.999) and not agrees(math.nan)
    assert binomial_p_value(15, 30, 0.5) == pytest.approx(stats.binomtest(15, 30, 0.5).pvalue)
    assert binomial_p_value(30, 30, 1.0) == 1.0 and binomial_p_value(29, 30, 1.0) == 0.0
    assert binomial_p_value(0, 30, 0.0) == 1.0
    assert math.isnan(binomial_p_value(3, 0, 0.5)) and math.isnan(binomial_p_value(3, 10, math.nan))
    # 30/30 against 0.75 is far outside 3 standard errors; 24/30 inside
    assert not agrees(binomial_p_value(30, 30, 0.75)) and agrees(binomial_p_value(24, 30, 0.75))


pytest.importorskip("pybullet")


@pytest.fixture(scope="module")
def local():
    from puma_uncertainty.transport.in_process import InProcessSim

    sim = InProcessSim({"seed": 5, "sigma_force": 0.1})
    yield sim
    sim.close()


def test_in_process_parameters_are_checked_as_the_node_checks_them(local) -> None:
    with pytest.raises(ValueError, match="juggle"):
        local.set_parameters({"juggle": 1})
    with pytest.raises(ValueError, match="sigma_m"):
        local.set_parameters({"sigma_m": -1.0})
    with pytest.raises(ValueError, match="publish_rate"):
        local.set_parameters({"publish_rate": 300.0})   # does not divide physics_rate
    with pytest.raises(ValueError, match="read-only"):
        local.set_parameters({"physics_rate": 2000.0})
    assert local.get_parameters(["sigma_force"]) == {"sigma_force": 0.1}


def test_in_process_reset_pause_and_streams(local) -> None:
    before = local.status()
    t_reset = local.reset(seed=8)
    status = local.status()
    assert status.paused and status.resets == before.resets + 1 and status.reset_time == t_reset
    with pytest.raises(RuntimeError, match="paused"):
        next(local.samples("wrist_wrench"))
    local.set_paused(False)
    first = [s for _, s in zip(range(20), local.samples("wrist_wrench"))]
    period = 1.0 / local.get_parameters(["publish_rate"])["publish_rate"]
    assert np.allclose(np.diff([s.stamp for s in first]), period) and first[0].stamp > t_reset
    # the same seed, the same readings: the streams restart at the reset
    local.reset(seed=9)
    local.reset(seed=8)
    local.set_paused(False)
    again = [s for _, s in zip(range(20), local.samples("wrist_wrench"))]
    assert [s.values for s in again] == [s.values for s in first]
    assert np.std([s.values[2] for s in first]) > 0.05   # the sensor noise is in them
    local.send_twist((0.0, 0.0, 0.01), 0.0)
    local.advance_to(local.sim.time + 0.5)
    assert local.collected("tool_pose")[-1].values[2] > local.collected("tool_pose")[0].values[2] + 0.003


def test_the_factory_opens_in_process_without_a_node_and_refuses_the_other_transports_options() -> None:
    from puma_uncertainty.campaigns.simulators import base_parameters, trial_simulator
    from puma_uncertainty.transport.factory import open_simulator
    from puma_uncertainty.transport.in_process import InProcessSim

    with open_simulator({"seed": 5, "sigma_force": 0.1}, streams=("tool_pose",)) as sim:
        assert isinstance(sim, InProcessSim) and list(sim._samples) == ["tool_pose"]
        assert sim.get_parameters(["seed", "sigma_force"]) == {"seed": 5, "sigma_force": 0.1}
    with pytest.raises(ValueError, match="over ROS"):
        open_simulator(timeout=5.0)
    with pytest.raises(ValueError, match="the node's parameters"):
        open_simulator({"seed": 5}, node=object())
    with trial_simulator({"seed": 9}) as sim:   # puma_sim's file under the overrides
        base = base_parameters()
        assert sim.get_parameters(["real_time_factor", "sigma_m"]) == {"real_time_factor": 0.0,
                                                                        "sigma_m": base["sigma_m"]}
        assert sim.get_parameters(["seed"]) == {"seed": 9}
