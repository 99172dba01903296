"""Velocity-profile plans of a sweep of requests that no shipped spec uses, as the planners answered
them at commit 8c1fb6d (before the faster evaluation and search): velocity_profile_reference.json.

Each request is a planning problem as the planner node builds it (``ros.velocity_profile_server.
planning_problem``: the obstacle sensed from the start, target force below f_max), drawn with a
fixed seed over distances, resolutions, limits, sigmas and five impact models (the calibrated one
of config/planner.yaml, two noisy ones, two noise-free), plus the node's own 1 m request.  Kept per
plan: Psi{S}, the upper bound, the winning family with its parameters (the profile is made again
from them: ``profile``) and checksums of the node speeds, which tie the made-again profile to the
answered one.  Made with the code of that commit:

    mkdir /tmp/vp_old && git archive 8c1fb6d puma_uncertainty | tar -x -C /tmp/vp_old
    PYTHONPATH=/tmp/vp_old ./dev exec python test/velocity_profile_reference.py --write
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from puma_uncertainty.velocity_profile.impact import ImpactModel
from puma_uncertainty.velocity_profile.model import ApproachModel
from puma_uncertainty.velocity_profile.optimiser import brake_profiles, lagrangian_profiles, plan_optimised
from puma_uncertainty.velocity_profile.planner import PlanningProblem, constant_velocity_profile, plan_step_by_step

FILE = Path(__file__).with_name("velocity_profile_reference.json")
IMPACTS = {"calibrated": (757.4, -0.07, 0.0, 38.8), "noisy": (520.0, 1.3, 0.6, 12.0),
           "flat_noise": (300.0, 0.5, 1.2, 0.0), "noise_free": (400.0, 0.0, 0.0, 0.0),
           "noise_free_offset": (650.0, 1.5, 0.0, 0.0)}
# The planner node's own request: 1 m at 1 mm, its limits and sigma_w0 (config/planner.yaml).
NODE_REQUEST = dict(impact="calibrated", distance=1.0, resolution=1e-3, tau_max=6.0, f_max=20.0, v_max=0.25,
                    a_max=1.0, sigma_w0=0.01, sigma_w=0.0, sigma_c=0.0, sigma_m=0.0)


def requests(n: int = 24, seed: int = 2024) -> list[dict]:
    rng = np.random.default_rng(seed)
    names = list(IMPACTS)
    out = [dict(NODE_REQUEST)]
    for k in range(n):
        out.append(dict(impact=names[k % len(names)], distance=float(rng.choice([0.07, 0.18, 0.42, 0.77, 1.35])),
                        resolution=float(rng.choice([5e-4, 1e-3, 2.5e-3, 4e-3])),
                        tau_max=float(rng.choice([1.1, 2.7, 3.8, 7.5])), f_max=float(rng.choice([11.0, 17.0, 26.0, 33.0])),
                        v_max=float(rng.choice([0.12, 0.25, 0.4])), a_max=float(rng.choice([0.6, 1.0, 1.7])),
                        sigma_w0=float(rng.choice([0.004, 0.013, 0.027])), sigma_w=float(rng.choice([0.0, 0.03])),
                        sigma_c=float(rng.choice([0.0, 3e-4, 2e-3])), sigma_m=float(rng.choice([0.0, 2e-3, 5e-3]))))
    return out


def problem(request: dict) -> PlanningProblem:
    r = request
    model = ApproachModel(r["distance"], sigma_w0=r["sigma_w0"], sigma_w=r["sigma_w"], sensed_distance=r["distance"],
                          sigma_c=r["sigma_c"], sigma_m=r["sigma_m"])
    return PlanningProblem(model, ImpactModel(*IMPACTS[r["impact"]]), tau_max=r["tau_max"], f_max=r["f_max"],
                           v_max=r["v_max"], a_max=r["a_max"], resolution=r["resolution"])


def profile(pb: PlanningProblem, family: str, params: list[float]) -> np.ndarray:
    """The node speeds of a plan of ``family`` with its search parameters (``ProfilePlan.extras``)."""
    if family == "brake":
        return brake_profiles(pb, params[0], params[1])
    if family == "lagrangian":
        return lagrangian_profiles(pb, params[0], params[1])
    return constant_velocity_profile(pb, params[0])


def checksums(v: np.ndarray) -> list[float]:
    s = np.arange(v.size) / v.size
    return [float(np.sum(v)), float(np.sum(v * s)), float(np.sum(v**2))]


def answer(request: dict) -> dict:
    pb = problem(request)
    opt = plan_optimised(pb)
    family = opt.extras["family"]
    params = [float(x) for x in opt.extras[family][1]]
    assert np.array_equal(profile(pb, family, params), opt.profile.v)
    sbs = plan_step_by_step(pb)
    return dict(request=request, success=opt.success, upper_bound=opt.upper_bound, family=family, params=params,
                checksums=checksums(opt.profile.v), step_by_step=sbs.success,
                step_by_step_checksums=checksums(sbs.profile.v))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--write", action="store_true", help=f"write {FILE.name}")
    args = parser.parse_args()
    import puma_uncertainty
    print("planning with", puma_uncertainty.__file__)
    rows = [answer(r) for r in requests()]
    for row in rows:
        print(row["request"]["impact"], row["request"]["distance"], row["request"]["resolution"], row["family"],
              f"{row['success']:.9f} {row['upper_bound']:.6f} {row['step_by_step']:.9f}")
    if args.write:
        FILE.write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
