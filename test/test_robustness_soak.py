"""The soak's smoke mode (issue 9): ``bench/soak.py --minutes 0.1`` runs, measures, stops cleanly.

The thresholds (RSS growth < 5 MB, < 1 % missed deadlines, no latency growth) are for the long
run (``bench/soak.py --minutes 10``, docs/ROBUSTNESS.md): they depend on the machine's speed and
load, and timed assertions do not belong in tests.  Here: every node survives the 1 kHz streams,
every figure is measured, and every node exits with 0 on SIGINT.
"""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import pytest

from ros_helpers import run_command

pytestmark = pytest.mark.ros  # starts ROS 2 nodes

pytest.importorskip("rclpy")
pytest.importorskip("psutil")

SOAK = Path(__file__).resolve().parents[1] / "bench" / "soak.py"


def test_soak_smoke(tmp_path):
    out = tmp_path / "soak.json"
    done = run_command([sys.executable, str(SOAK), "--minutes", "0.1", "--warmup", "2", "--logs", str(tmp_path / "logs"),
                        "--json", str(out), "--fit-period", "2", "--plan-period", "2"], timeout=150)
    text = done.output
    assert done.returncode is not None, f"the soak did not finish:\n{text[-3000:]}"
    assert done.returncode in (0, 1), f"a node died or the soak failed (exit {done.returncode}):\n{text[-3000:]}"
    figures = json.loads(out.read_text())
    for node in ("puma_sim", "uncertainty_estimator", "planner"):
        assert figures[f"{node}.exit_code"] == 0, f"{node} did not stop cleanly:\n{text[-3000:]}"
        assert math.isfinite(figures[f"{node}.rss_growth_mb"])
        assert math.isfinite(figures[f"{node}.latency_end_ms"])
        assert figures[f"{node}.latency_timeouts"] == 0, f"{node} stopped answering"
    assert figures["received"] > 0 and figures["slots"] >= figures["received"] - 1
    assert figures["fits"] >= 1 and figures["plans"] >= 1
    print("\n" + text)
