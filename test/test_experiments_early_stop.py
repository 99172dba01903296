"""Early stopping changes no outcome: seeded trials per experiment on pybullet in process (200
under ``-m slow``, 40 and 20 in the default run).

A trial with ``early_stop`` that no stop rule ends runs the very code of the whole trial, so only
the trials a rule ended are run again without it; each must give the same outcome.  The settings
are the main job's (velocity profile: tau_max 2 s, f_max 14 N, the optimised profile, where both
rules fire often; peg-in-hole: the notch at 0.08 m per plan unit, a plan that leaves the scene).
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from puma_uncertainty.campaigns import peg_in_hole as peg
from puma_uncertainty.campaigns import velocity_profile as vp
from puma_uncertainty.campaigns.experiment import sim_seed
from puma_uncertainty.campaigns.simulators import base_parameters, fresh_reset
from puma_uncertainty.peg_in_hole import paper_setting
from puma_uncertainty.protocols.velocity_profile import run_trial
from puma_uncertainty.transport.in_process import InProcessSim

def sizes(default: int) -> list:
    return [pytest.param(default, id=str(default)), pytest.param(200, id="200", marks=pytest.mark.slow)]


def _seeds(seed: int, n: int) -> list[np.random.SeedSequence]:
    return [np.random.SeedSequence(seed, spawn_key=(i,)) for i in range(n)]


@pytest.mark.parametrize("trials", sizes(40))
def test_velocity_profile_trials_decided_early_end_as_the_whole_trials(trials):
    cell = {**vp._defaults(), "simulator": "pybullet", "tau_max": 2.0, "f_max": 14.0, "sigma_m": 3.05e-3,
            "sigma_w0": 0.01, "planner": "optimised"}
    profile = vp.prepare(cell).payload
    approach, period = vp._approach()
    early, whole = vp.protocol(cell), dataclasses.replace(vp.protocol(cell), early_stop=False)
    assert early.early_stop
    decided = 0
    with InProcessSim({**base_parameters(), **vp.sim_parameters(cell)}) as sim:
        for seed in _seeds(3, trials):
            s = sim_seed(seed)
            fresh_reset(sim, s)
            short = run_trial(sim, profile, np.array(vp.DOWN), early, approach, period, seed=s)
            if not short.decided_early:
                continue
            decided += 1
            fresh_reset(sim, s)
            full = run_trial(sim, profile, np.array(vp.DOWN), whole, approach, period, seed=s)
            assert not full.decided_early
            assert short.success == full.success is False
            assert short.trace_time[-1] < full.trace_time[-1]   # it did stop early
    assert decided >= trials // 10, f"only {decided} of {trials} trials were decided early: the rules went unexercised"


@pytest.mark.parametrize("trials", sizes(20))   # a whole trial that left the scene: 5 s of sim time
def test_peg_in_hole_trials_decided_early_end_as_the_whole_trials(trials):
    """The eq. 8 plan's first move, then held up and to the left, away from the notch: the trials that
    do not stick on the way leave the scene, where the rule ends them (with the plans themselves a
    trial ends at its first stick all but a few times in a hundred)."""
    cell = {**peg.DEFAULTS, "simulator": "pybullet", "plane_scale": 0.08, "plan": "optimised", "n_samples": 2000,
            "n_predict": 2000}
    directions = np.array([peg.prepare(cell).payload[0], 2.6])
    scene, model = paper_setting.scene(cell["geometry"]), peg.model(cell)
    early = dataclasses.replace(peg._trial(cell), hold_moves=4)   # the rule's time is the held moves'
    whole = dataclasses.replace(early, early_stop=False)
    assert early.early_stop
    decided = 0
    with InProcessSim(base_parameters()) as sim:
        sim.set_parameters(peg.sim_parameters(cell))
        for i, seed in enumerate(_seeds(5, trials)):
            q0 = scene.start + model.sigma_0 * np.random.default_rng(seed).standard_normal(2)
            s = sim_seed(seed)
            fresh_reset(sim, s)
            short = early.run(sim, i, scene, model, q0, directions, seed=s)
            if not short.decided_early:
                continue
            decided += 1
            fresh_reset(sim, s)
            full = whole.run(sim, i, scene, model, q0, directions, seed=s)
            assert (short.success, full.success) == (False, False)
            assert short.end_time < full.end_time
    assert decided >= trials // 4, f"only {decided} of {trials} trials were decided early: the rule went unexercised"
