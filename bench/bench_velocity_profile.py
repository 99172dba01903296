"""Planning time of a 1 m approach at 1 mm resolution: the optimiser vs the paper's step-by-step
rule; and the sweep of issue 15, which fails when a baseline beats the optimiser by > 1e-4.

Fair comparison: both planners solve the same problem; one untimed warm-up call each (imports,
caches, first-touch allocation); then ``repeats`` rounds, each timing one optimiser and one
step-by-step call back to back, so a change in the machine's load hits both alike.  Reported:
the median and the half-range (spread) of the wall times and of the process CPU times
(``time.process_time``: less sensitive to other processes on a shared machine); the ratio is
step-by-step over the optimiser, of the medians of the same run.

The planner node's own world: ``profile_calibrated_ms`` (goal < 50 ms) is the planning of the node's
1 m request at 1 mm with its parameters (config/planner.yaml: the calibrated, noisy impact model),
the median of as many calls as the comparison above after a warm-up (which fills the caches the
node keeps between requests: the bound's speed lines, the Lagrangian pointwise table).

Sweep (:mod:`puma_uncertainty.velocity_profile.sweep`, the calibrated impact model of
config/planner.yaml): every scenario's Psi{S} of the optimiser, its bound and the baselines;
``profile_sweep_shortfall`` is the largest amount a baseline beats the optimiser by, and an
AssertionError is raised when it exceeds SWEEP_TOLERANCE (tiny: two scenarios).
"""
from __future__ import annotations

import time
from collections.abc import Callable

from common import line, spread

from puma_uncertainty.paths import node_params_file, read_params_file
from puma_uncertainty.velocity_profile.impact import ImpactModel
from puma_uncertainty.velocity_profile.model import ApproachModel
from puma_uncertainty.velocity_profile.optimiser import plan_optimised
from puma_uncertainty.velocity_profile.planner import (PlanningProblem, ProfilePlan, best_constant_velocity,
                                                      plan_step_by_step)
from puma_uncertainty.velocity_profile.sweep import SCENARIOS, sweep

SWEEP_TOLERANCE = 1e-4


def problem(resolution: float) -> PlanningProblem:
    """The paper's setting: obstacle 1 m away, 4 cm position uncertainty, safe speed 5 cm/s."""
    model = ApproachModel(1.0, sigma_w0=0.02, sigma_w=0.05, sensed_distance=0.5, sigma_c=1e-3, sigma_m=1e-3)
    return PlanningProblem(model, ImpactModel(400.0, 2.0), tau_max=6.0, f_max=22.0, v_max=0.25, a_max=1.0,
                           resolution=resolution)


def _once(fn: Callable[[], ProfilePlan]) -> tuple[float, float, ProfilePlan]:
    """(wall s, CPU s, result) of one call."""
    wall, cpu = time.perf_counter(), time.process_time()
    out = fn()
    return time.perf_counter() - wall, time.process_time() - cpu, out


def run(tiny: bool = False) -> dict[str, float]:
    pb = problem(2e-2 if tiny else 1e-3)
    repeats = 2 if tiny else 15
    planners = {"opt": lambda: plan_optimised(pb), "sbs": lambda: plan_step_by_step(pb)}
    plans = {name: fn() for name, fn in planners.items()}   # warm-up, not timed
    wall: dict[str, list[float]] = {name: [] for name in planners}
    cpu: dict[str, list[float]] = {name: [] for name in planners}
    for _ in range(repeats):
        for name, fn in planners.items():
            w, c, _plan = _once(fn)
            wall[name].append(w)
            cpu[name].append(c)
    (opt_t, opt_sp), (sbs_t, sbs_sp) = spread(wall["opt"]), spread(wall["sbs"])
    (opt_c, opt_csp), (sbs_c, sbs_csp) = spread(cpu["opt"]), spread(cpu["sbs"])
    opt, sbs = plans["opt"], plans["sbs"]
    line("profile_ms", opt_t * 1e3, "ms", f"optimiser wall, {pb.steps} steps, median of {repeats}, "
         f"+- {opt_sp * 1e3:.2g} ms")
    line("profile_cpu_ms", opt_c * 1e3, "ms", f"optimiser CPU, +- {opt_csp * 1e3:.2g} ms")
    line("profile_step_by_step_ms", sbs_t * 1e3, "ms", f"paper's rule wall, +- {sbs_sp * 1e3:.2g} ms")
    line("profile_step_by_step_cpu_ms", sbs_c * 1e3, "ms", f"paper's rule CPU, +- {sbs_csp * 1e3:.2g} ms")
    line("profile_time_ratio_step_by_step_over_optimised", sbs_t / opt_t, "", "wall, same run, interleaved")
    line("profile_cpu_ratio_step_by_step_over_optimised", sbs_c / opt_c, "", "CPU, same run, interleaved")
    line("profile_psi_optimised", opt.success, "", f"upper bound {opt.upper_bound:.4f}")
    line("profile_psi_step_by_step", sbs.success)
    constant = best_constant_velocity(pb)
    line("profile_psi_best_constant", constant.success, "", f"at {constant.constant_velocity:.3g} m/s")
    # The planner node's own world: its parameters (the calibrated impact model), a 1 m request.
    node = service_problem(2e-2 if tiny else 1e-3)
    plan_optimised(node)   # warm-up, not timed (imports, the per-model caches)
    timed_node = [_once(lambda: plan_optimised(node)) for _ in range(repeats)]
    (node_t, node_sp), (node_c, node_csp) = spread([t[0] for t in timed_node]), spread([t[1] for t in timed_node])
    line("profile_calibrated_ms", node_t * 1e3, "ms", f"the planner node's 1 m request, {node.steps} steps, its "
         f"impact model {node.impact}, wall, median of {repeats}, +- {node_sp * 1e3:.2g} ms")
    line("profile_calibrated_cpu_ms", node_c * 1e3, "ms", f"the same, CPU, +- {node_csp * 1e3:.2g} ms")
    line("profile_calibrated_psi", timed_node[0][2].success, "", f"upper bound {timed_node[0][2].upper_bound:.4f}")
    shortfall = _sweep(SCENARIOS[:2] if tiny else SCENARIOS)
    return {"profile_sweep_shortfall": shortfall, "profile_calibrated_ms": node_t * 1e3,
            "profile_calibrated_cpu_ms": node_c * 1e3, "profile_calibrated_psi": timed_node[0][2].success,
            "profile_ms": opt_t * 1e3, "profile_cpu_ms": opt_c * 1e3, "profile_step_by_step_ms": sbs_t * 1e3,
            "profile_step_by_step_cpu_ms": sbs_c * 1e3, "profile_time_ratio_step_by_step_over_optimised": sbs_t / opt_t,
            "profile_cpu_ratio_step_by_step_over_optimised": sbs_c / opt_c, "profile_psi_optimised": opt.success,
            "profile_psi_step_by_step": sbs.success, "profile_psi_best_constant": constant.success}


def service_problem(resolution: float) -> PlanningProblem:
    """What the planner node plans for a 1 m request with its parameters (config/planner.yaml),
    sigma_c and sigma_m its own until an estimate arrives."""
    from puma_uncertainty.ros.velocity_profile_server import PARAMS, PREFIX, planning_problem

    values = {p.name: p.default for p in PARAMS} | read_params_file(node_params_file("planner"), "planner")
    values[PREFIX + "resolution"] = resolution
    return planning_problem(values, 1.0, values[PREFIX + "sigma_c"], values[PREFIX + "sigma_m"])


def calibrated_impact() -> ImpactModel:
    """The impact model of config/planner.yaml."""
    values = read_params_file(node_params_file("planner"), "planner")
    return ImpactModel(*(float(values["velocity_profile." + k])
                         for k in ("impact_gain", "impact_offset", "impact_noise", "impact_noise_slope")))


def _sweep(scenarios) -> float:
    impact = calibrated_impact()
    print(f"    sweep, {impact}: tau f_max sigma_w0 | optimised bound | step_by_step constant brake")
    rows = sweep(impact, scenarios)
    for r in rows:
        print(f"    {r.tau_max:3g} {r.f_max:3g} {r.sigma_w0:5g} | {r.optimised:.5f} {r.upper_bound:.4f} | "
              f"{r.step_by_step:.5f} {r.constant:.5f} {r.brake:.5f}")
    worst = max(r.shortfall for r in rows)
    line("profile_sweep_shortfall", worst, "", f"largest baseline - optimiser over {len(rows)} scenarios")
    bound_ok = all(r.upper_bound >= max(r.optimised, r.step_by_step, r.constant, r.brake) for r in rows)
    assert worst <= SWEEP_TOLERANCE and bound_ok, f"a baseline beats the optimiser by {worst:.3g} (or the bound fails)"
    return worst


if __name__ == "__main__":
    run()
