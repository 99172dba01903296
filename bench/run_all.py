"""Run every benchmark module of bench/ and write bench/results.json (a flat JSON object).

Each module ``bench_<name>.py`` has ``run(tiny: bool) -> dict[str, float]``: it prints its own
lines (bench/common.line) and returns its figures. Speed is only claimed as ratios measured
against a baseline in the same run; absolute times are printed for reference.
"""
from __future__ import annotations

import argparse
import importlib
import json
import math
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

BENCHES = ["sim", "peg_in_hole", "velocity_profile", "topics", "recorder", "suite", "estimate", "campaign"]
# key: (comparison, goal, what)
GOALS = {
    "sim_ratio": (">=", 0.7, "puma_sim steps/s with publishing over bare pybullet"),
    "sim_real_time_factor": (">=", 10.0, "simulated s per wall s at 1 kHz, fast mode"),
    "peg_speedup": (">=", 100.0, "eq. 13 time / sampling time at equal standard error"),
    "peg_ms_at_1e4": ("<", 5.0, "one direction decision at 10^4 samples [ms]"),
    "profile_ms": ("<", 50.0, "1 m approach at 1 mm resolution [ms]"),
    "profile_calibrated_ms": ("<", 50.0, "the planner node's 1 m request at 1 mm, its calibrated impact model [ms]"),
    "joint_states_received_fraction": (">=", 0.99, "1 kHz joint_states received by another process"),
    "recorder_tf_cpu_ratio": ("<", 1.1, "recorder CPU with its /tf (50 Hz) over without, 1 kHz joint states"),
    "suite_s": ("<=", 240.0, "puma-uncertainty run, default sizes [s]"),
    "campaign_vp_speedup_per_worker": (">=", 0.9, "campaign trials/s, N Dask workers over 1, over N (velocity profile)"),
    "campaign_peg_speedup_per_worker": (">=", 0.9, "campaign trials/s, N Dask workers over 1, over N (peg-in-hole)"),
    "campaign_vp_pybullet_speedup_per_worker": (">=", 0.9, "pybullet campaign trials/s, N workers over 1, over N (vp)"),
    "campaign_peg_pybullet_speedup_per_worker": (">=", 0.9, "pybullet campaign trials/s, N workers over 1, over N (peg)"),
    "campaign_velocity_profile_overhead": ("<=", 1.3, "in-process velocity-profile trial CPU over its physics"),
    "campaign_peg_in_hole_overhead": ("<=", 1.3, "in-process peg-in-hole trial CPU over its physics"),
    "campaign_vp_over_ros": (">=", 4.0, "pybullet campaign trials/s on N workers over the same trials through ROS (vp)"),
    "campaign_peg_over_ros": (">=", 4.0, "pybullet campaign trials/s on N workers over the same trials through ROS (peg)"),
    "estimate_read_ratio": ("<", 2.0, "offline estimate / reading and deserializing the bag's two topics"),
    "profile_sweep_shortfall": ("<", 1e-4, "largest Psi{S} a baseline has over the optimiser, 36-scenario sweep"),
}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--tiny", action="store_true", help="tiny sizes: check that every benchmark runs")
    parser.add_argument("--only", default="", help=f"comma-separated subset of {','.join(BENCHES)}")
    parser.add_argument("--out", type=Path, default=HERE / "results.json", help="where to write the JSON")
    args = parser.parse_args(argv)
    chosen = [b.strip() for b in args.only.split(",") if b.strip()] or BENCHES
    unknown = sorted(set(chosen) - set(BENCHES))
    if unknown:
        parser.error(f"unknown benchmark(s): {', '.join(unknown)}")
    results: dict[str, float] = {}
    for name in chosen:
        print(f"--- {name}", flush=True)
        start = time.perf_counter()
        results.update(importlib.import_module(f"bench_{name}").run(tiny=args.tiny))
        print(f"    ({time.perf_counter() - start:.1f} s)", flush=True)
    args.out.write_text(json.dumps(results, indent=2, sort_keys=True) + "\n")
    print("--- summary" + (" (tiny sizes: goals not meaningful)" if args.tiny else ""))
    for key, (op, goal, what) in GOALS.items():
        if key not in results:
            continue
        value = results[key]
        met = math.isfinite(value) and {">=": value >= goal, "<": value < goal, "<=": value <= goal}[op]
        print(f"{key:34s} {value:10.4g}  goal {op} {goal:<6g} {'met' if met else 'MISSED'}  {what}")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
