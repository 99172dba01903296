"""Fuzzing (issue 9): every subscribed topic and every service of every node, from the ROS graph.

For each node (a subprocess, ``python -m puma_uncertainty.nodes.<name>``): its subscriptions and
services are read from the graph at run time (checked against a minimum list), then

* each subscribed topic gets ``n_messages`` generated messages (10^3 in CI; 10^5 in the long run,
  marked slow: ``./dev test test/test_robustness_fuzz.py -m slow``), a seeded mix of valid and invalid content
  (robustness_tools.Fuzzer: NaN, infinities, huge values, empty and mismatched arrays, unknown
  joint names, wrong or empty frame_ids, stamps in the past and the future), published reliably
  in acknowledged chunks;
* each service gets requests with every field bad in turn;

and after each batch the node must be alive, answer its normal request correctly, publish no
NaN on any of its topics (puma_sim: the arm within its joint limits), and have logged each kind of
rejection with a reason at least once (warnings are throttled, so: once per kind, with a probe
message for the kinds the fuzz did not happen to log).  At the end SIGINT stops it cleanly.
"""
from __future__ import annotations

import os
import signal
import time
import zlib
from collections import Counter

import pytest

pytest.importorskip("rclpy")
pytestmark = pytest.mark.ros

import robustness_tools as rt  # noqa: E402
from ros_helpers import Collector, RosSession, message_class, publish_paced, service_class, tracebacks, wait_until  # noqa: E402

SEED = int(os.environ.get("PUMA_UNCERTAINTY_FUZZ_SEED", "9"))
SKIP_TOPICS = {"/rosout", "/parameter_events"}
# set_parameters* are fuzzed by test_robustness_parameters.py (values by kind and range).
SKIP_SERVICE_SUFFIXES = ("/set_parameters", "/set_parameters_atomically")
MINIMUM = {
    "puma_sim": ({"/cmd_vel", "/joint_trajectory"}, {"/puma_sim/reset", "/puma_sim/set_paused"}),
    "uncertainty_estimator": ({"/cmd_vel", "/tool_pose"},
                              {"/uncertainty_estimator/fit", "/uncertainty_estimator/reset"}),
    "planner": ({"/uncertainty/estimate", "/peg_in_hole/belief"},
                {"/planner/plan_velocity_profile", "/planner/plan_peg_in_hole"}),
    "recorder": ({"/cmd_vel", "/joint_states"}, set()),
}
# the nodes' throttle periods of their rejection warnings [s]
THROTTLE = {"puma_sim": 1.0, "uncertainty_estimator": 5.0, "planner": 5.0, "recorder": 1.0}


@pytest.fixture(scope="module")
def harness():
    with RosSession("robustness_fuzz", rosout=True) as h:
        yield h


def node_parameters(node: str, tmp_path) -> dict:
    if node == "planner":
        return dict(rt.FAST_PLANNER)
    if node == "recorder":
        return {"output": str(tmp_path / "bag"), "discovery_period": 0.2}
    return {}


def check_state(h, node, proc, collector, problems, when):
    """After a batch: alive, normal request, no NaN published, the arm within its limits."""
    if not proc.alive():
        problems.append(f"{when}: {node} died (exit {proc.proc.returncode}):\n{proc.stderr()[-4000:]}")
        return False
    try:
        rt.normal_request(h, node)
    except AssertionError as error:
        problems.append(f"{when}: normal request failed: {error}")
    bad = rt.non_finite_published(collector)
    if bad:
        problems.append(f"{when}: non-finite values published: {bad}")
    for topic in ("/joint_states", "/ground_truth/joint_states"):
        if topic in collector.messages:
            out = rt.joints_within_limits(collector.since(topic))
            if out:
                problems.append(f"{when}: {topic} outside the joint limits: {out}")
    return proc.alive()


def fuzz_topics(h, node, subs, proc, collector, problems, n_messages):
    stats = {}
    for topic in sorted(set(subs) - SKIP_TOPICS):
        type_name = subs[topic]
        cls = message_class(type_name)
        fuzzer = rt.Fuzzer(SEED ^ zlib.crc32(f"{node}{topic}".encode()),
                           frames=("map",) if "belief" in topic else ("base_link",))
        valid = rt.valid_message(topic, type_name)
        kinds: Counter = Counter()

        def messages():
            for _ in range(n_messages):
                msg, k = fuzzer.message(cls, valid)
                kinds.update(k or ["valid"])
                yield msg

        pub = h.publisher_for(topic, type_name, node, depth=1000)
        try:
            h.wait_matched(pub)
            # acknowledged: in the node's reader before its normal request (a draining subscription
            # takes the whole backlog in the executor's cycle that serves the request)
            sent = publish_paced(pub, messages(), chunk=100)
        finally:
            h.node.destroy_publisher(pub)
        stats[topic] = (sent, dict(kinds))
        if not check_state(h, node, proc, collector, problems, f"after {sent} fuzzed messages on {topic}"):
            break
    return stats


def check_rejections_logged(h, node, proc, since, problems):
    """Each kind of rejection logged with a reason at least once (throttled: probe and wait)."""
    for probe in rt.probes(node):
        if h.rosout.select(node, 30, probe.reason, since):
            continue
        pub = h.publisher_for(probe.topic, _type_name(probe.build()), node, depth=10)
        try:
            h.wait_matched(pub)
            line = None
            # a throttled warning comes once per period: a probe each half second, for a period and more
            for _ in range(2 * int(THROTTLE[node]) + 20):
                pub.publish(probe.build())
                line = h.rosout.wait_for(probe.reason, node, timeout=0.5, since=since)
                if line is not None:
                    break
            if line is None:
                problems.append(f"{probe.kind} on {probe.topic}: no warning matching {probe.reason!r} "
                                f"(its warnings: {[ln.msg for ln in h.rosout.select(node, 30, None, since)][-5:]})")
        finally:
            h.node.destroy_publisher(pub)
    if not proc.alive():
        problems.append(f"{node} died during the rejection probes:\n{proc.stderr()[-4000:]}")


def _type_name(msg) -> str:
    module = type(msg).__module__.split(".")  # e.g. geometry_msgs.msg._twist_stamped
    return f"{module[0]}/msg/{type(msg).__name__}"


def fuzz_services(h, node, proc, problems):
    services = h.services_of(node)
    counts = {}
    for name, type_name in sorted(services.items()):
        if name.endswith(SKIP_SERVICE_SUFFIXES):
            continue
        cls = service_class(type_name)
        fuzzer = rt.Fuzzer(SEED ^ zlib.crc32(name.encode()), frames=("map",) if "peg" in name else ("base_link",))
        requests = list(fuzzer.every_field_bad(cls.Request, rt.valid_request(type_name, name), per_field=2))
        if not requests:  # no fields to spoil (Trigger) or only booleans: repeated calls
            requests = [("(none)", cls.Request(), "repeat") for _ in range(5)]
        counts[name] = len(requests)
        for path, request, kind in requests:
            res = h.call(cls, name, request, timeout=60.0)
            if res is None:
                problems.append(f"{name}: no answer to a request with {path} bad ({kind})"
                                + ("" if proc.alive() else f"; {node} died:\n{proc.stderr()[-4000:]}"))
                if not proc.alive():
                    return counts
                continue
            if type_name == "nav_msgs/srv/GetPlan":
                bad = [f for p in res.plan.poses for f in rt.non_finite_leaves(p)]
                if bad:
                    problems.append(f"{name}: {path} = {kind}: non-finite plan {bad[:3]}")
                if kind in ("nan", "inf") and ".position." in path and res.plan.poses:
                    problems.append(f"{name}: {path} = {kind}: a plan of {len(res.plan.poses)} poses, expected none")
    return counts


@pytest.mark.parametrize("n_messages", [1_000, pytest.param(100_000, marks=pytest.mark.slow)])
@pytest.mark.parametrize("node", ["puma_sim", "uncertainty_estimator", "planner", "recorder"])
def test_fuzz_topics_and_services(node, n_messages, harness, node_processes, tmp_path):
    h = harness
    problems: list[str] = []
    min_subs, min_services = MINIMUM[node]
    seeds = []
    if node == "recorder":  # topics for it to discover (and record)
        seeds = [h.node.create_publisher(message_class("geometry_msgs/msg/TwistStamped"), "/cmd_vel", 10),
                 h.node.create_publisher(message_class("sensor_msgs/msg/JointState"), "/joint_states", 10)]
    since = time.monotonic()
    proc = node_processes.start(node, node_parameters(node, tmp_path))
    h.wait_for_node(node, 90.0, proc, min_services)
    try:
        wait_until(lambda: min_subs <= set(h.subscriptions_of(node)), 30.0, f"{node}'s subscriptions")
    finally:
        subs = h.subscriptions_of(node)
    assert min_subs <= set(subs), f"{node} subscribes {sorted(subs)}, expected at least {sorted(min_subs)}"
    for pub in seeds:
        h.node.destroy_publisher(pub)
    publications = {t: ty for t, ty in h.publications_of(node).items() if t not in SKIP_TOPICS}
    collector = Collector(h, publications)
    try:
        stats = fuzz_topics(h, node, subs, proc, collector, problems, n_messages)
        if proc.alive():
            check_rejections_logged(h, node, proc, since, problems)
        if proc.alive():
            counts = fuzz_services(h, node, proc, problems)
            check_state(h, node, proc, collector, problems, "after the service requests")
        else:
            counts = {}
    finally:
        collector.close()
    print(f"\n{node}: topics {stats}\n{node}: service requests {counts}")
    if proc.alive():
        code = proc.stop(signal.SIGINT, timeout=20.0)
        if code != 0:
            problems.append(f"SIGINT: exit code {code}\n{proc.stderr()[-3000:]}")
        tb = tracebacks(proc.stdout())
        if tb:
            problems.append(f"tracebacks in the output of {node}:\n" + "\n".join(tb[:3]))
    assert not problems, f"{node}: {len(problems)} problem(s):\n- " + "\n- ".join(problems)
