"""The validation sweeps of issue 23 (docs/VALIDATION.md): the estimator's coverage on pybullet data
and the velocity-profile sweep on pybullet, each as its shipped spec.  Their small variants run in
the default test run, the full specs behind ``-m slow`` (the coverage: 400 trials of 48 lines, ~25
CPU minutes; the sweep: 32,000 trials, ~40 CPU minutes; on 2 workers)."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from puma_uncertainty.campaigns import coverage
from puma_uncertainty.campaigns.family import FAMILY_ALPHA
from puma_uncertainty.campaigns.report import rows, to_json
from puma_uncertainty.campaigns.spec import SpecError, load_spec, parse_spec, trial_seeds
from puma_uncertainty.estimation.settings import estimator_config
from puma_uncertainty.paths import node_params_file, read_params_file
from puma_uncertainty.protocols.control_lines import simulator_parameters, stationary_window

SPECS = Path(__file__).resolve().parent.parent / "config" / "campaigns"
COVERAGE = SPECS / "estimator_coverage_pybullet.yaml"
SWEEP = SPECS / "velocity_profile_pybullet.yaml"


def test_the_pybullet_coverage_cell_runs_the_control_steps_simulator_and_estimator():
    cell = load_spec(COVERAGE).cells[0]
    p = coverage.protocol(cell)
    sim = coverage.sim_parameters(cell)
    assert {k: sim[k] for k in simulator_parameters(p)} == simulator_parameters(p)
    assert sim["max_tool_acceleration"] == 50.0 and sim["publish_rate"] == 50.0   # 0.2 m/s in one 4 ms period
    assert (sim["sigma_c"], sim["sigma_m"], sim["noise_model"]) == (2.54e-4, 1.4e-3, "sde")
    node = read_params_file(node_params_file("uncertainty_estimator"), "uncertainty_estimator")
    config = coverage.cell_estimator_config(cell)
    assert config == estimator_config({**node, "stationary_window": stationary_window(p)})
    assert (config.stationary_window, config.interval_level, config.ml_interval) == (0.5, 0.95, "profile")
    assert config.command_timeout == math.inf   # the node's 0: never


def test_the_suite_runs_its_control_simulators_with_the_same_settings():
    pytest.importorskip("rclpy")
    from puma_uncertainty.suite.steps.control import ControlStep

    step = ControlStep()
    options = {"directions": 16, "runs": 3, "places": 1, "seed": 1}
    sim = next(n for n in step.own_nodes(options) if n.base == "puma_sim").parameters
    expected = simulator_parameters(step.protocol(options))
    assert {k: sim[k] for k in expected} == expected


def test_a_pybullet_coverage_cell_with_a_rate_puma_sim_cannot_publish_is_refused():
    spec = {"experiment": "estimator_coverage", "seed": 1, "trials": 2,
            "settings": {"simulator": "pybullet", "rate": 30.0}, "grid": {"sigma_m": [1e-3]}}
    with pytest.raises(SpecError, match="rate=30.0.*physics_rate=1000"):
        parse_spec(spec)
    with pytest.raises(SpecError, match="simulator='gazebo'"):
        parse_spec({**spec, "settings": {"simulator": "gazebo"}})


def test_a_pybullet_estimate_lies_within_its_own_statistics_and_depends_on_its_seed_only():
    """One small trial (16 lines) on puma_sim in process: the estimated variances lie within 4 of
    their Fisher standard errors of the injected ones; the same seed gives the same estimate after
    another trial, another seed another one."""
    pytest.importorskip("pybullet")
    from puma_uncertainty.transport.in_process import InProcessSim
    from puma_uncertainty.campaigns.simulators import base_parameters

    spec = load_spec(COVERAGE, small=True)
    cell = spec.cells[0]
    prepared = coverage.prepare(cell)
    first, second = trial_seeds(spec.seed, 0, 2)
    with InProcessSim(base_parameters()) as sim:
        sim.set_parameters(coverage.sim_parameters(cell))
        a = coverage.sim_estimate(sim, cell, prepared, first)
        b = coverage.sim_estimate(sim, cell, prepared, second)
        again = coverage.sim_estimate(sim, cell, prepared, first)
    assert a.n_runs == 16 and a.n_rejected_runs == 0
    se = np.sqrt(np.diag(a.ml.covariance))
    assert abs(a.sigma_c ** 2 - cell["sigma_c"] ** 2) < 4 * se[0], (a.sigma_c, se)
    assert abs(a.sigma_m ** 2 - cell["sigma_m"] ** 2) < 4 * se[1], (a.sigma_m, se)
    assert (again.sigma_c, again.sigma_m) == (a.sigma_c, a.sigma_m)
    assert (b.sigma_c, b.sigma_m) != (a.sigma_c, a.sigma_m)


def test_the_velocity_sweep_can_tell_model_and_world_apart():
    """At least 8 cells, predictions spread over [0.3, 0.95], both planners at every point with
    different profiles (speeds more than 0.02 m/s apart somewhere), 1,000 or more trials per cell,
    stopped once decided."""
    from puma_uncertainty.campaigns import velocity_profile

    spec = load_spec(SWEEP)
    assert len(spec.cells) >= 8 and spec.trials >= 1000
    assert all(c["simulator"] == "pybullet" and c["early_stop"] for c in spec.cells)
    plans = [velocity_profile.prepare(c) for c in spec.cells]
    predicted = np.array([p.predicted["success"] for p in plans])
    assert np.all((predicted >= 0.3) & (predicted <= 0.95)), predicted
    assert predicted.min() < 0.35 and predicted.max() > 0.9
    settings = [tuple(c[k] for k in ("sigma_m", "tau_max", "sigma_w0", "f_max")) for c in spec.cells]
    assert len(set(settings)) == 8
    for k in ("sigma_m", "tau_max", "sigma_w0", "f_max"):
        assert len({c[k] for c in spec.cells}) == 2, k
    for a, b in zip(plans[0::2], plans[1::2]):   # (optimised, step_by_step) at each point: other speeds
        assert a.payload.v.shape == b.payload.v.shape and np.max(np.abs(a.payload.v - b.payload.v)) > 0.02


def _campaign(path: Path, small: bool):
    """The shipped spec's rows: the small variant in this process, the full one on 2 local workers."""
    spec = load_spec(path, small=small)
    if small:
        from puma_uncertainty.campaigns.runner import CampaignResult, CellResult

        cells = []
        for cell in spec.cells:
            prepared = spec.adapter.prepare(cell)
            outcomes = spec.adapter.trials(cell, prepared, trial_seeds(spec.seed, 0, spec.trials))
            cells.append(CellResult(cell, prepared, {e: np.array([o[e] for o in outcomes]) for e in prepared.predicted}))
        return CampaignResult(spec, cells, workers=1, scheduler="", elapsed=1.0)
    from puma_uncertainty.campaigns.runner import run_campaign

    return run_campaign(spec, workers=2, progress=False)


@pytest.mark.parametrize("small", [True, pytest.param(False, marks=pytest.mark.slow)], ids=["small", "full"])
def test_the_estimators_intervals_cover_on_the_pybullet_world(small):
    pytest.importorskip("pybullet")
    result = _campaign(COVERAGE, small)
    data = rows(result)
    assert {r["event"] for r in data} == {"sigma_c", "sigma_m"}
    assert all(r["agrees_3_sigma"] for r in data), data
    assert to_json(result)["family"]["passes"]
    if not small:
        assert result.spec.trials >= 200


@pytest.mark.parametrize("small", [True, pytest.param(False, marks=pytest.mark.slow)], ids=["small", "full"])
def test_the_velocity_profiles_succeed_as_predicted_on_the_pybullet_world(small):
    pytest.importorskip("pybullet")
    result = _campaign(SWEEP, small)
    data = rows(result)
    family = to_json(result)["family"]
    assert family["alpha"] == FAMILY_ALPHA and family["passes"], family
    assert all(r["agrees_3_sigma"] for r in data), data
    if not small:
        assert all(r["within_error"] for r in data), [(r["cell"], r["abs_error"]) for r in data]


def _free_motion_force(sim, sigma_m: float, speed: float, runs: int = 10) -> np.ndarray:
    """Per run: the largest |F_z| of the wrist readings over their rest value while the tool moves
    30 mm straight down at ``speed`` in free air (70 mm above the table)."""
    sim.set_parameters({"compliant": True, "sigma_m": sigma_m, "sigma_w0": 0.0, "guard_enabled": False})
    out = []
    for i in range(runs):
        t = sim.reset(1000 + i)
        sim.send_twist([0.0, 0.0, -speed], t + 0.1)
        sim.send_twist([0.0, 0.0, 0.0], t + 0.1 + 0.03 / speed)
        sim.set_paused(False)
        sim.advance_to(t + 0.1 + 0.03 / speed)
        sim.set_paused(True)
        fz = np.array([s.values[2] for s in sim.collected("wrist_wrench")])
        out.append(np.max(np.abs(fz[10:] - fz[:5].mean())))
    return np.array(out)


def test_large_control_noise_shakes_the_wrist_sensor_over_the_contact_threshold_in_free_air():
    """Where the velocity-profile model stops holding (docs/VALIDATION.md): puma_sim's wrist readings
    at the control ticks are sensor noise alone (sigma_force 0.1 N) in free motion up to sigma_m
    0.003 at the profiles' top speed, 0.25 m/s, but at sigma_m 0.01 they carry the tool's inertial
    transient of the noisy set-point (its jump per 4 ms period, sigma_m sqrt(v T) = 0.32 mm, is
    no longer taken up within the period), over the 2 N contact threshold: the guard trips in free
    air, which the model (contact only where the surface is) does not know."""
    pytest.importorskip("pybullet")
    from puma_uncertainty.campaigns.simulators import base_parameters
    from puma_uncertainty.protocols.velocity_profile import TrialProtocol
    from puma_uncertainty.transport.in_process import InProcessSim

    with InProcessSim(base_parameters()) as sim:
        sigma_force = float(sim.get_parameters(["sigma_force"])["sigma_force"])
        quiet = _free_motion_force(sim, 0.003, 0.25)
        shaken = _free_motion_force(sim, 0.01, 0.25)
    assert np.all(quiet < 5 * sigma_force), quiet
    assert np.median(shaken) > TrialProtocol().contact_threshold, shaken
