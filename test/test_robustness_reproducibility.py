"""Reproducibility (issue 9): ``puma-uncertainty run`` twice with the same seed gives the same numbers.

Two runs of the whole suite at tiny sizes (6 lines: 3 directions at 2 places, 1 velocity-profile
trial per planner through ROS and 3 in process, 2 peg-in-hole 2-D trials and 1 in process per plan,
no puma_sim peg trials, as fast as possible) with one seed, at the same time in two ROS domains:
the first on 1 control simulator and 1 Dask worker, the second on 2 of each (issue 10: the stars
spread over sim_0 and sim_1, per-star seeds, one merged estimate); compared:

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

import difflib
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
TINY = ["--directions", "3", "--places", "2", "--runs", "1", "--velocity-profile-trials", "1",
        "--peg-in-hole-trials", "2", "--peg-in-hole-sim-trials", "0", "--peg-in-hole-samples", "20",
        "--velocity-profile-in-process-trials", "3", "--peg-in-hole-in-process-trials", "1", "--no-progress",
        # 3 lines give 3 displacements per circle: let the estimator fit with them
        "-p", "uncertainty_estimator:min_samples=2",
        # small peg-in-hole plans (the suite plans as the planner node does): seconds, not tens
        "-p", "planner:peg_in_hole.n_samples=500", "-p", "planner:peg_in_hole.executed_samples=200",
        "-p", "planner:peg_in_hole.n_grid=24"]
IGNORED_KEYS = {"created_utc", "wall_time_s", "wall_window_ns", "environment", "software", "command", "bag",
                "log", "logs", "params_file", "state_file",
                "nodes",   # the node processes: sim_1/puma_sim in the second run only (checked there)
                # a step's wall-clock figures and bookkeeping (absolute simulation times), not results
                "timing"}


SIMULATORS = re.compile(r"on \d simulators?")   # 1 and 2 by design, in the headline and the report
TIMEOUT = 360.0   # [s] per run, the two sharing the machine


def run_suite(out: Path, ros_domain: int, n: int) -> tuple[dict, str]:
    """The suite on ``n`` control simulators and ``n`` Dask workers."""
    cmd = [sys.executable, "-m", "puma_uncertainty.cli", "run", "--out", str(out), "--seed", str(SEED), *TINY,
           "--workers", str(n), "--sims", str(n)]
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
            # wall-clock figures and bookkeeping, not results; the second simulator's nodes (second run only)
            timing = line.startswith(("### Timing", "### Node `sim_1/"))
        if timing:
            continue
        if line.startswith("Created ") or re.match(r"^\| `[^`]*wall[^`]*` \|", line):  # wall-clock figures
            continue
        if line.startswith(("| `workers` |", "| `sims` |")):   # 1 and 2 by design (the numbers must not differ)
            continue
        line = re.sub(r"wall time [0-9.]+ s", "wall time <t> s", line)
        line = SIMULATORS.sub("on <n> simulators", line)
        if re.match(r"^\| `?simulators`? \|", line):
            continue
        line = re.sub(r"/[^\s`|]*\.partial-\d+", "<results>", line)  # the run's working directory
        if section == "## Summary" and line.startswith("|") and not line.startswith("|---"):
            cells = line.split("|")
            if len(cells) > 3:
                cells[3] = " <t> "
            line = "|".join(cells)
        lines.append(line)
    while lines and not lines[-1]:   # the blank line a skipped last section leaves
        lines.pop()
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
    for k, data in enumerate((first, second), start=1):   # the options that differ, by design
        assert (data["options"].pop("workers"), data["options"].pop("sims")) == (k, k)
        control = data["experiments"]["control"]
        assert control["status"] == "ok", control.get("error")
        # every simulator ran a star
        assert {s["namespace"] for s in control["results"]["timing"]["segments"]} == {f"sim_{i}" for i in range(k)}
        assert {f"sim_{i}/puma_sim" for i in range(k)} <= set(data["nodes"])
        assert control["results"]["details"]["poses missing"] == 0
        assert control["results"]["details"].pop("simulators") == k
        control["headline"] = SIMULATORS.sub("on <n> simulators", control["headline"])
    for name, entry in first["experiments"].items():
        assert entry.get("status") in ("ok", "failed"), f"{name}: {entry.get('status')}"
    diff = differences(comparable(first), comparable(second))
    assert not diff, "results.json differs between two runs with the same seed:\n" + "\n".join(diff[:40])
    a, b = report_numbers(report_1), report_numbers(report_2)
    assert a == b, "report.md differs:\n" + "\n".join(list(difflib.unified_diff(a, b, lineterm="", n=1))[:40])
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
