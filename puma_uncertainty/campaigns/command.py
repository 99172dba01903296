"""``puma-uncertainty campaign SPEC.yaml [--workers N] [--scheduler ADDR] [--out DIR] [--small] [--ros-check K]``.

After the campaign, ``K`` trials of each pybullet cell run again through puma_sim over ROS
(:mod:`.ros_check`); the JSON and the table say how many gave the same outcomes.

The spec is checked whole (and the scheduler reached) before anything runs: a refusal is a
:class:`~.spec.SpecError`, which the CLI prints in one line with exit code 2.  A campaign that
started and failed prints one line and returns 1.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Any

from puma_uncertainty.campaigns.report import write_outputs
from puma_uncertainty.campaigns.ros_check import ros_check
from puma_uncertainty.campaigns.runner import CampaignError, connect, run_campaign
from puma_uncertainty.campaigns.spec import SpecError, load_spec
from puma_uncertainty.machine import usable_cores
from puma_uncertainty.paths import share_dir

EXIT_FAILED = 1
ROS_CHECK = 3   # trials per pybullet cell run again through ROS


def add_parser(sub: Any, positive_int: Any, positive_float: Any) -> argparse.ArgumentParser:
    """The ``campaign`` subcommand on the CLI's subparsers (its argument types passed in)."""
    p = sub.add_parser("campaign", help="run a validation campaign on Dask",
                       description="Run a campaign spec (config/campaigns/*.yaml: an experiment, a grid of "
                       "settings, trials per cell, a seed) on a local Dask cluster on 127.0.0.1 or on "
                       "--scheduler; write campaign.json, table.md and calibration.png into --out.")
    p.add_argument("spec", metavar="SPEC", help="a spec file, or the name of a shipped one (e.g. estimator_coverage)")
    p.add_argument("--workers", type=positive_int, default=usable_cores(),
                   help=f"local worker processes (default: the cores this process may use, {usable_cores()})")
    p.add_argument("--scheduler", metavar="ADDR", default=None,
                   help="run on this Dask scheduler (tcp://HOST:PORT) instead of a local cluster")
    p.add_argument("--out", type=Path, default=None, help="results directory (default results/campaign-<UTC time>)")
    p.add_argument("--small", action="store_true", help="the spec's small variant (for tests)")
    p.add_argument("--stall-timeout", type=positive_float, default=600.0,
                   help="stop when no task finishes for this many seconds (default 600)")
    p.add_argument("--connect-timeout", type=positive_float, default=20.0,
                   help="seconds to reach the scheduler and start the workers (default 20)")
    p.add_argument("--no-progress", action="store_true", help="plain progress lines instead of a bar")
    p.add_argument("--ros-check", type=int, default=ROS_CHECK, metavar="K",
                   help=f"run K trials of each pybullet cell again through puma_sim over ROS and count the "
                   f"matching outcomes (default {ROS_CHECK}; 0: none)")
    return p


def spec_path(text: str) -> Path:
    """A path as given, else a shipped spec of share/puma_uncertainty/config/campaigns by name."""
    path = Path(text)
    if path.exists() or path.suffix or os.sep in text:
        return path
    return share_dir() / "config" / "campaigns" / f"{text}.yaml"


def run_command(args: argparse.Namespace) -> int:
    """Run the campaign of ``args``; SpecError (bad spec, unreachable scheduler) propagates."""
    if args.ros_check < 0:
        raise SpecError(f"--ros-check={args.ros_check!r}: must be >= 0")
    spec = load_spec(spec_path(args.spec), small=args.small)
    out = args.out or Path("results") / time.strftime("campaign-%Y%m%d-%H%M%S", time.gmtime())
    with connect(args.scheduler, args.workers, args.connect_timeout) as client:
        try:
            result = run_campaign(spec, client, progress=not args.no_progress, stall_timeout=args.stall_timeout)
        except CampaignError as error:
            print(f"campaign: failed: {error}", file=sys.stderr)
            return EXIT_FAILED
    checked = ros_check(result, args.ros_check)
    paths = write_outputs(result, out, checked)
    print(paths["table"].read_text(), end="")
    print("\n".join(str(p) for p in paths.values()))
    return 0
