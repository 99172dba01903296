"""The results directory of a suite run: created hidden, renamed when done; versions; JSON helpers."""
from __future__ import annotations

import os
import platform
import random
import shutil
import time
from collections.abc import Mapping
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path
from typing import Any

from puma_uncertainty.suite.step_api import SuiteError

def default_out_dir() -> Path:
    return Path("results") / datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%SZ")


def prepare_out_dir(out: Path) -> Path:
    """Check ``out`` can be created; return the hidden sibling to work in until success."""
    out = Path(out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise SuiteError(f"results directory {str(out)!r} exists already and is not empty")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        work = out.parent / f".{out.name}.partial-{os.getpid()}"
        if work.exists():
            shutil.rmtree(work)
        work.mkdir()
        (work / "logs").mkdir()
        (work / "figures").mkdir()
    except OSError as error:
        raise SuiteError(f"results directory {str(out)!r} cannot be written: {error.strerror or error}") from None
    return work


def finish_out_dir(work: Path, out: Path, complete: bool, reason: str = "") -> Path:
    """Rename the working directory to ``out`` (complete) or ``<out>.incomplete`` (with INCOMPLETE)."""
    if complete:
        if out.exists():
            out.rmdir()  # an empty directory given by the user
        work.rename(out)
        return out
    target = out.with_name(out.name + ".incomplete")
    if target.exists():
        shutil.rmtree(target)
    (work / "INCOMPLETE").write_text((reason or "the run did not finish") + "\n")
    work.rename(target)
    return target


def software_versions() -> dict[str, str]:
    versions = {"python": platform.python_version(), "platform": platform.platform()}
    for label, dist in (("puma_uncertainty", "puma_uncertainty"), ("numpy", "numpy"), ("scipy", "scipy"),
                        ("matplotlib", "matplotlib"), ("pybullet", "pybullet"), ("rclpy", "ros-rclpy"),
                        ("rmw_fastrtps_cpp", "ros-rmw-fastrtps-cpp"), ("rosbags", "rosbags"),
                        ("dask", "dask"), ("tqdm", "tqdm")):
        try:
            versions[label] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            if label == "rclpy":
                try:
                    import rclpy  # noqa: F401  # optional: a ROS install without its wheel's metadata

                    versions[label] = "installed (version unknown)"
                except ImportError:
                    versions[label] = "not installed"
            else:
                versions[label] = "not installed"
    versions["ros_distro"] = os.environ.get("ROS_DISTRO") or (
        "jazzy" if versions.get("rclpy", "").startswith("7.") else "unknown")
    versions["rmw_implementation"] = os.environ.get("RMW_IMPLEMENTATION", "default")
    return versions


def choose_domain_id(environ: Mapping[str, str] | None = None) -> int:
    """The user's ROS_DOMAIN_ID if set, else one of this run's own (1..100, from the pid)."""
    env = os.environ if environ is None else environ
    if env.get("ROS_DOMAIN_ID", "").strip():
        return int(env["ROS_DOMAIN_ID"])
    return random.Random(os.getpid() ^ int(time.time())).randint(1, 100)


def jsonable(value: Any) -> Any:
    """numpy scalars/arrays, tuples, Paths -> JSON types; NaN/inf stay floats (json writes them)."""
    if isinstance(value, Mapping):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, set)):
        return [jsonable(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    if hasattr(value, "tolist"):
        return jsonable(value.tolist())
    if hasattr(value, "item") and callable(value.item):
        return value.item()
    if isinstance(value, (str, int, float, bool)) or value is None:
        return value
    return str(value)


def summary_table(data: Mapping[str, Any]) -> str:
    """A short plain-text table of the run's experiments (for the terminal)."""
    rows = [("experiment", "status", "wall [s]", "result")]
    for name, entry in (data.get("experiments") or {}).items():
        wall = entry.get("wall_time_s")
        rows.append((name, str(entry.get("status")), "-" if wall is None else f"{wall:.1f}",
                     str(entry.get("headline") or entry.get("error") or "")))
    widths = [max(len(r[i]) for r in rows) for i in range(3)]
    lines = []
    for i, row in enumerate(rows):
        lines.append("  ".join(c.ljust(w) for c, w in zip(row[:3], widths)) + "  " + row[3])
        if i == 0:
            lines.append("  ".join("-" * w for w in widths) + "  " + "-" * 6)
    return "\n".join(lines)
