"""Faults (issue 9): signals mid-experiment, restarts picked up by the others, physics that would blow up.

* SIGINT and SIGTERM to each node while it works (puma_sim moving, the estimator taking samples,
  the planner planning, the recorder recording a numbered stream): exit code 0, no traceback, and
  the recorder's bag readable and complete up to the stop (no hole in the numbered stream); four
  of the eight in CI (CI_SIGNALS), all with -m slow.
* Restarts: the estimator restores its samples from ``state_file`` and republishes the same
  estimate; the planner re-reads the latest (latched) estimate; a restarted puma_sim is recorded
  again by a running recorder and fed to a running estimator.
* puma_sim with physics that would blow up (the fastest command into the table, the block moved
  inside the arm): it recovers (finite states within the joint limits) or stops safely with a
  clear error, and after restoring the world it moves normally again.
"""
from __future__ import annotations

import json
import math
import signal
from typing import Any

import numpy as np
import pytest

pytest.importorskip("rclpy")

import robustness_tools as rt  # noqa: E402
from ros_helpers import Collector, RosSession, make_parameter_value, message_class, tracebacks, wait_until  # noqa: E402

pytestmark = pytest.mark.ros  # starts ROS 2 nodes

SIGNALS = [signal.SIGINT, signal.SIGTERM]
READY = {"puma_sim": {"/puma_sim/reset"}, "uncertainty_estimator": {"/uncertainty_estimator/fit"},
         "planner": {"/planner/plan_peg_in_hole"}, "recorder": set()}


@pytest.fixture(scope="module")
def harness():
    with RosSession("robustness_faults", rosout=True) as h:
        yield h


def clean_exit(proc, code) -> list[str]:
    problems = []
    if code != 0:
        problems.append(f"{proc.name}: exit code {code}, expected 0\n{proc.stderr()[-3000:]}")
    tb = tracebacks(proc.stdout())
    if tb:
        problems.append(f"{proc.name}: traceback at shutdown:\n{tb[0]}")
    return problems


class Streamer:
    """Publishes ``make(i)``, ``burst`` at a time, ``rate`` times a second of the session node's
    (steady) clock on a timer of that node, until stopped; counts them."""

    def __init__(self, h: RosSession, pub, make, rate: float = 200.0, burst: int = 1) -> None:
        self.h, self.pub, self.make, self.burst = h, pub, make, burst
        self.sent = 0
        self._timer = h.node.create_timer(1.0 / rate, self._tick)

    def _tick(self) -> None:
        for _ in range(self.burst):
            self.pub.publish(self.make(self.sent))
            self.sent += 1

    def stop(self) -> int:
        """Stop (again: nothing more); the number sent."""
        if self._timer is not None:
            self._timer.cancel()
            self.h.node.destroy_timer(self._timer)
            self._timer = None
        return self.sent


def cpu_seconds(proc) -> float:
    import psutil

    times = psutil.Process(proc.pid).cpu_times()
    return times.user + times.system


# Both signals take one path in every node (rclpy's handlers, ros.node_main.run_node). In CI: the
# estimator with both (a signal landing while rclpy converts a message; its state saved), puma_sim
# moving and the planner planning with one each; the rest with -m slow.  Elsewhere: SIGINT stops
# every node after the fuzz and the parameter fuzz, SIGTERM each of puma_sim, the estimator and the
# planner in the restart tests below, and test_bag_recorder.py stops the recording recorder with
# SIGINT and SIGTERM and checks its bag.
CI_SIGNALS = {("puma_sim", signal.SIGINT), ("uncertainty_estimator", signal.SIGINT),
              ("uncertainty_estimator", signal.SIGTERM), ("planner", signal.SIGTERM)}


@pytest.mark.parametrize("node, signum", [
    pytest.param(node, signum, id=f"{node}-{signum.name}",
                 marks=() if (node, signum) in CI_SIGNALS else pytest.mark.slow)
    for node in ("puma_sim", "uncertainty_estimator", "planner", "recorder") for signum in SIGNALS])
def test_signal_mid_experiment(node, signum, harness, node_processes, tmp_path):
    from puma_uncertainty.ros.status import status_counts

    h = harness
    problems: list[str] = []
    # the planner's plans at a size that takes it 1-2 s of CPU (the default's: 5 s)
    params = {"planner": {"peg_in_hole.n_samples": 4000, "peg_in_hole.executed_samples": 1000},
              "recorder": {"output": str(tmp_path / "bag"), "topics": ["/robustness/seq"], "discovery_period": 0.1},
              "uncertainty_estimator": {"state_file": str(tmp_path / "state.npz")}}.get(node, {})
    point = message_class("geometry_msgs/msg/PointStamped")
    seq_pub = h.node.create_publisher(point, "/robustness/seq", 1000) if node == "recorder" else None
    proc = node_processes.start(node, params)
    h.wait_for_node(node, 90.0, proc, READY[node])
    streamer = None
    pending = None
    if node == "puma_sim":
        pub = h.node.create_publisher(message_class("geometry_msgs/msg/TwistStamped"), "/cmd_vel", 10)
        h.wait_matched(pub)
        rt.sim_moves(h)  # it is moving; keep it moving while the signal arrives
        streamer = Streamer(h, pub, lambda i: rt._twist(linear_y=0.02 * math.sin(i / 50.0)), rate=50.0)
        wait_until(lambda: streamer.sent >= 25, 30.0, "commands streaming")
    elif node == "uncertainty_estimator":
        ct, cv, pt, pp = rt.estimator_streams()
        half = len(pt) // 2
        rt.feed_estimator(h, (ct, cv, pt[:half], pp[:half]))
        pub = h.publisher_for("/tool_pose", "geometry_msgs/msg/PoseWithCovarianceStamped", node)
        h.wait_matched(pub)
        # a few kHz of poses: a signal then lands while rclpy converts a message
        streamer = Streamer(h, pub, lambda i: rt._pose(0.6 + 1e-5 * i), rate=200.0, burst=10)
        wait_until(lambda: rt.estimator_counts(h, node, timeout=1.0)["n_poses"] > half + 200, 30.0,
                   "the estimator taking the stream")
    elif node == "planner":
        from nav_msgs.srv import GetPlan

        cli = h.client(GetPlan, "/planner/plan_peg_in_hole")
        assert cli.wait_for_service(timeout_sec=30)
        before = cpu_seconds(proc)
        pending = cli.call_async(rt.peg_request())
        wait_until(lambda: cpu_seconds(proc) > before + 0.3, 30.0, "the planner planning")
    elif node == "recorder":
        wait_until(lambda: "/robustness/seq" in h.subscriptions_of("recorder") and seq_pub.get_subscription_count(),
                   30.0, "the recorder subscribed to /robustness/seq")
        status = Collector(h, {"/recorder/status": "diagnostic_msgs/msg/DiagnosticArray"})
        streamer = Streamer(h, seq_pub, lambda i: point(point=message_class("geometry_msgs/msg/Point")(x=float(i))),
                            rate=500.0)

        def recording() -> bool:
            seen = status.since("/recorder/status")
            return bool(seen) and status_counts(seen[-1]).get("/robustness/seq", 0) > 100
        wait_until(recording, 30.0, "the recorder recording /robustness/seq")
        status.close()
    sent_before = streamer.sent if streamer else 0
    proc.send_signal(signum)
    code = proc.wait(30.0)
    sent = streamer.stop() if streamer else 0
    if code is None:
        problems.append(f"{node} did not exit within 30 s of {signal.Signals(signum).name}")
    code = proc.stop(signal.SIGKILL, timeout=5) if code is None else code
    problems += clean_exit(proc, code)
    if node == "uncertainty_estimator":
        state = tmp_path / "state.npz"
        if not state.exists():
            problems.append("the estimator did not save its samples at shutdown")
    if node == "recorder":
        from puma_uncertainty.bag.reader import read_messages

        bag = tmp_path / "bag"
        if not (bag / "metadata.yaml").exists():
            problems.append(f"no metadata.yaml in the bag: {sorted(p.name for p in bag.glob('*'))}")
        try:
            xs = [int(m.point.x) for _, _, m in _messages(read_messages(bag, ["/robustness/seq"]))]
        except Exception as error:  # noqa: BLE001 - report any unreadable bag
            problems.append(f"the bag cannot be read: {error!r}")
            xs = []
        if xs:
            if xs != list(range(xs[0], xs[0] + len(xs))):
                missing = sorted(set(range(xs[0], xs[-1] + 1)) - set(xs))
                problems.append(f"the bag has holes in the numbered stream: {len(missing)} missing, "
                                f"e.g. {missing[:5]}")
            if xs[0] != 0:
                problems.append(f"the bag starts at message {xs[0]}, not 0")
            # complete up to the stop: every message the recorder took (its closing count) is in the
            # bag (what was still in flight when the signal came was not taken)
            counts = [json.loads(ln[len("recorded: "):]) for ln in proc.stdout().splitlines()
                      if ln.startswith("recorded: ")]
            taken = counts[-1]["counts"].get("/robustness/seq") if counts else None
            if taken != len(xs):
                problems.append(f"the bag has {len(xs)} messages, the recorder took {taken} "
                                f"({sent_before} sent before the signal)")
        else:
            problems.append(f"no /robustness/seq message in the bag ({sent} sent)")
    if seq_pub is not None:
        h.node.destroy_publisher(seq_pub)
    if pending is not None:
        h.client(GetPlan, "/planner/plan_peg_in_hole").remove_pending_request(pending)
    assert not problems, "\n- ".join(problems)


def _messages(records):
    """(topic, time, message) triples whatever read_messages yields."""
    for record in records:
        if isinstance(record, tuple):
            yield record[0], record[1], record[-1]
        else:
            yield getattr(record, "topic", None), getattr(record, "timestamp", None), getattr(record, "message", record)


def test_estimator_restart_restores_its_samples(harness, node_processes, tmp_path):
    from std_srvs.srv import Trigger

    h = harness
    proc = node_processes.start("uncertainty_estimator", {"state_file": str(tmp_path / "state.npz")})
    h.wait_for_node("uncertainty_estimator", 90.0, proc, READY["uncertainty_estimator"])
    rt.feed_estimator(h, rt.estimator_streams())
    res = h.call(Trigger, "/uncertainty_estimator/fit", timeout=60)
    assert res is not None and res.success, res
    first = h.latest("/uncertainty/estimate", "diagnostic_msgs/msg/DiagnosticArray")
    assert first is not None
    code = proc.stop(signal.SIGTERM)
    assert not clean_exit(proc, code), clean_exit(proc, code)
    proc.start()
    h.wait_for_node("uncertainty_estimator", 90.0, proc, READY["uncertainty_estimator"])
    res = h.call(Trigger, "/uncertainty_estimator/fit", timeout=60)
    assert res is not None and res.success, f"after the restart: {res}"
    again = h.latest("/uncertainty/estimate", "diagnostic_msgs/msg/DiagnosticArray")
    values = {kv.key: kv.value for kv in first.status[0].values}
    restored = {kv.key: kv.value for kv in again.status[0].values}
    for key in ("n_commands", "n_poses", "n_runs", "sigma_c", "sigma_m"):
        assert restored[key] == values[key], f"{key}: {restored[key]} after the restart, {values[key]} before"


def test_planner_restart_rereads_the_latest_estimate(harness, node_processes):
    from nav_msgs.srv import GetPlan

    from puma_uncertainty.ros.qos import LATCHED

    h = harness

    def psi():
        res = h.call(GetPlan, "/planner/plan_velocity_profile", rt.velocity_request(), timeout=60)
        assert res is not None and res.plan.poses, "no velocity profile"
        msg = h.latest("/planner/success_probability", "std_msgs/msg/Float64")
        assert msg is not None
        return msg.data

    proc = node_processes.start("planner", rt.FAST_PLANNER)
    h.wait_for_node("planner", 90.0, proc, READY["planner"])
    psi0 = psi()
    est = h.node.create_publisher(message_class("diagnostic_msgs/msg/DiagnosticArray"), "/uncertainty/estimate",
                                  LATCHED)
    try:
        est.publish(rt._estimate("0.01", "0.05"))  # a poor robot: a lower Psi{S}
        # the planner takes the estimate up in its own time: plans until one shows it
        psi1 = wait_until(lambda: (value := psi()) != psi0 and value, 30.0, "a plan for the published estimate")
        code = proc.stop(signal.SIGTERM)
        assert not clean_exit(proc, code), clean_exit(proc, code)
        proc.start()
        h.wait_for_node("planner", 90.0, proc, READY["planner"])
        try:
            wait_until(lambda: psi() == psi1, 30.0, "the restarted planner's plan for the latched estimate")
        except AssertionError:
            raise AssertionError(f"after a restart Psi = {psi()}, with the latest estimate {psi1} (none: {psi0})") \
                from None
    finally:
        h.node.destroy_publisher(est)


def test_puma_sim_restart_is_picked_up_by_recorder_and_estimator(harness, node_processes, tmp_path):
    """A puma_sim killed and started again (at another home, so that its poses are told apart by
    position: the recorder may need seconds to match a new publisher, and both clocks start at 0)."""
    from std_srvs.srv import Trigger

    from puma_uncertainty.bag.reader import read_messages

    h = harness
    bag = tmp_path / "bag"
    rec = node_processes.start("recorder", {"output": str(bag), "topics": ["/tool_pose"], "discovery_period": 0.1})
    est = node_processes.start("uncertainty_estimator", {})
    sim = node_processes.start("puma_sim", {})
    for proc in (rec, est, sim):
        h.wait_for_node(proc.name, 90.0, proc, READY[proc.name])
    wait_until(lambda: "/tool_pose" in h.subscriptions_of("recorder"), 30.0, "the recorder subscribed to /tool_pose")
    poses = Collector(h, {"/tool_pose": "geometry_msgs/msg/PoseWithCovarianceStamped"})
    status = Collector(h, {"/recorder/status": "diagnostic_msgs/msg/DiagnosticArray"})
    try:
        wait_until(lambda: poses.count("/tool_pose") >= 50 and _recorded(status, "/tool_pose") > 0, 30.0,
                   "tool_pose from puma_sim in the recorder (its ~/status)")
        first_home = _position(poses.since("/tool_pose")[-1])
        code = sim.stop(signal.SIGTERM)
        assert not clean_exit(sim, code), clean_exit(sim, code)
        sim.parameters["home"] = RESTART_HOME
        sim.start()
        h.wait_for_node("puma_sim", 90.0, sim, READY["puma_sim"])
        # the restart took seconds: the recorder has long taken what the first puma_sim sent
        recorded_before = _recorded(status, "/tool_pose")

        def both_took_the_restarted() -> bool:
            return (_recorded(status, "/tool_pose") >= recorded_before + 50
                    and sum(_moved(m, first_home) for m in poses.since("/tool_pose")) >= 50)
        try:
            wait_until(both_took_the_restarted, 30.0, "the restarted puma_sim's poses")
        except AssertionError:
            raise AssertionError(
                f"the recorder counts {_recorded(status, '/tool_pose') - recorded_before} tool_pose "
                f"since puma_sim's restart, this test received "
                f"{sum(_moved(m, first_home) for m in poses.since('/tool_pose'))}; the recorder's log:\n"
                f"{rec.stderr()[-3000:]}") from None
    finally:
        poses.close()
        status.close()
    assert est.alive() and rec.alive()
    res = h.call(Trigger, "/uncertainty_estimator/fit", timeout=30)
    assert res is not None, "the estimator stopped answering after puma_sim's restart"
    code = rec.stop(signal.SIGINT)
    assert not clean_exit(rec, code), clean_exit(rec, code)
    moved = [_moved(m, first_home) for _, _, _, m in read_messages(bag, ["/tool_pose"])]
    assert moved.count(False) >= 1, "no tool_pose recorded before the restart"
    assert moved.count(True) >= 50, f"the recorder holds {moved.count(True)} tool_pose of the restarted puma_sim"
    assert moved == sorted(moved), "poses of the two puma_sim runs are interleaved in the bag"


# The PUMA's home with the waist turned by 0.3 rad: the tool tip ~0.1 m away from the default's.
RESTART_HOME = [0.3, 0.7853981633974483, -3.141592653589793, 0.0, -0.7853981633974483, 0.0]


def _position(pose: Any) -> np.ndarray:
    p = pose.pose.pose.position
    return np.array([p.x, p.y, p.z])


def _moved(pose: Any, first_home: np.ndarray) -> bool:
    """Whether ``pose`` is 5 cm or more from the first home's tool tip (the sensor noise: 0.2 mm)."""
    return bool(np.linalg.norm(_position(pose) - first_home) > 0.05)


def _recorded(status: Collector, topic: str) -> int:
    """The messages of ``topic`` the recorder's latest ~/status counts."""
    from puma_uncertainty.ros.status import status_counts

    latest = status.since("/recorder/status")
    return status_counts(latest[-1] if latest else None).get(topic, 0)


def _sim_seconds(clock: Collector) -> float:
    """The latest /clock [s] ``clock`` received (0 before any)."""
    from puma_uncertainty.ros.conversions import to_seconds

    seen = clock.since("/clock")
    return to_seconds(seen[-1].clock) if seen else 0.0


def _drive(h: RosSession, sim, pub, clock: Collector, twist, seconds: float) -> list[str]:
    """``twist`` commanded for ``seconds`` of puma_sim's time (renewed at 20 Hz of this test's clock,
    within cmd_vel_timeout), then a stop, held for 0.5 s of sim time; the problems seen (puma_sim
    exiting is judged by the caller)."""
    def passed(t: float) -> bool:
        return not sim.alive() or _sim_seconds(clock) >= t

    start = _sim_seconds(clock)
    streamer = Streamer(h, pub, lambda i: twist, rate=20.0)
    try:
        wait_until(lambda: passed(start + seconds), 60.0, f"{seconds} s of sim time")
        streamer.stop()
        pub.publish(rt._twist())
        stop = _sim_seconds(clock)
        wait_until(lambda: passed(stop + 0.5), 60.0, "0.5 s of sim time at rest")
    except AssertionError as error:
        return [f"puma_sim's clock stopped: {error}"]
    finally:
        streamer.stop()
    return []


def test_puma_sim_physics_that_would_blow_up(harness, node_processes):
    """The fastest command into the table, then the block moved inside the arm."""
    import time

    from rcl_interfaces.msg import ParameterType
    from std_srvs.srv import Trigger

    h = harness
    problems: list[str] = []
    sim = node_processes.start("puma_sim", {"contact_stiffness": 1e8})
    h.wait_for_node("puma_sim", 90.0, sim, READY["puma_sim"])
    states = Collector(h, {"/joint_states": "sensor_msgs/msg/JointState",
                           "/ground_truth/tool_pose": "geometry_msgs/msg/PoseStamped",
                           "/wrist_wrench": "geometry_msgs/msg/WrenchStamped"})
    clock = Collector(h, {"/clock": "rosgraph_msgs/msg/Clock"})
    pub = h.node.create_publisher(message_class("geometry_msgs/msg/TwistStamped"), "/cmd_vel", 10)
    try:
        h.wait_matched(pub)
        wait_until(lambda: clock.count("/clock"), 30.0, "/clock")
        # 1. straight down into the table at the speed limit (and far above it), for 2 s
        problems += _drive(h, sim, pub, clock, rt._twist(linear_z=-1e6), 2.0)
        problems += _sim_state(sim, states, "after driving into the table")
        # 2. the block moved onto the tool (inside the arm) and the world rebuilt
        for name, value in (("block_position", [0.5963, -0.15005]), ("block_size", [0.4, 0.4, 0.6])):
            result = h.set_parameter("puma_sim", name, make_parameter_value(ParameterType.PARAMETER_DOUBLE_ARRAY,
                                                                            value))
            assert result is not None and result.successful, f"{name}: {result}"
        since = time.monotonic()
        res = h.call(Trigger, "/puma_sim/reset", timeout=30)
        if res is None:
            problems.append("~/reset with the block inside the arm did not answer")
        elif not res.success and not res.message:
            problems.append("~/reset refused the block inside the arm without a reason")
        drive = _drive(h, sim, pub, clock, rt._twist(linear_x=0.2), 1.5)
        errors = h.rosout.select("puma_sim", 40, None, since)
        state = drive + _sim_state(sim, states, "with the block inside the arm", since)
        if state and not errors:
            problems += state + ["... and no error says why"]
        # 3. world restored: it moves normally again
        for name, value in (("block_position", [0.85, -0.15]), ("block_size", [0.1, 0.1, 0.05])):
            h.set_parameter("puma_sim", name, make_parameter_value(ParameterType.PARAMETER_DOUBLE_ARRAY, value))
        try:
            rt.normal_request(h, "puma_sim")
        except AssertionError as error:
            problems.append(f"after restoring the world: {error}")
    finally:
        states.close()
        clock.close()
        h.node.destroy_publisher(pub)
    if sim.alive():
        problems += clean_exit(sim, sim.stop(signal.SIGINT))
    assert not problems, "\n- ".join(problems)


def _sim_state(sim, states, when, since=0.0) -> list[str]:
    out = []
    if not sim.alive():
        return [f"{when}: puma_sim died (exit {sim.proc.returncode}):\n{sim.stderr()[-3000:]}"]
    js = states.since("/joint_states", since)
    if not js:
        out.append(f"{when}: no joint_states")
    # pybullet enforces joint limits as soft constraints: pressed hard, a joint may overshoot by a
    # couple of mrad (seen: 2 mrad at joint_5 driving into the table); more is a broken state
    bad = rt.joints_within_limits(js, tol=5e-3)
    if bad:
        out.append(f"{when}: joint_states outside the limits or not finite: {bad[:5]}")
    nf = rt.non_finite_published(states)
    if nf:
        out.append(f"{when}: non-finite values published: {nf}")
    return out
