"""Planners: the optimiser vs constant speeds, brake profiles and the paper's step-by-step rule, its
upper bound against many feasible profiles, limits, degenerate cases, the map, the sweep of issue 15."""
import numpy as np
import pytest

from puma_uncertainty.paths import node_params_file, read_params_file
from puma_uncertainty.velocity_profile.impact import ImpactModel
from puma_uncertainty.velocity_profile.model import ApproachModel
from puma_uncertainty.velocity_profile.optimiser import brake_profiles, plan_optimised, project, upper_bound
from puma_uncertainty.velocity_profile.planner import (PlanningProblem, best_constant_velocity,
                                                       constant_velocity_profile, plan_step_by_step)
from puma_uncertainty.velocity_profile.events import success_probability
from puma_uncertainty.velocity_profile.sweep import best_brake_profile, scenario_problem
from puma_uncertainty.velocity_profile.success_map import parse_frame_id, success_map

IMPACT = ImpactModel(400.0, 2.0)
_YAML = read_params_file(node_params_file("planner"), "planner")
CALIBRATED = ImpactModel(*(float(_YAML["velocity_profile." + k])         # config/planner.yaml
                           for k in ("impact_gain", "impact_offset", "impact_noise", "impact_noise_slope")))


def paper_problem(**kw):
    """Far obstacle (1 m), position uncertain (4 cm), safe speed 5 cm/s, v_max 25 cm/s."""
    m = ApproachModel(1.0, sigma_w0=0.02, sigma_w=0.05, sensed_distance=0.5, sigma_c=1e-3, sigma_m=1e-3)
    args = dict(tau_max=6.0, f_max=22.0, v_max=0.25, a_max=1.0, resolution=1e-3)
    args.update(kw)
    return PlanningProblem(m, IMPACT, **args)


def check_limits(problem, plan):
    v = plan.profile.v
    assert v[0] == 0.0 and v[-1] == 0.0
    assert np.all(v <= problem.v_max * (1 + 1e-12))
    assert plan.profile.max_acceleration() <= problem.a_max * (1 + 1e-12)


def test_optimised_clearly_beats_constant_speed_when_far_and_uncertain():
    pb = paper_problem()
    dp = plan_optimised(pb)
    const = best_constant_velocity(pb)
    check_limits(pb, dp)
    assert dp.method == "optimised"
    assert dp.success > const.success + 0.5
    assert dp.reason == ""
    assert dp.upper_bound >= dp.success
    # Shape of Fig. 7: fast where the obstacle is unlikely, safe speed where it is expected.
    s, v = dp.profile.s, dp.profile.v
    assert v[np.searchsorted(s, 0.5)] == pytest.approx(pb.v_max)
    assert v[np.searchsorted(s, 1.0)] <= pb.v_safe + 1e-12


def test_optimised_not_worse_than_step_by_step():
    pb = paper_problem()
    dp, step = plan_optimised(pb), plan_step_by_step(pb)
    check_limits(pb, step)
    assert step.success > 0.5
    assert dp.success >= step.success - 1e-4
    assert dp.upper_bound >= step.success


@pytest.mark.parametrize("seed", range(6))
def test_never_worse_than_the_best_constant_speed(seed):
    rng = np.random.default_rng(seed)
    d = rng.uniform(0.05, 0.6)
    m = ApproachModel(d, sigma_w0=rng.uniform(0, 0.03), sigma_w=rng.uniform(0, 0.05), sensed_distance=d)
    impact = ImpactModel(rng.uniform(100, 600), rng.uniform(0, 3), rng.choice([0.0, 1.0]))
    pb = PlanningProblem(m, impact, tau_max=rng.uniform(0.5, 8), f_max=rng.uniform(8, 40),
                         v_max=0.25, a_max=rng.uniform(0.5, 2.0), resolution=2e-3)
    dp = plan_optimised(pb)
    const = best_constant_velocity(pb, candidates=512)
    check_limits(pb, dp)
    assert dp.success >= const.success - 1e-4
    assert const.success <= dp.upper_bound
    assert dp.success <= dp.upper_bound


@pytest.mark.parametrize("impact", [IMPACT, CALIBRATED], ids=["noise-free", "calibrated"])
@pytest.mark.parametrize("tau_max", [1.5, 3.0, 6.0])
def test_bound_holds_for_many_feasible_profiles(impact, tau_max):
    """Constant speeds, brake profiles and random feasible profiles (random targets projected on
    the limits), on the paper's problem and a short uncertain approach."""
    rng = np.random.default_rng(7)
    for pb in (paper_problem(tau_max=tau_max + 4.0, f_max=22.0 if impact is IMPACT else 20.0, resolution=2e-3),
               PlanningProblem(ApproachModel(0.1, sigma_w0=0.04, sensed_distance=0.1), impact, tau_max=tau_max,
                               f_max=20.0, resolution=1e-3)):
        bound = upper_bound(pb)
        n = pb.steps + 1
        knots = np.sort(rng.uniform(0.0, pb.steps * pb.resolution, (200, 6)), axis=1)
        speeds = pb.v_max * rng.uniform(0.0, 1.0, (200, 6)) ** rng.uniform(1.0, 3.0, (200, 1))   # mostly slow
        s = pb.resolution * np.arange(n)
        target = np.array([np.interp(s, k, sp) for k, sp in zip(knots, speeds)])
        candidates = [constant_velocity_profile(pb, np.linspace(0.005, pb.v_max, 64)),
                      brake_profiles(pb, rng.uniform(0.005, 0.08, 400), rng.uniform(0.0, 1.2, 400)),
                      project(pb, target)]
        best = max(float(np.max(success_probability(v, pb.resolution, pb.contact, pb.impact, pb.tau_max,
                                                    pb.f_max))) for v in candidates)
        plan = plan_optimised(pb)
        assert max(best, plan.success) <= bound, (best, plan.success, bound)
        assert plan.upper_bound == bound


def test_no_uncertainty_reaches_the_obstacle_at_the_largest_safe_speed():
    m = ApproachModel(0.6)
    pb = PlanningProblem(m, IMPACT, tau_max=5.0, f_max=22.0, v_max=0.25, a_max=1.0)
    dp = plan_optimised(pb)
    assert dp.success == pytest.approx(1.0)
    assert float(dp.profile.velocity_at(0.6)) == pytest.approx(pb.v_safe, rel=1e-9)
    # and gets there far sooner than cruising at the safe speed (which misses tau_max)
    assert dp.profile.time_at(0.6) < 0.5 * 0.6 / pb.v_safe
    assert best_constant_velocity(pb).success < 1e-3


def test_tau_max_too_short_says_why():
    pb = paper_problem(tau_max=1.0)
    dp = plan_optimised(pb)
    assert dp.success < 1e-3
    assert "tau_max" in dp.reason and "too short" in dp.reason
    step = plan_step_by_step(pb)
    assert step.success < 1e-3 and "tau_max" in step.reason


def test_no_safe_speed_says_why():
    pb = PlanningProblem(ApproachModel(0.3, sigma_w0=0.01), ImpactModel(400.0, 30.0), tau_max=5.0, f_max=20.0)
    dp = plan_optimised(pb)
    assert dp.success < 1e-3 and "no impact speed is safe" in dp.reason


@pytest.mark.parametrize("bad", [dict(tau_max=0.0), dict(f_max=-1.0), dict(resolution=float("nan")),
                                 dict(v_max=0.0)])
def test_bad_problem_raises(bad):
    with pytest.raises(ValueError):
        paper_problem(**bad)


def test_success_map_axes_and_plan_on_light_ground():
    pb = paper_problem()
    dp = plan_optimised(pb)
    sm = success_map(pb, dp, columns=120, rows=50)
    assert sm.values.shape == (50, 120)
    assert np.all((sm.values >= 0) & (sm.values <= 1))
    (s0, s1), (v0, v1) = parse_frame_id(sm.frame_id_text)
    assert (s0, v0) == (0.0, 0.0) and s1 == pytest.approx(dp.profile.length) and v1 == pytest.approx(pb.v_max)
    # At the end of the path the map holds what the plan collected.
    assert sm.values[:, -1].max() == pytest.approx(dp.success, abs=0.02)
    # Fig. 6's dark regions: at the nominal contact point, too slow or too fast fails.
    col = int(np.searchsorted(sm.positions, 0.96))
    fast = sm.values[-1, col]
    safe_row = int(np.searchsorted(sm.velocities, pb.v_safe)) - 1
    assert sm.values[safe_row, col] > fast + 0.1


def test_projection_respects_the_limits_exactly():
    pb = paper_problem(resolution=1e-3)
    rng = np.random.default_rng(3)
    v = project(pb, rng.uniform(0.0, 1.0, (20, pb.steps + 1)))
    h, a = pb.resolution, pb.a_max
    assert np.all(v[:, 0] == 0.0) and np.all(v[:, -1] == 0.0) and np.all(v <= pb.v_max)
    assert np.max(np.abs(np.diff(v**2, axis=1))) <= 2.0 * a * h * (1.0 + 1e-12)


# The scenarios of the sweep (issue 15) where a baseline comes closest to the optimiser; the
# whole sweep runs in bench/bench_velocity_profile.py.
@pytest.mark.parametrize("scenario", [(2.0, 15.0, 0.02), (2.0, 30.0, 0.04), (3.0, 15.0, 0.04), (6.0, 30.0, 0.04)])
def test_sweep_scenarios_no_baseline_beats_the_optimiser(scenario):
    pb = scenario_problem(*scenario, CALIBRATED)
    opt = plan_optimised(pb)
    check_limits(pb, opt)
    baselines = [plan_step_by_step(pb).success, best_constant_velocity(pb).success, best_brake_profile(pb)[0]]
    assert opt.success >= max(baselines) - 1e-4, (opt.success, baselines)
    assert opt.upper_bound >= max(baselines + [opt.success])


# --------------------------------------------------------------------------- the search's shortcuts

def _random_targets(pb, rng, n=60):
    knots = np.sort(rng.uniform(0.0, pb.steps * pb.resolution, (n, 6)), axis=1)
    speeds = pb.v_max * rng.uniform(0.0, 1.0, (n, 6)) ** rng.uniform(1.0, 3.0, (n, 1))
    s = pb.resolution * np.arange(pb.steps + 1)
    return np.array([np.interp(s, k, sp) for k, sp in zip(knots, speeds)])


@pytest.mark.parametrize("impact", [IMPACT, CALIBRATED], ids=["noise-free", "calibrated"])
def test_closed_form_profiles_are_the_projections(impact):
    """Brake and Lagrangian profiles are made without the projection's scans: the same to rounding."""
    from puma_uncertainty.velocity_profile.optimiser import _pointwise, lagrangian_profiles
    rng = np.random.default_rng(11)
    for pb in (paper_problem(resolution=2e-3), PlanningProblem(ApproachModel(0.1, sigma_w0=0.004, sensed_distance=0.1),
                                                               impact, tau_max=2.0, f_max=20.0, a_max=1.7)):
        s = pb.resolution * np.arange(pb.steps + 1)
        w, x = rng.uniform(0.0, pb.v_max, 300), rng.uniform(-0.1, 1.2 * s[-1], 300)
        target = np.sqrt(w[:, None] ** 2 + 2.0 * pb.a_max * np.clip(x[:, None] - s, 0.0, None))
        np.testing.assert_allclose(brake_profiles(pb, w, x), project(pb, target), rtol=0, atol=1e-12)
        pw = _pointwise(pb.impact, pb.f_max, pb.v_max)
        p_peak = float(pb.contact.pdf(pb.contact.mean))
        lam = p_peak * pb.v_max * np.exp(rng.uniform(-19.0, 3.0, 300))
        shift = pb.contact.std * rng.uniform(-3.0, 3.0, 300)
        c = lam[:, None] / np.maximum(pb.contact.pdf(s + shift[:, None]), 1e-300)
        np.testing.assert_allclose(lagrangian_profiles(pb, lam, shift), project(pb, pw.speeds(c)), rtol=0, atol=1e-12)


@pytest.mark.parametrize("impact", [IMPACT, CALIBRATED], ids=["noise-free", "calibrated"])
def test_windows_from_a_later_start_and_their_bounds(impact):
    """The search evaluates profiles by their windows, made from where the brake profiles leave
    the fastest profile; the grid's points by bounds first: the windows are the full profiles'
    and the bounds hold Psi{S}."""
    from puma_uncertainty.velocity_profile.events import window_bounds, window_nodes, window_success
    from puma_uncertainty.velocity_profile.optimiser import _brake_start, _envelope
    rng = np.random.default_rng(12)
    pb = PlanningProblem(ApproachModel(0.5, sigma_w0=0.01, sensed_distance=0.5), impact, tau_max=6.0, f_max=20.0)
    s = pb.resolution * np.arange(pb.steps + 1)
    w, x = rng.uniform(0.005, pb.v_max, 200), pb.resolution * np.round(rng.uniform(0.3, s[-1], 200) / pb.resolution)
    full = brake_profiles(pb, w, x)
    start = _brake_start(pb, w, x)
    assert 0 < start
    np.testing.assert_array_equal(full[:, :start], np.broadcast_to(np.sqrt(_envelope(pb)[0][:start]), (200, start)))
    speeds, times = window_nodes(full, pb.resolution, pb.contact)
    later = window_nodes(brake_profiles(pb, w, x, start), pb.resolution, pb.contact, start, _envelope(pb)[1][start])
    np.testing.assert_array_equal(later[0], speeds)
    np.testing.assert_allclose(later[1], times, rtol=1e-14)
    args = (pb.resolution, pb.steps, pb.contact, pb.impact, pb.tau_max, pb.f_max)
    for v, some in ((full, True), (project(pb, _random_targets(pb, rng)), False)):
        speeds, times = window_nodes(v, pb.resolution, pb.contact)
        psi = window_success(speeds, times, *args)
        np.testing.assert_allclose(psi, success_probability(v, pb.resolution, pb.contact, pb.impact, pb.tau_max,
                                                            pb.f_max), rtol=0, atol=1e-15)
        low, high = window_bounds(speeds, times, *args)
        assert np.all(low <= psi) and np.all(psi <= high)
        if impact is CALIBRATED and some:
            assert np.max(high - low) > 1e-4   # bounds, not the value (a cell braking through G's transition)
