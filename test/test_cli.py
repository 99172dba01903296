"""puma-uncertainty: help everywhere, one-line errors with exit codes, nothing half-written."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from rclpy.serialization import serialize_message
from std_msgs.msg import String

from puma_uncertainty import cli

SUBCOMMANDS = [["run"], ["experiment"], ["estimate"], ["record"], ["report"]]


def _run(capsys, *argv: str) -> tuple[int, str, str]:
    try:
        code = cli.main(list(argv))
    except SystemExit as exit_:  # argparse's --help and usage errors
        code = exit_.code
    out, err = capsys.readouterr()
    return code, out, err


def _one_line_error(err: str, *words: str) -> None:
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("puma-uncertainty"), err
    for word in words:
        assert word in lines[0], (word, err)


def test_help_on_the_tool_and_every_subcommand(capsys) -> None:
    code, out, _ = _run(capsys, "--help")
    assert code == 0 and "usage: puma-uncertainty" in out
    for name in ("run", "experiment", "estimate", "record", "report"):
        assert name in out
    for sub in SUBCOMMANDS:
        code, out, _ = _run(capsys, *sub, "--help")
        assert code == 0, sub
        assert f"usage: puma-uncertainty {sub[0]}" in out


def test_run_help_shows_the_paper_defaults(capsys) -> None:
    _, out, _ = _run(capsys, "run", "--help")
    for text in ("default 16", "default 3", "default 15", "--seed", "--out", "--small"):
        assert text in out


def test_unknown_subcommand_and_experiment(capsys) -> None:
    code, _, err = _run(capsys, "fly")
    assert code == 2
    _one_line_error(err, "fly")
    code, _, err = _run(capsys, "experiment", "juggling")
    assert code == 2
    _one_line_error(err, "juggling", "control")
    code, _, err = _run(capsys, "run", "--runs", "0")
    assert code == 2
    _one_line_error(err, "--runs")
    code, _, err = _run(capsys, "run", "-p", "no-equals-sign")
    assert code == 2
    _one_line_error(err, "NODE:NAME=VALUE")


@pytest.mark.parametrize("value", ["0", "-2", "two"])
def test_bad_number_of_simulators_is_refused_before_anything_starts(capsys, tmp_path: Path, value: str) -> None:
    for command in (["run"], ["experiment", "control"]):
        code, _, err = _run(capsys, *command, "--sims", value, "--out", str(tmp_path / "results"), "--no-progress")
        assert code == 2
        _one_line_error(err, "--sims", "number of simulators")
    assert list(tmp_path.iterdir()) == []  # no results directory, so no node was started


@pytest.mark.parametrize("args, words", [
    (["--workers", "0"], ["--workers", "at least 1"]),
    (["--velocity-profile-in-process-trials", "-1"], ["--velocity-profile-in-process-trials", "at least 0"]),
    (["--peg-in-hole-sim-trials", "-3"], ["--peg-in-hole-sim-trials", "at least 0"]),
    (["--full", "--peg-in-hole-in-process-trials", "500"], ["--full", "--peg-in-hole-in-process-trials 500"]),
    (["--full", "--small"], ["--small", "--full"]),
    (["--scheduler", "localhost:8786"], ["--scheduler", "tcp://"]),
])
def test_bad_sizes_are_refused_before_anything_starts(capsys, tmp_path: Path, args: list[str], words: list[str]) -> None:
    code, _, err = _run(capsys, "run", *args, "--out", str(tmp_path / "results"), "--no-progress")
    assert code == 2
    _one_line_error(err, *words)
    assert list(tmp_path.iterdir()) == []


def test_full_and_the_defaults_it_replaces(capsys) -> None:
    from puma_uncertainty.cli import _suite_options, build_parser
    from puma_uncertainty.machine import usable_cores
    from puma_uncertainty.suite.options import FULL_OPTIONS

    plain = _suite_options(build_parser().parse_args(["run"]))
    assert plain["workers"] == plain["sims"] == usable_cores() == len(os.sched_getaffinity(0))
    assert plain["velocity_profile_in_process_trials"] == plain["peg_in_hole_in_process_trials"] == 300
    full = _suite_options(build_parser().parse_args(["run", "--full", "--peg-in-hole-in-process-trials", "1000"]))
    assert {k: full[k] for k in FULL_OPTIONS} == {k: 1000 for k in FULL_OPTIONS}
    _, out, _ = _run(capsys, "run", "--help")
    assert "--full" in out and "1,000" in out


def test_suite_refuses_a_bad_number_of_simulators_too(tmp_path: Path) -> None:
    from puma_uncertainty.suite.options import DEFAULT_OPTIONS
    from puma_uncertainty.suite.runner import Suite, SuiteConfig, SuiteError, resolve_steps

    config = SuiteConfig(out=tmp_path / "r", steps=resolve_steps(["control"]), options={**DEFAULT_OPTIONS, "sims": 0},
                         progress=False)
    with pytest.raises(SuiteError, match="sims=0"):
        Suite(config).run()
    assert list(tmp_path.iterdir()) == []


def test_results_directory_that_cannot_be_written(capsys, tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    code, _, err = _run(capsys, "run", "--out", str(blocker / "results"), "--no-progress")
    assert code == 2
    _one_line_error(err, "cannot be written")
    full = tmp_path / "full"
    full.mkdir()
    (full / "old.txt").write_text("keep me")
    code, _, err = _run(capsys, "experiment", "control", "--out", str(full), "--no-progress")
    assert code == 2
    _one_line_error(err, "exists already")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file", "full"]
    assert (full / "old.txt").read_text() == "keep me"


def test_failed_run_is_left_marked_incomplete(capsys, tmp_path: Path) -> None:
    """No node can be ready within 1 ms: the run fails, and says so in the directory's name."""
    out = tmp_path / "results"
    code, stdout, err = _run(capsys, "experiment", "control", "--out", str(out), "--no-progress",
                             "--ready-timeout", "0.001", "--no-record")
    assert code == 1
    assert not out.exists()
    partial = tmp_path / "results.incomplete"
    assert (partial / "INCOMPLETE").is_file()
    data = json.loads((partial / "results.json").read_text())
    assert data["complete"] is False and data["error"]
    assert (partial / "report.md").is_file() and (partial / "logs" / "suite.log").is_file()
    assert "incomplete" in err
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def _bag(path: Path) -> Path:
    from ros_helpers import write_bag

    return write_bag(path, [("/chatter", "std_msgs/msg/String", 1, serialize_message(String(data="x")))])


def test_estimate_input_errors(capsys, tmp_path: Path) -> None:
    code, _, err = _run(capsys, "estimate", "--bag", str(tmp_path / "nope"))
    assert code == 2
    _one_line_error(err, "does not exist")
    (tmp_path / "plain").mkdir()
    code, _, err = _run(capsys, "estimate", "--bag", str(tmp_path / "plain"))
    assert code == 2
    _one_line_error(err, "not a rosbag2 bag")
    bag = _bag(tmp_path / "bag")
    code, _, err = _run(capsys, "estimate", "--bag", str(bag), "--pose-topic", "/pose")
    assert code == 2
    _one_line_error(err, "geometry_msgs/msg/TwistStamped", "/pose", "not in bag", "/chatter")


def test_report_errors_and_rebuild(capsys, tmp_path: Path) -> None:
    code, _, err = _run(capsys, "report", str(tmp_path / "nope"))
    assert code == 2
    _one_line_error(err, "does not exist")
    code, _, err = _run(capsys, "report", str(tmp_path))
    assert code == 2
    _one_line_error(err, "results.json")
    (tmp_path / "results.json").write_text(json.dumps({"complete": True, "experiments": {}}))
    code, out, _ = _run(capsys, "report", str(tmp_path))
    assert code == 0 and (tmp_path / "report.md").is_file() and (tmp_path / "report.html").is_file()


def test_record_refuses_bad_paths(capsys, tmp_path: Path) -> None:
    (tmp_path / "taken").mkdir()
    code, _, err = _run(capsys, "record", "--out", str(tmp_path / "taken"))
    assert code == 2
    _one_line_error(err, "exists already")
    code, _, err = _run(capsys, "record", "--out", str(tmp_path / "no" / "bag"))
    assert code == 2
    _one_line_error(err, "parent directory")


def test_console_script_and_module_entry_points(tmp_path: Path) -> None:
    script = shutil.which("puma-uncertainty")
    commands = [[sys.executable, "-m", "puma_uncertainty.cli"]] + ([[script]] if script else [])
    for command in commands:
        done = subprocess.run([*command, "report", str(tmp_path / "nope")], capture_output=True, text=True,
                              timeout=60, env=os.environ.copy())
        assert done.returncode == 2
        _one_line_error(done.stderr, "does not exist")


def test_estimate_from_a_synthetic_bag(capsys, tmp_path: Path) -> None:
    """The protocol's core-level streams written as a bag: the CLI's estimate covers the injected values."""
    import numpy as np
    from ros_helpers import stream_records, write_bag

    from puma_uncertainty.protocols.control import ControlUncertaintyProtocol, simulate

    protocol = ControlUncertaintyProtocol(n_directions=8, n_runs=4, places=(("middle", (0.6, -0.15, 0.5)),))
    sigma_c, sigma_m = 5e-4, 0.01
    run = simulate(protocol, sigma_c, sigma_m, np.random.default_rng(11))
    write_bag(tmp_path / "bag", stream_records((run.command_times, run.command_velocities, run.pose_times,
                                                run.pose_positions)), "sqlite3")
    code, out, err = _run(capsys, "estimate", "--bag", str(tmp_path / "bag"), "--json")
    assert code == 0, err
    estimate = json.loads(out)
    assert estimate["n_runs"] == 32
    for key, injected in (("sigma_c", sigma_c), ("sigma_m", sigma_m)):
        interval = estimate["ml"].get(f"{key}_interval")
        assert interval is not None, estimate["ml"]
        assert interval[0] <= injected <= interval[1], (key, interval)
    code, out, _ = _run(capsys, "estimate", "--bag", str(tmp_path / "bag"), "--command-topic", "cmd_vel")
    assert code == 0 and out.startswith("sigma_c=")
    # every estimator setting reaches the estimate; figures and report for the user's data
    code, out, err = _run(capsys, "estimate", "--bag", str(tmp_path / "bag"), "--json", "--interval-level", "0.9",
                          "--confidence", "0.95", "--circle-spacing", "0.02", "--settle-time", "0.05",
                          "--stationary-window", "0.4", "--rest-detection", "stamps", "--figures",
                          str(tmp_path / "figs"), "--report", str(tmp_path / "report.md"))
    assert code == 0, err
    estimate = json.loads(out)
    assert estimate["level"] == 0.9 and estimate["confidence"] == 0.95
    assert estimate["distances"][0]["radius"] == pytest.approx(0.02)
    assert sorted(p.name for p in (tmp_path / "figs").iterdir()) == [
        "fig2_paths.png", "fig3_histogram.png", "fig4_variances.png", "fig5_confidence.png"]
    report = (tmp_path / "report.md").read_text()
    assert "32 runs used" in report and "/tool_pose (geometry_msgs/msg/PoseWithCovarianceStamped)" in report
    code, _, err = _run(capsys, "estimate", "--bag", str(tmp_path / "bag"), "--rest-detection", "guess")
    assert code == 2
    _one_line_error(err, "rest_detection", "guess")


@pytest.mark.ros  # starts ROS 2 nodes
def test_record_subcommand_records_until_sigint(tmp_path: Path) -> None:
    import signal

    from ros_helpers import Collector, RosSession, process_group, signal_group, wait_until

    from puma_uncertainty.bag.reader import read_messages
    from puma_uncertainty.ros.status import status_counts

    bag = tmp_path / "bag"
    with RosSession("cli_record_test") as session, process_group(
            [sys.executable, "-m", "puma_uncertainty.cli", "record", "--out", str(bag), "--storage", "sqlite3",
             "--discovery-period", "0.1", "/chatter"]) as proc:
        pub = session.node.create_publisher(String, "/chatter", 10)
        status = Collector(session, {"/recorder/status": "diagnostic_msgs/msg/DiagnosticArray"})

        def recorded() -> int:
            seen = status.since("/recorder/status")
            return status_counts(seen[-1]).get("/chatter", 0) if seen else 0
        wait_until(lambda: proc.poll() is None and pub.get_subscription_count(), 30.0, "the recorder's subscription")
        for i in range(10):
            pub.publish(String(data=str(i)))
        wait_until(lambda: recorded() == 10 or proc.poll() is not None, 30.0, "10 messages recorded")
        signal_group(proc, signal.SIGINT)
        out, err = proc.communicate(timeout=30)
        status.close()
    assert proc.returncode == 0, err
    assert [m.data for _, _, _, m in read_messages(bag)] == [str(i) for i in range(10)]
    assert '"/chatter": 10' in out
