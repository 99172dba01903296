"""The suite: results directory, recorder, steps, clean stops; and `puma-uncertainty run` end to end."""
from __future__ import annotations

import importlib.util
import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from ros_helpers import RosSession, group_gone, kill_group, run_command, wait_until

from puma_uncertainty.bag.reader import read_messages, topics
from puma_uncertainty.clients.processes import NodeProcess
from puma_uncertainty.suite.results import summary_table
from puma_uncertainty.suite.options import DEFAULT_OPTIONS
from puma_uncertainty.suite.runner import Suite, SuiteConfig
from puma_uncertainty.suite.step_api import StepResult, SuiteError

pytestmark = pytest.mark.ros  # starts ROS 2 nodes

N_COMMANDS = 25


class PublishingStep:
    """Publishes commands on /cmd_vel through the suite's node and draws a figure."""

    name = "control"
    nodes = ()

    def node_parameters(self, options):
        return {}

    def run(self, context):
        from geometry_msgs.msg import TwistStamped

        from puma_uncertainty.ros.qos import COMMANDS

        pub = context.node.create_publisher(TwistStamped, "/cmd_vel", COMMANDS)
        wait_until(lambda: pub.get_subscription_count(), 30.0, "the recorder's subscription")
        context.progress.total(N_COMMANDS)
        for i in range(N_COMMANDS):
            msg = TwistStamped()
            msg.twist.linear.x = 0.001 * i
            pub.publish(msg)
            context.progress.advance()
            context.progress.note(sigma_m=0.001 * i)
        assert pub.wait_for_all_acked()
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(2, 2))
        ax.plot(range(N_COMMANDS))
        path = context.figures_dir / "control_stub.png"
        fig.savefig(path)
        plt.close(fig)
        return StepResult(results={"sigma_m": {"injected": 0.01, "estimate": 0.011, "ci": [0.009, 0.013]},
                                   "published": N_COMMANDS, "seed_used": context.seed},
                          figures={"stub figure": context.relative(path)}, headline="stub ok")


class FailingStep:
    name = "peg-in-hole"
    nodes = ()

    def node_parameters(self, options):
        return {}

    def run(self, context):
        raise RuntimeError("planner unreachable")


def _config(out: Path, steps, **options) -> SuiteConfig:
    return SuiteConfig(out=out, steps=steps, options={**DEFAULT_OPTIONS, "seed": 5, **options}, progress=False,
                       ready_timeout=60.0, drain=1.0, command=["test"])


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_suite_with_a_stub_step_writes_a_complete_results_directory(tmp_path: Path, storage: str) -> None:
    out = tmp_path / "results"
    final, data = Suite(_config(out, [PublishingStep()], storage=storage), echo=lambda _: None).run()
    assert final == out and data["complete"] and data["error"] is None
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results"]  # no partial sibling left
    for name in ("results.json", "report.md", "report.html", "logs/suite.log", "logs/recorder.log",
                 "figures/control_stub.png", "bag/metadata.yaml"):
        assert (out / name).is_file(), name
    saved = json.loads((out / "results.json").read_text())
    entry = saved["experiments"]["control"]
    assert entry["status"] == "ok" and entry["results"]["seed_used"] == 5
    assert entry["figures"] == {"stub figure": "figures/control_stub.png"}
    assert saved["nodes"]["recorder"]["exit_code"] == 0
    assert saved["bag"]["topics"]["/cmd_vel"] == ["geometry_msgs/msg/TwistStamped", N_COMMANDS]
    assert topics(out / "bag")["/cmd_vel"][1] == N_COMMANDS
    speeds = [m.twist.linear.x for t, _, _, m in read_messages(out / "bag", ["/cmd_vel"])]
    assert speeds == pytest.approx([0.001 * i for i in range(N_COMMANDS)])
    assert "![stub figure](figures/control_stub.png)" in (out / "report.md").read_text()
    assert "stub ok" in summary_table(saved)


def test_a_failed_step_leaves_an_incomplete_directory_and_the_others_run(tmp_path: Path) -> None:
    out = tmp_path / "results"
    final, data = Suite(_config(out, [FailingStep(), PublishingStep()], record=True),
                        echo=lambda _: None).run()
    assert final == tmp_path / "results.incomplete" and not out.exists()
    assert not data["complete"] and "peg-in-hole" in data["error"]
    assert data["experiments"]["peg-in-hole"]["status"] == "failed"
    assert "planner unreachable" in data["experiments"]["peg-in-hole"]["error"]
    assert data["experiments"]["control"]["status"] == "ok"
    assert (final / "INCOMPLETE").read_text().strip() == data["error"]
    assert (final / "bag" / "metadata.yaml").is_file()  # the bag was still finished
    assert "planner unreachable" in (final / "logs" / "suite.log").read_text()


def test_bad_results_directory_is_refused_before_anything_starts(tmp_path: Path) -> None:
    (tmp_path / "taken").mkdir()
    (tmp_path / "taken" / "x").write_text("")
    with pytest.raises(SuiteError, match="exists already"):
        Suite(_config(tmp_path / "taken", [PublishingStep()])).run()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["taken"]


def test_node_process_escalates_to_sigkill(tmp_path: Path) -> None:
    (tmp_path / "stubborn.py").write_text(textwrap.dedent("""
        import signal
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        print("ready", flush=True)
        while True:
            signal.pause()  # until SIGKILL: the ignored ones do not wake it
    """))
    env = {**os.environ, "PYTHONPATH": str(tmp_path)}
    process = NodeProcess("stubborn", "stubborn", tmp_path / "logs" / "stubborn.log", env=env)
    process.start()
    try:
        wait_until(lambda: "ready" in process.log_path.read_text(), 30.0, "the stubborn process", [process])
        assert process.stop(grace=0.5) == -signal.SIGKILL
        assert not process.alive()
    finally:
        if process.alive():
            kill_group(process.proc.pid)
            process.proc.wait()


SUITE_SCRIPT = """
import signal, sys
from pathlib import Path
from puma_uncertainty.suite.options import DEFAULT_OPTIONS
from puma_uncertainty.suite.runner import Suite, SuiteConfig
from puma_uncertainty.suite.step_api import StepResult

class Sleeper:
    name = "control"
    nodes = ()
    def node_parameters(self, options):
        return {}
    def run(self, context):
        print("step running", flush=True)
        signal.pause()  # until the test's signal, which the suite raises here
        return StepResult(results={})

final, data = Suite(SuiteConfig(out=Path(sys.argv[1]), steps=[Sleeper()], options=dict(DEFAULT_OPTIONS),
                                progress=False, drain=0.1)).run()
print("final", final, flush=True)
sys.exit(130 if data["error"].startswith("interrupted") else 1)
"""


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_interrupted_suite_stops_its_processes_and_keeps_the_bag(tmp_path: Path, signum: int) -> None:
    out = tmp_path / "results"
    proc = subprocess.Popen([sys.executable, "-c", SUITE_SCRIPT, str(out)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        line = proc.stdout.readline()
        assert line.strip() == "step running", proc.stderr.read()
        os.kill(proc.pid, signum)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            kill_group(proc.pid)
            proc.wait()
    assert proc.returncode == 130, stderr
    final = tmp_path / "results.incomplete"
    assert f"final {final}" in stdout
    data = json.loads((final / "results.json").read_text())
    assert data["experiments"]["control"]["status"] == "interrupted"
    assert data["nodes"]["recorder"]["exit_code"] == 0
    assert (final / "bag" / "metadata.yaml").is_file()
    assert group_gone(proc.pid)  # nothing of the run's process group is left


@pytest.mark.slow  # the whole suite: about 3 min
def test_puma_uncertainty_run_small(tmp_path: Path) -> None:
    out = tmp_path / "results"
    # the smallest sizes that still fit (>= 10 crossings per circle), the default estimator parameters
    done = run_command([sys.executable, "-m", "puma_uncertainty.cli", "run", "--small", "--no-progress",
                        "--out", str(out), "--seed", "3", "--directions", "12", "--runs", "1",
                        "--velocity-profile-trials", "2", "--peg-in-hole-sim-trials", "1"], timeout=600)
    assert done.returncode == 0, done.output[-3000:]
    data = json.loads((out / "results.json").read_text())
    assert data["complete"]
    assert set(data["experiments"]) == {"control", "velocity-profile", "peg-in-hole"}
    for name, entry in data["experiments"].items():
        assert entry["status"] == "ok", (name, entry)
        assert entry["figures"], name
        for figure in entry["figures"].values():
            assert (out / figure).is_file(), figure
    assert (out / "report.md").is_file() and (out / "report.html").is_file()
    bag_topics = topics(out / "bag")
    assert bag_topics["/sim_0/cmd_vel"][1] > 0 and bag_topics["/sim_0/tool_pose"][1] > 0
    control = data["experiments"]["control"]["results"]
    assert control["offline_from_bag"]["sigma_m"] == control["sigma_m"]["estimate"]  # the bag saw it all
    assert "control" in done.output


def test_launch_file_describes_the_three_nodes() -> None:
    pytest.importorskip("launch", reason="the launch package (full ROS 2 install) is not installed here")
    pytest.importorskip("launch_ros", reason="launch_ros (full ROS 2 install) is not installed here")
    from launch_ros.actions import Node

    from puma_uncertainty.paths import share_dir

    path = share_dir() / "launch" / "puma_uncertainty.launch.py"
    spec = importlib.util.spec_from_file_location("puma_uncertainty_launch", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    description = module.generate_launch_description()
    nodes = [a for a in description.entities if isinstance(a, Node) and a.node_package == "puma_uncertainty"]
    assert len(nodes) == 4  # the three nodes and the optional recorder (rviz:=true adds two of other packages)


def test_estimate_results_from_the_estimators_key_values() -> None:
    from puma_uncertainty.suite.steps.control import estimate_results

    values = {"sigma_c": "0.0002", "sigma_m": "0.003", "ml.sigma_c.low": "0.00015", "ml.sigma_c.high": "0.00025",
              "ml.sigma_m.low": "0.0025", "ml.sigma_m.high": "nan", "n_runs": "16", "model_accepted": "true",
              "distance.1.radius": "0.0254", "distance.1.count": "16", "distance.1.variance": "1e-7",
              "distance.1.predicted_variance": "1.1e-7", "distance.1.chi2": "3.2", "distance.1.dof": "4",
              "distance.1.p": "0.52", "distance.1.confidence": "0.48", "distance.1.verdict": "accept",
              "distance.2.radius": "0.0508", "distance.2.count": "9", "distance.2.dof": "nan",
              "distance.2.verdict": "untested"}
    results = estimate_results(values, {"sigma_c": 0.0002, "sigma_m": 0.003})
    assert results["sigma_c"] == {"injected": 0.0002, "estimate": 0.0002, "ci": [0.00015, 0.00025]}
    assert results["sigma_m"]["ci"] == [0.0025, None]  # NaN is "unknown", not a number
    first, second = results["chi_square"]
    assert first["length_m"] == 0.0254 and first["dof"] == 4 and first["verdict"] == "accept"
    assert second["dof"] is None and second["statistic"] is None and second["points"] == 9
    assert results["details"]["n_runs"] == 16


def test_step_registry_and_helpers() -> None:
    from puma_uncertainty.suite.results import choose_domain_id, jsonable
    from puma_uncertainty.suite.options import STEP_NAMES
    from puma_uncertainty.suite.runner import resolve_steps
    from puma_uncertainty.suite.steps.control import protocol_places

    assert [s.name for s in resolve_steps(STEP_NAMES)] == list(STEP_NAMES)
    with pytest.raises(ValueError, match="juggling"):
        resolve_steps(["juggling"])
    assert [p[0] for p in protocol_places(1)] == ["middle"]
    assert [p[0] for p in protocol_places(3)] == ["inner", "middle", "outer"]
    with pytest.raises(ValueError, match="places=4"):
        protocol_places(4)
    assert choose_domain_id({"ROS_DOMAIN_ID": "17"}) == 17
    assert 1 <= choose_domain_id({}) <= 100
    import numpy as np

    assert jsonable({"a": np.float64(1.5), "b": np.arange(2), "c": (Path("x"),)}) == {"a": 1.5, "b": [0, 1],
                                                                                       "c": ["x"]}


def test_the_peg_in_hole_step_plans_as_the_planner_node() -> None:
    """The suite plans with the planner node's settings (its declared defaults and the run's
    overrides), and its plans are the node's, direction for direction: the executed-optimal plan
    it serves by default and the eq. 8 plan it serves with ``peg_in_hole.planner`` = eq8."""
    pytest.importorskip("rclpy")
    import numpy as np
    from rclpy.parameter import Parameter

    from puma_uncertainty.peg_in_hole import paper_setting as ps
    from puma_uncertainty.protocols import peg_in_hole as protocol
    from puma_uncertainty.ros.peg_in_hole_server import PegInHoleServer
    from puma_uncertainty.suite.steps.peg_in_hole import peg_planning_settings

    defaults = peg_planning_settings({})
    assert defaults == {"planner": "executed", "estimator": "ring", "n_samples": 10_000, "n_grid": 72,
                        "max_steps": 6, "executed_samples": 2000, "plan_seed": 0}
    assert peg_planning_settings({"peg_in_hole.n_samples": 500, "velocity_profile.v_max": 1.0})["n_samples"] == 500
    assert peg_planning_settings({"peg_in_hole.planner": "eq8", "peg_in_hole.seed": 4})["planner"] == "eq8"
    # smaller than the defaults (cheaper), set on the node as a run's overrides are
    overrides = {"peg_in_hole.n_samples": 4000, "peg_in_hole.executed_samples": 500, "peg_in_hole.seed": 7}
    settings = peg_planning_settings(overrides)
    scene, model = ps.scene("notch"), ps.PAPER_MODEL
    eq8, executed = protocol.plans(scene, model, scene.start, **{k: v for k, v in settings.items() if k != "planner"})
    with RosSession(spin=False) as session:  # the server plans in this thread
        node = session.create_node("peg_plans_as_the_suite",
                                   parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()])
        server = PegInHoleServer(node)
        served = server.plan(scene.start)
        node.set_parameters([Parameter("peg_in_hole.planner", value="eq8")])
        served_eq8 = server.plan(scene.start)
    assert len(executed.directions) > 0 and not np.array_equal(executed.directions[:len(eq8.directions)],
                                                                eq8.directions)
    np.testing.assert_array_equal(served.directions, executed.directions)
    np.testing.assert_array_equal(served.waypoints, executed.waypoints)
    np.testing.assert_array_equal(served_eq8.directions, eq8.directions)
