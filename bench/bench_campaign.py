"""Campaign trials per second on N local Dask workers (the cores this process may use) against 1, against
the same trials through ROS, and what an in-process pybullet trial costs over its physics.

Two kinds of campaign: the fast models (core-level velocity-profile trials, ~1 ms each, and 2-D
peg-in-hole trials, ~4 ms each) and the pybullet validation (the ROS path's protocols on puma_sim
in each worker's process).  Both clusters (1 and N single-threaded worker processes on 127.0.0.1)
are started first and warmed up (one untimed campaign imports the modules in every worker and
builds its simulators); then ``repeats`` rounds, each timing the same campaign on 1 worker and on
N back to back (in alternating order), so a change in the machine's load hits both alike.  A
campaign's time includes its plans (one task per cell) and every trial; the speedup is the median
over the rounds of each round's ratio of trials per second, ``speedup_per_worker`` that over N.
On a machine that others load, the wall-time speedup falls short of the work's split:
``cpu_speedup`` is the busiest worker's CPU time on 1 worker over that on N (the speedup on an
otherwise idle machine, scheduling aside).

Through ROS (pybullet campaigns only): every trial of the campaign run again through puma_sim over
ROS (:func:`~puma_uncertainty.campaigns.ros_check.ros_check`, one node, the trials alone timed: the
node's start is left out), in the same run; ``over_ros`` is the N-worker campaign's trials per
second over that, and ``ros_matched`` the fraction of trials whose outcomes were the same.

``campaign_<experiment>_overhead``: the main job's plans' pybullet trials in this process (the
campaign adapters' trials, early stopping on), their thread CPU time over the thread CPU time of
their own ``stepSimulation`` calls (the physics), both measured in the same trials.
"""
from __future__ import annotations

import time
from typing import Any

import numpy as np
import pybullet
from common import line, spread

from puma_uncertainty.campaigns import peg_in_hole, velocity_profile
from puma_uncertainty.campaigns.ros_check import ros_check
from puma_uncertainty.campaigns.runner import CampaignResult, connect, run_campaign
from puma_uncertainty.campaigns.spec import CampaignSpec, parse_spec
from puma_uncertainty.machine import usable_cores

CAMPAIGNS = {
    "vp": {"experiment": "velocity_profile", "seed": 1, "settings": {"sigma_m": 1e-3},
           "grid": {"tau_max": [4.0, 5.0, 6.0], "f_max": [8.0, 12.0], "planner": ["optimised", "constant"]}},
    "peg": {"experiment": "peg_in_hole", "seed": 1, "settings": {"n_predict": 20_000, "n_samples": 2000},
            "grid": {"geometry": ["notch", "pocket"], "plan": ["optimised", "straight"]}},
    "vp_pybullet": {"experiment": "velocity_profile", "seed": 1,
                    "settings": {"simulator": "pybullet", "sigma_m": 1e-3, "tau_max": 1.5, "f_max": 14.0,
                                 "hold_time": 0.1},
                    "grid": {"planner": ["optimised", "step_by_step"]}},
    "peg_pybullet": {"experiment": "peg_in_hole", "seed": 1,
                     "settings": {"simulator": "pybullet", "n_predict": 20_000, "n_samples": 2000},
                     "grid": {"plan": ["optimised", "straight"]}},
}
# enough trials per cell that they, not its plan (one task of up to seconds before them), set the time
SIZES = {"vp": (2000, 250), "peg": (1000, 125), "vp_pybullet": (40, 5), "peg_pybullet": (64, 4)}  # per cell, chunk
TINY = {"vp": (8, 4), "peg": (4, 2), "vp_pybullet": (2, 1), "peg_pybullet": (2, 1)}
ROS_NAMES = {"vp_pybullet": "vp", "peg_pybullet": "peg"}   # the keys of the ROS rows


# the main job's plans (its settings: suite/steps/velocity_profile.SETTING, the estimate's sigma_m; the notch
# at 0.08 m per plan unit), their pybullet trials in this process
OVERHEAD_CELLS = {
    "velocity_profile": (velocity_profile, {"simulator": "pybullet", "tau_max": 2.0, "f_max": 14.0, "sigma_m": 3.05e-3,
                                            "sigma_w0": 0.01}, "planner", ["optimised", "step_by_step", "constant"]),
    "peg_in_hole": (peg_in_hole, {"simulator": "pybullet", "plane_scale": 0.08, "n_predict": 2000, "n_samples": 2000},
                    "plan", ["optimised", "executed", "straight"]),
}


def _overhead(experiment: str, trials: int) -> tuple[float, float]:
    """(trial thread CPU over its stepSimulation thread CPU, ms of physics per trial) of the main
    job's plans' in-process trials."""
    adapter, settings, axis, plans = OVERHEAD_CELLS[experiment]
    physics = [0.0]
    step = pybullet.stepSimulation

    def timed_step(*args: Any, **kwargs: Any) -> Any:
        start = time.thread_time()
        try:
            return step(*args, **kwargs)
        finally:
            physics[0] += time.thread_time() - start

    total = stepping = 0.0
    pybullet.stepSimulation = timed_step   # the simulation looks it up at every step() call
    try:
        for plan in plans:
            cell = {**adapter.EXPERIMENT.defaults, **settings, axis: plan}
            prepared = adapter.EXPERIMENT.prepare(cell)
            seeds = [np.random.SeedSequence(7, spawn_key=(i,)) for i in range(trials + 1)]
            adapter.EXPERIMENT.trials(cell, prepared, seeds[:1])   # builds the worker's simulator
            before, start = physics[0], time.thread_time()
            adapter.EXPERIMENT.trials(cell, prepared, seeds[1:])
            total += time.thread_time() - start
            stepping += physics[0] - before
    finally:
        pybullet.stepSimulation = step
    return total / stepping, 1e3 * stepping / (trials * len(plans))


def _paired(spec: CampaignSpec, clients: dict[int, Any], repeats: int
            ) -> tuple[dict[int, list[float]], dict[int, list[float]], CampaignResult]:
    """Trials/s and the busiest worker's CPU s per run on 1 and N workers, paired rounds; the last result."""
    n = max(clients)
    rates: dict[int, list[float]] = {1: [], n: []}
    busiest: dict[int, list[float]] = {1: [], n: []}
    result = None
    for r in range(repeats):
        for workers in ((1, n) if r % 2 == 0 else (n, 1)):
            client = clients[workers]
            before = client.run(time.process_time)
            result = run_campaign(spec, client, progress=False)
            rates[workers].append(result.trials_per_second)
            after = client.run(time.process_time)
            busiest[workers].append(max(after[w] - before[w] for w in after))
    return rates, busiest, result


def run(tiny: bool = False) -> dict[str, float]:
    repeats = 1 if tiny else 2
    out: dict[str, float] = {}

    def put(key: str, value: float, unit: str, note: str = "") -> None:
        line(key, value, unit, note)
        out[key] = value

    for experiment in OVERHEAD_CELLS:
        ratio, per_trial = _overhead(experiment, 2 if tiny else 20)
        put(f"campaign_{experiment}_overhead", ratio, "x",
            f"in-process trial CPU over its stepSimulation CPU; {per_trial:.0f} ms of physics per trial")
    n = usable_cores()
    put("campaign_workers", n, "", "the cores this process may use")
    with connect(workers=1) as one, connect(workers=n) as many:
        for name, data in CAMPAIGNS.items():
            trials, chunk = (TINY if tiny else SIZES)[name]
            spec = parse_spec({**data, "trials": trials, "chunk": chunk})
            warm = parse_spec({**data, "trials": 2, "chunk": 1})
            for client in (one, many):
                run_campaign(warm, client, progress=False)
            rounds = repeats if name in ROS_NAMES else 3 * repeats
            rates, busiest, result = _paired(spec, {1: one, n: many}, rounds)
            (r1, s1), (r2, s2) = spread(rates[1]), spread(rates[n])
            ratio, ratio_spread = spread([b / a for a, b in zip(rates[1], rates[n])])
            note = f"{len(spec.cells)} cells x {trials} trials, chunks of {chunk}, median of {rounds}"
            put(f"campaign_{name}_trials_per_s_1_worker", r1, "trials/s", f"+- {s1:.3g}; {note}")
            put(f"campaign_{name}_trials_per_s_n_workers", r2, "trials/s", f"+- {s2:.3g}; {n} workers")
            put(f"campaign_{name}_speedup", ratio, "x", f"+- {ratio_spread:.2g}; {n} workers over 1, paired rounds")
            put(f"campaign_{name}_speedup_per_worker", ratio / n, "", f"the speedup over {n} workers")
            # the speedup the split of the work allows, whatever else loads the machine
            put(f"campaign_{name}_cpu_speedup", spread(busiest[1])[0] / spread(busiest[n])[0], "x",
                f"busiest worker's CPU s, 1 worker over {n}")
            if name in ROS_NAMES:
                key = f"campaign_{ROS_NAMES[name]}"
                checked = ros_check(result, trials)
                put(f"{key}_ros_trials_per_s", checked["trials per second"], "trials/s",
                    f"the same {checked['checked']} trials through puma_sim over ROS")
                put(f"{key}_over_ros", r2 / checked["trials per second"], "x", f"{n} workers over ROS")
                put(f"{key}_ros_matched", checked["matched"] / checked["checked"], "",
                    "fraction of trials with the same outcomes through ROS")
    return out


if __name__ == "__main__":
    import sys

    run(tiny="--tiny" in sys.argv)
