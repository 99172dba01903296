"""The Foxglove layout config/foxglove_layout.json: Foxglove's layout format, and only topics and frames
that the bag of `./dev run` holds.

Which topics that bag holds is derived from what records it: the suite's recorder takes every
topic it discovers (no topic list), and the topics come from the nodes the suite starts at the
root (puma_sim, planner, uncertainty_estimator) once they have published.  The test starts those
three nodes in-process, makes them publish what the suite's steps make them publish (a velocity
profile, a peg-in-hole plan) and requires every layout topic to have delivered a message, but
``/uncertainty/estimate``, which needs a control experiment: its publisher must exist (in the
suite the control step publishes the merged estimate there).  The frames the layout names must be
frames of those messages or links of the URDF on ``/robot_description`` (the recorder's ``/tf`` poses
every one of them).  With ``PUMA_UNCERTAINTY_RESULTS`` set to a results directory (e.g. of
``./dev run --small``), its bag is checked directly too: every layout topic with messages, every
layout frame in its ``/tf`` tree or a message's frame, and every URDF link under ``base_link``.
"""
from __future__ import annotations

import copy
import json
import os
from pathlib import Path

import numpy as np
import pytest
import yaml
from rclpy.parameter import Parameter
from ros_helpers import RosSession, wait_until

from puma_uncertainty.bag.reader import message_class
from puma_uncertainty.bag.foxglove_layout import check_layout, layout_frames, layout_topics, load_layout, missing_topics
from puma_uncertainty.paths import config_file
from puma_uncertainty.peg_in_hole import paper_setting as ps
from puma_uncertainty.ros.qos import LATCHED


def test_the_layout_is_a_foxglove_layout_and_reads_the_project_topics():
    layout = load_layout()
    assert layout_topics(layout) == {
        "/robot_description", "/fixture_markers", "/velocity_profile/markers", "/peg_in_hole/markers",
        "/tool_pose", "/ground_truth/tool_pose", "/wrist_wrench", "/ground_truth/wrist_wrench",
        "/uncertainty/estimate", "/planner/success_probability"}
    # the arm's panel follows base_link (the root of the recorder's /tf), the peg plan its C-space's frame
    assert layout_frames(layout) == {"base_link", "map"}
    assert layout["configById"]["3D!puma_world"]["followTf"] == "base_link"
    # f_max in the force panels is the planner's (config/planner.yaml): one number, stated twice
    f_max = yaml.safe_load(config_file("planner.yaml").read_text())["planner"]["ros__parameters"][
        "velocity_profile.f_max"]
    (rule,) = layout["configById"]["Indicator!f_max"]["rules"]
    assert float(rule["rawValue"]) == f_max and rule["operator"] == ">"
    assert f"f_max = {f_max:g} N" in layout["configById"]["Plot!wrist_force"]["foxglovePanelTitle"]


@pytest.mark.parametrize("damage", ["unplaced", "twice", "unknown", "type", "split", "path"])
def test_a_broken_layout_is_refused_with_the_reason(damage):
    layout = copy.deepcopy(load_layout())
    panels, mosaic = layout["configById"], layout["layout"]
    if damage == "unplaced":
        panels["Plot!extra"] = {"paths": []}
        expected = "configured but not placed: Plot!extra"
    elif damage == "twice":
        mosaic["first"]["second"] = "3D!puma_world"
        expected = "placed twice: 3D!puma_world"
    elif damage == "unknown":
        mosaic["first"]["second"] = "Plot!nowhere"
        expected = "placed but not configured"
    elif damage == "type":
        panels["Map!x"] = panels.pop("Table!estimate")
        mosaic["second"]["second"]["second"]["first"] = "Map!x"
        expected = "panel id 'Map!x'"
    elif damage == "split":
        mosaic["splitPercentage"] = 130
        expected = "splitPercentage=130"
    else:
        panels["Indicator!f_max"]["path"] = "wrist_wrench.wrench.force.z"
        expected = "expected '/topic.field...'"
    with pytest.raises(ValueError, match=expected.replace("(", r"\(").replace(")", r"\)")):
        check_layout(layout)
        layout_topics(layout)


ESTIMATE = "/uncertainty/estimate"


@pytest.fixture
def suite_nodes():
    """puma_sim, planner and uncertainty_estimator at the root, as the suite starts them, and a peer."""
    from puma_uncertainty.nodes.planner import Planner
    from puma_uncertainty.nodes.puma_sim import PumaSim
    from puma_uncertainty.nodes.uncertainty_estimator import UncertaintyEstimatorNode

    with RosSession("layout_test_peer") as session:
        context = session.context
        # real time: at real_time_factor 0 the simulation thread holds the GIL the planner's services need
        session.add(PumaSim(context=context, parameter_overrides=[Parameter("real_time_factor", value=1.0)]))
        session.add(Planner(context=context, parameter_overrides=[Parameter("peg_in_hole.n_samples", value=400),
                                                                  Parameter("peg_in_hole.n_grid", value=24),
                                                                  Parameter("peg_in_hole.executed_samples", value=200),
                                                                  Parameter("peg_in_hole.max_steps", value=3)]))
        session.add(UncertaintyEstimatorNode(context=context))
        yield session


def _call(session, service, request):
    from nav_msgs.srv import GetPlan

    answer = session.call(GetPlan, service, request, timeout=60.0)
    assert answer is not None, f"{service}: no answer"
    return answer


def test_every_layout_topic_is_published_by_the_suites_nodes(suite_nodes):
    from nav_msgs.srv import GetPlan

    session = suite_nodes
    peer = session.node
    wanted = layout_topics(load_layout())
    try:  # discovery: every topic announced, with its type
        wait_until(lambda: wanted <= set(dict(peer.get_topic_names_and_types())), 30.0, "the layout's topics")
    finally:
        graph = dict(peer.get_topic_names_and_types())
    assert wanted <= set(graph), sorted(wanted - set(graph))
    received: dict[str, int] = {t: 0 for t in wanted}
    frames: set[str] = set()

    def on_message(topic: str, message) -> None:
        received[topic] += 1
        frames.update(_frames(message))

    for topic in wanted:
        (kind,) = graph[topic]
        qos = LATCHED if all(i.qos_profile.durability == LATCHED.durability
                             for i in peer.get_publishers_info_by_topic(topic)) else 10
        peer.create_subscription(message_class(kind), topic, lambda m, t=topic: on_message(t, m), qos)
    # what the suite's steps make the planner do: plan a profile and a peg-in-hole path
    req = GetPlan.Request()
    for pose, z in ((req.start, 0.55), (req.goal, 0.45)):
        pose.header.frame_id = "base_link"
        pose.pose.position.x, pose.pose.position.z = 0.6, z
        pose.pose.orientation.w = 1.0
    assert _call(session, "/planner/plan_velocity_profile", req).plan.poses
    scene = ps.scene("notch")
    req = GetPlan.Request()
    req.start.pose.position.x, req.start.pose.position.y = (float(c) for c in scene.start)
    req.goal.pose.position.x, req.goal.pose.position.y = (float(c) for c in np.asarray(scene.goal_midpoint))
    assert _call(session, "/planner/plan_peg_in_hole", req).plan.poses
    # the estimate needs an experiment's lines: in the suite the control step publishes the merged one
    # there (control_step.py) as the estimator does after a fit; here its publisher and type must exist
    assert graph[ESTIMATE] == ["diagnostic_msgs/msg/DiagnosticArray"]
    assert peer.get_publishers_info_by_topic(ESTIMATE)
    silent = wanted - {ESTIMATE}
    try:
        wait_until(lambda: all(received[t] for t in silent), 30.0, "a message on every layout topic")
    finally:
        assert all(received[t] for t in silent), sorted(t for t in silent if received[t] == 0)
    assert layout_frames(load_layout()) <= frames, sorted(layout_frames(load_layout()) - frames)


def _frames(message) -> set[str]:
    """The frames a message names: its header's, its markers', and a URDF's links (what /tf will pose)."""
    import xml.etree.ElementTree as ET

    if hasattr(message, "header"):
        return {message.header.frame_id}
    if hasattr(message, "markers"):
        return {m.header.frame_id for m in message.markers}
    if isinstance(getattr(message, "data", None), str) and message.data.lstrip().startswith("<"):
        return {link.get("name") for link in ET.fromstring(message.data).findall("link")}
    return set()


RESULTS = os.environ.get("PUMA_UNCERTAINTY_RESULTS")


@pytest.mark.skipif(not RESULTS, reason="set PUMA_UNCERTAINTY_RESULTS to a results directory (./dev run) "
                                        "to check the layout against its bag")
def test_every_layout_topic_and_frame_is_in_the_bag_of_a_run():
    import xml.etree.ElementTree as ET

    from puma_uncertainty.bag.reader import OpenBag, read_messages, topics

    bag = Path(RESULTS) / "bag"
    layout = load_layout()
    assert not missing_topics(layout, topics(bag)), json.dumps(sorted(missing_topics(layout, topics(bag))))
    frames: set[str] = set()
    parents: dict[str, str] = {}
    with OpenBag(bag) as opened:  # rosbags decodes tf2_msgs, which rclpy cannot import here
        for _, _, _, message in opened.decode(["/tf", "/tf_static"]):
            for tf in message.transforms:
                parents[tf.child_frame_id] = tf.header.frame_id
    frames |= set(parents) | set(parents.values())
    for topic, _, _, message in read_messages(bag, sorted(layout_topics(layout) - {"/robot_description"})):
        frames |= _frames(message)
    assert layout_frames(layout) <= frames, sorted(layout_frames(layout) - frames)
    # the arm: every link of the recorded URDF is posed, in one tree under base_link
    (_, _, _, urdf), = read_messages(bag, ["/robot_description"])
    links = {link.get("name") for link in ET.fromstring(urdf.data).findall("link")}
    assert links - {"base_link"} == set(parents) and set(parents.values()) <= links
    for link in parents:
        while link in parents:
            link = parents[link]
        assert link == "base_link"
