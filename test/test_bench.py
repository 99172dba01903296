"""A tiny-size run of the benchmarks, so that they cannot rot (no time is asserted).

The suite benchmark's tiny run is ``puma-uncertainty run --small``, which
test_suite_end_to_end.py already runs end to end; it is left out here to keep CI short.
"""
import json
import math
import sys
from pathlib import Path

import pytest
from ros_helpers import run_command

pytestmark = pytest.mark.ros  # starts ROS 2 nodes

BENCH = Path(__file__).resolve().parent.parent / "bench"
KEYS = {"sim_ratio", "sim_real_time_factor", "peg_speedup", "peg_ms_at_1e4", "profile_ms", "profile_calibrated_ms",
        "joint_states_received_fraction", "recorder_tf_cpu_ratio", "tf_us_per_joint_state"}


def test_tiny_benchmarks_run_and_report_every_figure(tmp_path):
    out = tmp_path / "results.json"
    done = run_command([sys.executable, str(BENCH / "run_all.py"), "--tiny",
                        "--only", "sim,peg_in_hole,velocity_profile,topics,recorder", "--out", str(out)], timeout=600)
    assert done.returncode == 0, done.output[-2000:]
    results = json.loads(out.read_text())
    assert KEYS <= set(results), sorted(KEYS - set(results))
    assert all(isinstance(v, (int, float)) for v in results.values())
    assert all(math.isfinite(results[k]) and results[k] > 0 for k in KEYS), results
    assert "--- summary" in done.output
