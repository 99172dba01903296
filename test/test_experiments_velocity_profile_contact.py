"""A plan that starts in contact (the surface behind the start, s_c <= 0): its own outcome, a failure,
not an impact at zero speed, in the core trials and in the trial protocol on a simulator."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from puma_uncertainty.protocols.simulator import Sample, SimStatus
from puma_uncertainty.protocols.velocity_profile import (GuardedApproach, TrialProtocol, free_force, impact_profile,
                                                         run_trial, simulate_trials, summarize)
from puma_uncertainty.velocity_profile.impact import ImpactModel
from puma_uncertainty.velocity_profile.model import ApproachModel
from puma_uncertainty.velocity_profile.planner import PlanningProblem, best_constant_velocity

PROTOCOL = TrialProtocol(trials=1, tau_max=10.0, f_max=1e3, target_force=5.0, contact_threshold=2.0, hold_time=0.1)
DOWN = np.array([0.0, 0.0, -1.0])
FREE = free_force(0.25)     # [N] a 0.25 kg tool pointing down
PERIOD = 0.01               # [s] the wrench readings' period


class ScriptedSim:
    """A Simulator whose wrench along the approach is ``force(t)`` [N] over the free tool's reading
    (t from the reset), read every PERIOD: what a protocol sees, without physics."""

    def __init__(self, force):
        self.force, self.t_reset, self.queued, self.paused = force, 0.0, 0, True

    def reset(self, seed=None):
        self.t_reset += 1.0
        self.queued, self.paused = 0, True
        return self.t_reset

    def set_paused(self, paused):
        self.paused = bool(paused)
        return SimStatus(self.t_reset, self.paused, self.queued, 1, self.t_reset, 0)

    def send_twist(self, linear, stamp, angular=(0.0, 0.0, 0.0)):
        self.queued += 1

    def deliver(self, count):
        assert self.queued == count

    def samples(self, stream):
        assert stream == "wrist_wrench"
        for k in range(1, 10_000):
            assert not self.paused, "read while paused"
            yield Sample(self.t_reset + k * PERIOD, (0.0, 0.0, FREE + self.force(k * PERIOD), 0.0, 0.0, 0.0))

    def collected(self, stream):
        return []


def trial(force):
    profile = impact_profile(0.05, 0.1, 1.0)
    return run_trial(ScriptedSim(force), profile, DOWN, PROTOCOL, GuardedApproach(1e-3, free_force=FREE), PERIOD)


def test_a_force_at_rest_is_a_start_in_contact_not_an_impact():
    rec = trial(lambda t: 4.0)        # pressed by 4 N > the 2 N threshold before the tool moves
    assert rec.start_in_contact and rec.contact and not rec.success
    assert rec.contact_time == 0.0 and rec.contact_position == 0.0 and math.isnan(rec.impact_velocity)
    assert rec.peak_force == pytest.approx(4.0)
    # the trial ends before the profile starts: only the baseline's readings
    assert rec.trace_time.size == GuardedApproach(1e-3).baseline_samples and np.all(rec.trace_time < 0)


def test_a_free_start_then_a_contact_is_an_impact():
    rec = trial(lambda t: 1.0 if t < 0.3 else 30.0)   # 1 N at rest: under the threshold
    assert not rec.start_in_contact and rec.contact
    assert rec.contact_time > 0.0 and rec.impact_velocity > 0.0


def test_without_the_free_reading_nothing_is_checked():
    profile = impact_profile(0.05, 0.1, 1.0)
    rec = run_trial(ScriptedSim(lambda t: 4.0 if t < 0.3 else 30.0), profile, DOWN, PROTOCOL,
                    GuardedApproach(1e-3), PERIOD)
    assert not rec.start_in_contact and rec.contact and rec.contact_time > 0.0


def test_free_force_checks_its_input():
    assert free_force(0.0) == 0.0 and free_force(1.0) == pytest.approx(-9.81)
    for bad in (-1.0, math.nan):
        with pytest.raises(ValueError, match="tool_mass"):
            free_force(bad)


def test_core_trials_start_in_contact_at_the_predicted_rate():
    # the surface 0.1 m ahead with a 0.04 m scatter: ~0.6 % of the trials start in contact
    problem = PlanningProblem(ApproachModel(0.1, sigma_w0=0.04, sensed_distance=0.1), ImpactModel(760.0, 0.0, 0.0, 40.0),
                              tau_max=4.0, f_max=20.0)
    plan = best_constant_velocity(problem)
    n = 20_000
    records = simulate_trials(problem.model, plan.profile, problem.impact, problem.tau_max, problem.f_max, n,
                              np.random.default_rng(5))
    summary = summarize(records, plan.success)
    p0 = float(plan.events.start_in_contact)
    lo, hi = stats.binom.ppf([0.00135, 0.99865], n, p0)
    assert 0.004 < p0 < 0.008 and lo <= summary.start_in_contact <= hi, (summary.start_in_contact, n * p0)
    for r in records:
        if r.start_in_contact:
            assert r.contact and not r.success and r.contact_time == 0.0 and math.isnan(r.impact_velocity)
    assert summary.agrees, summary


@pytest.mark.parametrize("seed", [3])
def test_in_process_free_start_reads_the_free_tool(seed):
    """puma_sim at home, the table 0.1 m below: the baseline is the free tool's weight, no false start."""
    pytest.importorskip("pybullet")
    from puma_uncertainty.paths import node_params_file, read_params_file
    from puma_uncertainty.transport.in_process import InProcessSim

    params = {**read_params_file(node_params_file("puma_sim"), "puma_sim"), "compliant": True, "sigma_m": 0.0,
              "real_time_factor": 0.0}
    with InProcessSim(params, streams=("wrist_wrench", "tool_pose")) as sim:
        approach = GuardedApproach(1e-3, free_force=free_force(sim.spec.tool_mass))
        sim.set_parameters(approach.guard_parameters(PROTOCOL, DOWN))
        period = 1.0 / float(sim.get_parameters(["publish_rate"])["publish_rate"])
        rec = run_trial(sim, impact_profile(0.05, 0.1, 1.0, fast=0.25, slow_from=0.09), DOWN, PROTOCOL, approach,
                        period, seed=seed)
        rest = [s.values[2] for s in sim.collected("wrist_wrench")[:approach.baseline_samples]]
        sigma_force = float(sim.get_parameters(["sigma_force"])["sigma_force"])
    assert rec.contact and not rec.start_in_contact and rec.impact_velocity > 0.0
    # the mean of the readings at rest: the free tool's weight within 4 standard errors of the noise
    assert abs(np.mean(rest) - approach.free_force) < 4.0 * sigma_force / math.sqrt(len(rest))


def test_in_process_a_table_above_the_start_is_a_start_in_contact():
    """The table drawn 2 mm into the tool (above the start): puma_sim's reset builds it, the wrist reads
    the press at rest, the trial is a start in contact, and the next world is a normal trial."""
    pytest.importorskip("pybullet")
    from puma_uncertainty.paths import node_params_file, read_params_file
    from puma_uncertainty.transport.in_process import InProcessSim

    params = {**read_params_file(node_params_file("puma_sim"), "puma_sim"), "compliant": True, "sigma_m": 0.0,
              "real_time_factor": 0.0}
    nominal = float(params["table_height"])
    with InProcessSim(params, streams=("wrist_wrench", "tool_pose")) as sim:
        approach = GuardedApproach(1e-3, free_force=free_force(sim.spec.tool_mass))
        sim.set_parameters(approach.guard_parameters(PROTOCOL, DOWN))
        period = 1.0 / float(sim.get_parameters(["publish_rate"])["publish_rate"])
        profile = impact_profile(0.05, 0.1, 1.0, fast=0.25, slow_from=0.09)
        sim.set_parameters({"table_height": nominal + 0.102})   # home tool0 is 0.1 m above the nominal top
        pressed = run_trial(sim, profile, DOWN, PROTOCOL, approach, period, seed=1)
        sim.set_parameters({"table_height": nominal})
        free = run_trial(sim, profile, DOWN, PROTOCOL, approach, period, seed=1)
        # a fixture into the arm beyond the tool is still refused
        sim.set_parameters({"table_height": nominal + 0.3})
        with pytest.raises(RuntimeError, match="reset refused"):
            sim.reset(2)
    assert pressed.start_in_contact and not pressed.success and math.isnan(pressed.impact_velocity)
    assert pressed.peak_force > 10 * PROTOCOL.contact_threshold      # k x: ~5e4 N/m x 2 mm
    assert not free.start_in_contact and free.contact and free.impact_velocity > 0.0
