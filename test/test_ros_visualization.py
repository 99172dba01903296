"""What RViz / Foxglove see: puma_sim's robot_description and fixture markers, the planner's plan markers.

References are independent of ros.markers: pybullet's own bodies (getBasePositionAndOrientation,
getCollisionShapeData), the URDF parsed as XML and checked as a kinematic tree, the plans as the services serve them, and
the std of the plan and contact models from their closed forms.
"""
from __future__ import annotations

import math
import threading
from pathlib import Path

import numpy as np
import pybullet as p
import pytest
import xml.etree.ElementTree as ET
from nav_msgs.srv import GetPlan
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from trajectory_msgs.msg import MultiDOFJointTrajectory
from visualization_msgs.msg import Marker, MarkerArray


from puma_uncertainty.peg_in_hole import paper_setting as ps
from puma_uncertainty.ros.markers import BAND_SIGMAS, FIXTURES_NS, NOMINAL_NS
from puma_uncertainty.ros.qos import LATCHED, SENSOR_STREAM
from ros_helpers import RosSession, wait_until


class Inbox:
    """The messages of some topics, by topic, in arrival order."""

    def __init__(self, node, topics: dict) -> None:
        self.lock = threading.Lock()
        self.messages: dict[str, list] = {t: [] for t in topics}
        for topic, (kind, qos) in topics.items():
            node.create_subscription(kind, topic, lambda m, t=topic: self._add(t, m), qos)

    def _add(self, topic, msg) -> None:
        with self.lock:
            self.messages[topic].append(msg)

    def wait(self, topic: str, count: int = 1, timeout: float = 30.0):
        def arrived():
            with self.lock:
                return len(self.messages[topic]) >= count and self.messages[topic][-1]
        return wait_until(arrived, timeout, f"{count} message(s) on {topic}")


def xyz(point) -> np.ndarray:
    return np.array([point.x, point.y, point.z])


def parse_urdf(text: str) -> ET.Element:
    """The URDF's <robot>, checked as a kinematic tree: every joint joins two declared links, each
    link is the child of at most one joint, and exactly one link (the root) is no joint's child."""
    robot = ET.fromstring(text)
    assert robot.tag == "robot"
    links = [link.get("name") for link in robot.findall("link")]
    assert len(links) == len(set(links)), "duplicate link names"
    children = [j.find("child").get("link") for j in robot.findall("joint")]
    for joint in robot.findall("joint"):
        assert {joint.find("parent").get("link"), joint.find("child").get("link")} <= set(links), joint.get("name")
    assert len(children) == len(set(children)), "a link with two parents"
    assert len([name for name in links if name not in children]) == 1, "not one root"
    return robot


def quat(q) -> np.ndarray:
    return np.array([q.x, q.y, q.z, q.w])


@pytest.mark.parametrize("robot", ["puma560", "ur5"])
def test_robot_description_is_the_urdf_and_names_every_published_joint(sim_harness, robot):
    h = sim_harness(topics=(), robot=robot, start_paused=True)
    inbox = Inbox(h.client, {"robot_description": (String, LATCHED), "joint_states": (JointState, SENSOR_STREAM)})
    text = inbox.wait("robot_description").data
    h.pause(False)
    names = list(inbox.wait("joint_states").name)
    urdf = parse_urdf(text)
    movable = {j.get("name") for j in urdf.findall("joint") if j.get("type") != "fixed"}
    assert names and set(names) <= movable and len(names) == len(movable)
    links = {link.get("name") for link in urdf.findall("link")}
    spec = h.node.spec
    assert {spec.base_link, spec.flange_link, spec.sensor_link, spec.tool_link} <= links
    assert links == set(spec.links)
    meshes = [m.get("filename") for m in urdf.iter("mesh")]
    assert (len(meshes) > 0) == (robot != "puma560")  # the PUMA is primitives, the UR5 meshes
    for uri in meshes:
        assert uri.startswith("file:///") and Path(uri[len("file://"):]).is_file(), uri


def test_an_arm_rooted_elsewhere_gets_the_base_frame_above_its_root():
    from puma_uncertainty.robot.arms import resolve_arm
    from puma_uncertainty.ros.robot_description import robot_description

    spec = resolve_arm("panda")
    assert spec.base_link == "panda_link0"
    urdf = parse_urdf(robot_description(spec))
    children = {j.find("child").get("link") for j in urdf.findall("joint")}
    assert [link.get("name") for link in urdf.findall("link") if link.get("name") not in children] == ["base_link"]
    (joint,) = [j for j in urdf.findall("joint") if j.find("parent").get("link") == "base_link"]
    origin = joint.find("origin")
    at_root = origin is None or all(float(v) == 0.0 for key in ("xyz", "rpy")
                                    for v in (origin.get(key) or "0 0 0").split())
    assert joint.get("type") == "fixed" and joint.find("child").get("link") == "panda_link0" and at_root
    assert [j.get("name") for j in urdf.findall("joint") if j.get("type") != "fixed"] == list(spec.joint_names)


def _bodies(sim):
    """(position, quaternion, collision dims or None) of every fixture body, in creation order, from pybullet."""
    out = []
    for body in sorted(sim._fixture_bodies):
        pos, orn = p.getBasePositionAndOrientation(body, physicsClientId=sim._cid)
        shape = p.getCollisionShapeData(body, -1, physicsClientId=sim._cid)[0]
        dims = np.array(shape[3]) if shape[2] == p.GEOM_BOX else None
        out.append((np.array(pos), np.array(orn), dims))
    return out


def _check_against_pybullet(h, array: MarkerArray) -> None:
    assert array.markers[0].action == Marker.DELETEALL
    true = [m for m in array.markers if m.ns == FIXTURES_NS]
    nominal = [m for m in array.markers if m.ns == NOMINAL_NS]
    bodies = _bodies(h.node.sim)
    assert len(true) == len(nominal) == len(bodies) > 3  # table, block, and the hole's prisms
    offsets = {s.name: s.offset for s in h.node.sim.fixtures()}
    for m, n, (pos, orn, dims) in zip(true, nominal, bodies):
        assert m.header.frame_id == "base_link"
        assert np.max(np.abs(xyz(m.pose.position) - pos)) < 1e-9
        assert np.max(np.abs(quat(m.pose.orientation) - orn)) < 1e-9
        if dims is not None:
            assert m.type == Marker.CUBE and np.max(np.abs(xyz(m.scale) - dims)) < 1e-9
        else:
            assert m.type == Marker.TRIANGLE_LIST and len(m.points) == 8 * 3
        assert m.text == n.text
        assert np.max(np.abs(xyz(m.pose.position) - offsets[m.text] - xyz(n.pose.position))) < 1e-12
        assert np.linalg.norm(offsets[m.text]) > 1e-4  # sigma_w0 = 1 cm: the world moved


def test_fixture_markers_are_where_pybullet_has_the_bodies_after_each_reset(sim_harness):
    h = sim_harness(topics=(), start_paused=True, sigma_w0=0.01, seed=5)
    inbox = Inbox(h.client, {"fixture_markers": (MarkerArray, LATCHED)})
    start = inbox.wait("fixture_markers")  # latched: the world drawn at start-up
    _check_against_pybullet(h, start)
    h.reset()
    first = inbox.wait("fixture_markers", 2)
    _check_against_pybullet(h, first)
    h.reset()
    second = inbox.wait("fixture_markers", 3)
    _check_against_pybullet(h, second)
    assert xyz(first.markers[1].pose.position).tolist() != xyz(second.markers[1].pose.position).tolist()


@pytest.fixture
def planner():
    from puma_uncertainty.nodes.planner import Planner

    with RosSession("visualization_test_peer", threads=1) as session:
        node = session.add(Planner(context=session.context, parameter_overrides=[
            Parameter("peg_in_hole.n_samples", value=400), Parameter("peg_in_hole.n_grid", value=24)]))
        yield node, session


def plan(session, service: str, request):
    answer = session.call(GetPlan, service, request, timeout=60.0)
    assert answer is not None, f"{service}: no answer"
    return answer


def test_peg_in_hole_markers_are_the_served_plan(planner):
    node, session = planner
    inbox = Inbox(session.node, {"peg_in_hole/markers": (MarkerArray, LATCHED)})
    scene = ps.scene("notch")
    req = GetPlan.Request()
    req.start.pose.position.x, req.start.pose.position.y = (float(c) for c in scene.start)
    req.goal.pose.position.x, req.goal.pose.position.y = (float(c) for c in scene.goal_midpoint)
    poses = plan(session, "/planner/plan_peg_in_hole", req).plan.poses
    assert len(poses) >= 2
    array = inbox.wait("peg_in_hole/markers")
    served = np.array([[q.pose.position.x, q.pose.position.y, 0.0] for q in poses])
    by_ns: dict[str, list[Marker]] = {}
    for m in array.markers[1:]:
        by_ns.setdefault(m.ns, []).append(m)
    for ns in ("peg_in_hole/path", "peg_in_hole/waypoints"):
        (m,) = by_ns[ns]
        assert np.array_equal(np.array([xyz(q) for q in m.points]), served)
        assert m.header.frame_id == poses[0].header.frame_id
    # circle k: radius sqrt(sigma_c^2 + k sigma_m^2 v dt), the plan's open-loop std at waypoint k
    model = node.peg_in_hole.model()
    circles = sorted(by_ns["peg_in_hole/uncertainty"], key=lambda m: m.id)
    assert len(circles) == len(served)
    for k, (circle, centre) in enumerate(zip(circles, served)):
        expected = math.sqrt(model.sigma_0 ** 2 + k * model.sigma_m ** 2 * model.v * model.dt)
        radii = np.linalg.norm(np.array([xyz(q) for q in circle.points]) - centre, axis=1)
        assert np.max(np.abs(radii - expected)) < 1e-12 * max(1.0, expected)
    (edge,) = by_ns["peg_in_hole/goal_edge"]
    assert np.array_equal(np.array([xyz(q)[:2] for q in edge.points]), scene.goal)


def test_velocity_profile_markers_are_the_served_profile(planner):
    node, session = planner
    inbox = Inbox(session.node, {"velocity_profile/markers": (MarkerArray, LATCHED),
                           "velocity_profile": (MultiDOFJointTrajectory, LATCHED)})
    start, goal = np.array([0.6, -0.1, 0.55]), np.array([0.6, -0.1, 0.45])
    req = GetPlan.Request()
    for pose, x in ((req.start, start), (req.goal, goal)):
        pose.header.frame_id = "base_link"
        pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = (float(c) for c in x)
        pose.pose.orientation.w = 1.0
    poses = plan(session, "/planner/plan_velocity_profile", req).plan.poses
    assert len(poses) > 10
    array = inbox.wait("velocity_profile/markers")
    traj = inbox.wait("velocity_profile")
    (line,) = [m for m in array.markers if m.ns == "velocity_profile/approach"]
    (band,) = [m for m in array.markers if m.ns == "velocity_profile/contact_band"]
    assert line.header.frame_id == band.header.frame_id == "base_link"
    served = np.array([xyz(q.pose.position) for q in poses])
    assert np.max(np.abs(np.array([xyz(q) for q in line.points]) - served)) < 1e-12
    speeds = np.array([np.linalg.norm(xyz(pt.velocities[0].linear)) for pt in traj.points])
    v_max = node.get_parameter("velocity_profile.v_max").value
    assert speeds.max() > 0.1 * v_max  # the colours span something
    assert np.max(np.abs(np.array([c.r for c in line.colors]) - speeds / v_max)) < 1e-6  # float32 colours
    # the band: centred on the nominal contact, +-3 std of N(d, sigma_w0^2) (no estimate yet: robot sigmas 0)
    sigma_w0 = node.get_parameter("velocity_profile.sigma_w0").value
    assert np.max(np.abs(xyz(band.pose.position) - goal)) < 1e-12
    assert abs(band.scale.x - 2 * BAND_SIGMAS * sigma_w0) < 1e-12
    down = np.array([0.0, 0.0, -1.0])  # the band's x axis along the approach
    q = quat(band.pose.orientation)
    x_axis = np.array([1 - 2 * (q[1] ** 2 + q[2] ** 2), 2 * (q[0] * q[1] + q[2] * q[3]),
                       2 * (q[0] * q[2] - q[1] * q[3])])
    assert np.max(np.abs(x_axis - down)) < 1e-12
