"""Campaign trials per second on 2 local Dask workers against 1, for the velocity profile and peg-in-hole.

Both clusters (1 and 2 single-threaded worker processes on 127.0.0.1) are started first and warmed
up (one untimed campaign imports the modules in every worker); then ``repeats`` rounds, each
timing the same campaign on 1 worker and on 2 back to back (in alternating order), so a change in
the machine's load hits both alike.  A campaign's time includes its plans (one task per cell) and
every trial; the speedup is the median over the rounds of each round's ratio of trials per second.
Both give the same numbers (the tests check it); here only the time is measured.  On a machine
that others load, the wall-time speedup falls short of the work's split: ``cpu_speedup`` is the
busiest worker's CPU time on 1 worker over that on 2 (the speedup on an otherwise idle machine,
scheduling aside).
"""
from __future__ import annotations

import time

from common import line, spread

from puma_uncertainty.campaigns.runner import connect, run_campaign
from puma_uncertainty.campaigns.spec import parse_spec

# core-level velocity-profile trials (~1 ms each) and 2-D peg-in-hole trials (~4 ms each)
CAMPAIGNS = {
    "vp": {"experiment": "velocity_profile", "seed": 1, "settings": {"sigma_m": 1e-3},
           "grid": {"tau_max": [4.0, 5.0, 6.0], "f_max": [8.0, 12.0], "planner": ["optimised", "constant"]}},
    "peg": {"experiment": "peg_in_hole", "seed": 1, "settings": {"n_predict": 20_000, "n_samples": 2000},
            "grid": {"geometry": ["notch", "pocket"], "plan": ["optimised", "straight"]}},
}
SIZES = {"vp": (600, 150), "peg": (1000, 125)}     # trials per cell, chunk
TINY = {"vp": (8, 4), "peg": (4, 2)}


def run(tiny: bool = False) -> dict[str, float]:
    repeats = 1 if tiny else 6
    out: dict[str, float] = {}
    with connect(workers=1) as one, connect(workers=2) as two:
        for name, data in CAMPAIGNS.items():
            trials, chunk = (TINY if tiny else SIZES)[name]
            spec = parse_spec({**data, "trials": trials, "chunk": chunk})
            warm = parse_spec({**data, "trials": 2, "chunk": 1})
            for client in (one, two):
                run_campaign(warm, client, progress=False)
            rates: dict[int, list[float]] = {1: [], 2: []}
            busiest: dict[int, list[float]] = {1: [], 2: []}   # CPU s of the busiest worker per run
            for r in range(repeats):
                order = ((1, one), (2, two)) if r % 2 == 0 else ((2, two), (1, one))
                for workers, client in order:
                    before = client.run(time.process_time)
                    rates[workers].append(run_campaign(spec, client, progress=False).trials_per_second)
                    after = client.run(time.process_time)
                    busiest[workers].append(max(after[w] - before[w] for w in after))
            (r1, s1), (r2, s2) = spread(rates[1]), spread(rates[2])
            ratio, ratio_spread = spread([b / a for a, b in zip(rates[1], rates[2])])
            note = f"{len(spec.cells)} cells x {trials} trials, chunks of {chunk}, median of {repeats}"
            line(f"campaign_{name}_trials_per_s_1_worker", r1, "trials/s", f"+- {s1:.3g}; {note}")
            line(f"campaign_{name}_trials_per_s_2_workers", r2, "trials/s", f"+- {s2:.3g}")
            line(f"campaign_{name}_speedup", ratio, "x", f"+- {ratio_spread:.2g}; 2 workers over 1, paired rounds")
            # the speedup the split of the work allows, whatever else loads the machine
            cpu_ratio = spread(busiest[1])[0] / spread(busiest[2])[0]
            line(f"campaign_{name}_cpu_speedup", cpu_ratio, "x", "busiest worker's CPU s, 1 worker over 2")
            out.update({f"campaign_{name}_trials_per_s_1_worker": r1, f"campaign_{name}_trials_per_s_2_workers": r2,
                        f"campaign_{name}_speedup": ratio, f"campaign_{name}_cpu_speedup": cpu_ratio})
    return out


if __name__ == "__main__":
    import sys

    run(tiny="--tiny" in sys.argv)
