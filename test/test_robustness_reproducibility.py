"""Reproducibility (issue 9): ``puma-uncertainty run`` twice with the same seed gives the same numbers.

Two runs of the whole suite at tiny sizes (3 lines, 1 velocity-profile trial per planner through
ROS and 3 in process, 2 peg-in-hole 2-D trials and 1 in process per plan, no puma_sim peg trials,
as fast as possible) with one seed, at the same time in two ROS domains, the in-process trials on
1 Dask worker in the first and on 2 in the second; compared:

* results.json: every experiment's status, headline, results and figures, and the options,
  exactly (floats included);
* report.md up to its "Software" section, with the wall times, the creation time and the results
  directory masked.

Left out on purpose, and why: wall times (any key with "wall", a step's ``timing``: its wall-clock
figures and absolute simulation times, and the report's "Timing" tables) and timestamps; the software, environment (ROS domain,
host) and bag sections (how many messages a recorder stores depends on how long the processes
ran, not on the seed); log and result paths.
"""
from __future__ import annotations

import json
import os
import re
import shutil
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from ros_helpers import domain, run_command

pytestmark = pytest.mark.ros  # starts ROS 2 nodes

SEED = 11
TINY = ["--directions", "3", "--places", "1", "--runs", "1", "--velocity-profile-trials", "1",
        "--peg-in-hole-trials", "2", "--peg-in-hole-sim-trials", "0", "--peg-in-hole-samples", "20",
        "--velocity-profile-in-process-trials", "3", "--peg-in-hole-in-process-trials", "1", "--no-progress",
        "--sims", "1",   # one control simulator: test_suite_end_to_end shows 1 and 2 give the same
        # 3 lines give 3 displacements per circle: let the estimator fit with them
        "-p", "uncertainty_estimator:min_samples=2",
        # small peg-in-hole plans (the suite plans as the planner node does): seconds, not tens
        "-p", "planner:peg_in_hole.n_samples=500", "-p", "planner:peg_in_hole.executed_samples=200",
        "-p", "planner:peg_in_hole.n_grid=24"]
IGNORED_KEYS = {"created_utc", "wall_time_s", "wall_window_ns", "environment", "software", "command", "bag",
                "log", "logs", "params_file", "state_file",
                # a step's wall-clock figures and bookkeeping (absolute simulation times), not results
                "timing"}


TIMEOUT = 360.0   # [s] per run, the two sharing the machine


def run_suite(out: Path, ros_domain: int, workers: int) -> tuple[dict, str]:
    cmd = [sys.executable, "-m", "puma_uncertainty.cli", "run", "--out", str(out), "--seed", str(SEED), *TINY,
           "--workers", str(workers)]
    done = run_command(cmd, TIMEOUT, env={**os.environ, "ROS_DOMAIN_ID": str(ros_domain)})
    if done.returncode is None:
        pytest.fail(f"puma-uncertainty run did not finish within {TIMEOUT:.0f} s:\n{done.output[-3000:]}")
    final = out if out.is_dir() else out.with_name(out.name + ".incomplete")
    assert (final / "results.json").is_file(), f"no results.json (exit {done.returncode}):\n{done.output[-3000:]}"
    return json.loads((final / "results.json").read_text()), (final / "report.md").read_text()


def comparable(data):
    if isinstance(data, dict):  # and any "... (wall)" / "wall ..." figure: wall-clock, not seeded
        return {k: comparable(v) for k, v in data.items() if k not in IGNORED_KEYS and "wall" not in k}
    if isinstance(data, list):
        return [comparable(v) for v in data]
    return data


def differences(a, b, path="") -> list[str]:
    if type(a) is not type(b):
        return [f"{path}: {a!r} vs {b!r}"]
    if isinstance(a, dict):
        return [d for k in sorted(set(a) | set(b)) for d in differences(a.get(k), b.get(k), f"{path}.{k}")]
    if isinstance(a, list):
        out = [f"{path}: {len(a)} vs {len(b)} items"] if len(a) != len(b) else []
        return out + [d for i, (x, y) in enumerate(zip(a, b)) for d in differences(x, y, f"{path}[{i}]")]
    return [] if a == b else [f"{path}: {a!r} vs {b!r}"]


def report_numbers(text: str) -> list[str]:
    """report.md up to "## Software"; wall times, the creation line and the run's directory masked."""
    text = text.split("\n## Software", 1)[0]
    lines = []
    section = ""
    timing = False
    for line in text.splitlines():
        if line.startswith("## "):
            section = line
        if line.startswith("### "):
            timing = line.startswith("### Timing")
        if timing:  # wall-clock figures and bookkeeping, not results
            continue
        if line.startswith("Created ") or re.match(r"^\| `[^`]*wall[^`]*` \|", line):  # wall-clock figures
            continue
        if line.startswith("| `workers` |"):   # 1 and 2 by design (the numbers must not differ)
            continue
        line = re.sub(r"wall time [0-9.]+ s", "wall time <t> s", line)
        line = re.sub(r"/[^\s`|]*\.partial-\d+", "<results>", line)  # the run's working directory
        if section == "## Summary" and line.startswith("|") and not line.startswith("|---"):
            cells = line.split("|")
            if len(cells) > 3:
                cells[3] = " <t> "
            line = "|".join(cells)
        lines.append(line)
    return lines


def test_same_seed_same_numbers(tmp_path):
    if shutil.which("puma-uncertainty") is None and not Path(sys.executable).with_name("puma-uncertainty").exists():
        pytest.skip("the CLI is not installed")
    # two spare domains of this test worker's, so that the runs do not meet
    with ThreadPoolExecutor(max_workers=2) as pool:
        runs = [pool.submit(run_suite, tmp_path / name, domain(k + 1), k + 1)
                for k, name in enumerate(("first", "second"))]
        (first, report_1), (second, report_2) = (run.result() for run in runs)
    assert first["options"]["seed"] == SEED
    assert (first["options"]["workers"], second["options"]["workers"]) == (1, 2)
    for data in (first, second):   # the one option that differs, by design
        del data["options"]["workers"]
    for name, entry in first["experiments"].items():
        assert entry.get("status") in ("ok", "failed"), f"{name}: {entry.get('status')}"
    diff = differences(comparable(first), comparable(second))
    assert not diff, "results.json differs between two runs with the same seed:\n" + "\n".join(diff[:40])
    a, b = report_numbers(report_1), report_numbers(report_2)
    lines = [f"- {x}\n+ {y}" for x, y in zip(a, b) if x != y]
    assert len(a) == len(b) and not lines, "report.md differs:\n" + "\n".join(lines[:20])
    # the cross-check: the estimate recomputed from the bag (per simulator namespace, merged) is the live one
    for data in (first, second):
        control = data["experiments"]["control"]["results"]
        offline = control.get("offline_from_bag")
        assert offline, f"no estimate from the bag: {control.get('details', {}).get('offline from bag')}"
        for key in ("sigma_c", "sigma_m"):
            assert offline[key] == control[key]["estimate"], (key, offline, control[key])
        assert offline["n_poses"] == control["details"]["n_poses"]
    failed = {n: e.get("error") for n, e in first["experiments"].items() if e.get("status") != "ok"}
    assert not failed, f"experiments failed (the same way twice): {failed}"
