"""urdf/puma560.urdf against the published PUMA-560 tables, checked with pybullet and as plain XML.

The reference values below are typed in from ../shared/reference/puma560.md, and the DH chain and
the gravity load are computed here independently of puma_uncertainty.robot.kinematics, so a wrong
number in puma560.py, a wrong frame conversion in urdf_writer.py or a stale committed URDF fails.
"""
from __future__ import annotations

import itertools
import math
import xml.etree.ElementTree as ET

import numpy as np
import pybullet as pb
import pytest

from puma_uncertainty.paths import urdf_file
from puma_uncertainty.robot import puma560 as P
from puma_uncertainty.robot import urdf_writer

from pybullet_puma import REPO_URDF, link_pose, puma_client, set_q  # noqa: E402

# --- The reference tables (puma560.md), typed in again on purpose --------------------------------
DEG = math.pi / 180.0
REF_DH = np.array([  # a, d, alpha, lower, upper
    [0.0, 0.67183, math.pi / 2, -160 * DEG, 160 * DEG],
    [0.4318, 0.0, 0.0, -45 * DEG, 225 * DEG],
    [0.0203, 0.15005, -math.pi / 2, -225 * DEG, 45 * DEG],
    [0.0, 0.4318, math.pi / 2, -110 * DEG, 170 * DEG],
    [0.0, 0.0, -math.pi / 2, -100 * DEG, 100 * DEG],
    [0.0, 0.0, 0.0, -266 * DEG, 266 * DEG],
])
REF_MASS = np.array([0.0, 17.4, 4.8, 0.82, 0.34, 0.09])  # link 1: none published
REF_COM = np.array([  # in DH frame i
    [0.0, 0.0, 0.0], [-0.3638, 0.006, 0.2275], [-0.0203, -0.0141, 0.070],
    [0.0, 0.019, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.032],
])
REF_NAMED = {
    "qz": [0, 0, 0, 0, 0, 0],
    "qr": [0, math.pi / 2, -math.pi / 2, 0, 0, 0],
    "qs": [0, 0, -math.pi / 2, 0, 0, 0],
    "qn": [0, math.pi / 4, -math.pi, 0, math.pi / 4, 0],
}
# The model's payload beyond the wrist centre (its own declaration, not from the reference):
# sensor body 0.255 kg centred 0.05625 + 0.0333/2 along z6, tool 0.25 kg centred 0.08955 + 0.05.
REF_PAYLOAD = [(0.255, 0.05625 + 0.0333 / 2), (0.25, 0.05625 + 0.0333 + 0.05)]
REF_TOOL0 = 0.05625 + 0.0333 + 0.1

LINK_NAMES = ["link_1", "link_2", "link_3", "link_4", "link_5", "link_6", "flange", "ft_sensor", "tool0"]
JOINT_NAMES = ["joint_1", "joint_2", "joint_3", "joint_4", "joint_5", "joint_6",
               "flange_joint", "ft_sensor_joint", "tool0_joint"]


def ref_dh(a: float, d: float, alpha: float, theta: float) -> np.ndarray:
    """Rz(theta) Tz(d) Tx(a) Rx(alpha), written out as the product of the four factors."""
    rz = np.eye(4)
    rz[:2, :2] = [[math.cos(theta), -math.sin(theta)], [math.sin(theta), math.cos(theta)]]
    tz = np.eye(4)
    tz[2, 3] = d
    tx = np.eye(4)
    tx[0, 3] = a
    rx = np.eye(4)
    rx[1:3, 1:3] = [[math.cos(alpha), -math.sin(alpha)], [math.sin(alpha), math.cos(alpha)]]
    return rz @ tz @ tx @ rx


def ref_frames(q: np.ndarray) -> list[np.ndarray]:
    """DH frames 0..6 in the base frame from the reference table."""
    frames = [np.eye(4)]
    for row, th in zip(REF_DH, q):
        frames.append(frames[-1] @ ref_dh(row[0], row[1], row[2], th))
    return frames


def ref_gravity(q: np.ndarray) -> np.ndarray:
    """Holding torque -sum_k J_com,k^T m_k g from the reference masses/COMs (+ the payload)."""
    g = np.array([0.0, 0.0, -9.81])
    f = ref_frames(q)
    bodies = [(REF_MASS[i], (f[i + 1] @ np.append(REF_COM[i], 1.0))[:3], i) for i in range(6)]
    bodies += [(m, (f[6] @ np.array([0, 0, dz, 1.0]))[:3], 5) for m, dz in REF_PAYLOAD]
    tau = np.zeros(6)
    for m, c, link in bodies:
        jac = np.zeros((3, 6))
        for j in range(link + 1):
            jac[:, j] = np.cross(f[j][:3, 2], c - f[j][:3, 3])
        tau -= jac.T @ (m * g)
    return tau


def rot_angle(r1: np.ndarray, r2: np.ndarray) -> float:
    """Angle of r1^T r2 [rad]: atan2 of its sine (skew part) and cosine (trace), exact near 0."""
    m = r1.T @ r2
    s = 0.5 * np.linalg.norm([m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]])
    return float(math.atan2(s, (np.trace(m) - 1.0) / 2.0))


def configs() -> list[np.ndarray]:
    rng = np.random.default_rng(20240601)
    qs = [np.array(q, dtype=float) for q in REF_NAMED.values()]
    qs += list(rng.uniform(REF_DH[:, 3], REF_DH[:, 4], size=(24, 6)))
    return qs


@pytest.fixture(scope="module")
def sim():
    with puma_client() as (cid, body):
        yield cid, body


# --- tables ---------------------------------------------------------------------------------------

def test_tables_match_reference():
    np.testing.assert_allclose(np.column_stack([P.DH_A, P.DH_D, P.DH_ALPHA, P.Q_LOWER, P.Q_UPPER]),
                               REF_DH, atol=1e-12)
    np.testing.assert_allclose([l.mass for l in P.PUBLISHED_LINKS], REF_MASS)
    np.testing.assert_allclose([l.com for l in P.LINKS], REF_COM)
    np.testing.assert_allclose([l.mass for l in P.LINKS[1:]], REF_MASS[1:])
    assert P.LINKS[0].mass > 0 and P.LINKS[0].inertia[1] == pytest.approx(0.35)
    for name, q in REF_NAMED.items():
        np.testing.assert_allclose(P.NAMED_CONFIGURATIONS[name], q, atol=1e-15)
    assert P.TOOL_OFFSET == pytest.approx(REF_TOOL0)
    np.testing.assert_allclose([(m, dz) for _, m, dz in P.PAYLOAD], REF_PAYLOAD)


# --- kinematics in pybullet -----------------------------------------------------------------------

def test_joint_and_link_layout(sim):
    cid, body = sim
    assert pb.getNumJoints(body, physicsClientId=cid) == len(JOINT_NAMES)
    assert pb.getBodyInfo(body, physicsClientId=cid)[0].decode() == "base_link"
    for j, (jn, ln) in enumerate(zip(JOINT_NAMES, LINK_NAMES)):
        info = pb.getJointInfo(body, j, physicsClientId=cid)
        assert info[1].decode() == jn and info[12].decode() == ln
        assert info[2] == (pb.JOINT_REVOLUTE if j < 6 else pb.JOINT_FIXED)
        assert info[16] == j - 1  # a serial chain
        if j < 6:
            assert info[8] == pytest.approx(REF_DH[j, 3]) and info[9] == pytest.approx(REF_DH[j, 4])
            assert info[10] == pytest.approx(P.EFFORT_LIMIT[j]) and info[11] == pytest.approx(P.VELOCITY_LIMIT[j])


def test_link6_is_dh_frame_6(sim):
    for q in configs():
        set_q(sim, q)
        want, got = ref_frames(q)[6], link_pose(sim, 5)
        assert np.linalg.norm(got[:3, 3] - want[:3, 3]) < 1e-6, q
        assert rot_angle(got[:3, :3], want[:3, :3]) < 1e-6, q


def test_tool_frames_along_z6(sim):
    for q in configs()[:8]:
        set_q(sim, q)
        f6 = ref_frames(q)[6]
        for index, dz in ((6, 0.05625), (7, 0.05625 + 0.0333), (8, REF_TOOL0)):
            got = link_pose(sim, index)
            np.testing.assert_allclose(got[:3, 3], f6[:3, 3] + dz * f6[:3, 2], atol=1e-6)
            assert rot_angle(got[:3, :3], f6[:3, :3]) < 1e-6


def test_sanity_values(sim):
    set_q(sim, REF_NAMED["qz"])
    np.testing.assert_allclose(link_pose(sim, 5)[:3, 3], [0.4521, -0.15005, 1.1036], atol=5e-5)
    set_q(sim, REF_NAMED["qr"])
    np.testing.assert_allclose(link_pose(sim, 5)[:3, 3], [0.0203, -0.15005, 1.5354], atol=5e-5)


# --- dynamics in pybullet -------------------------------------------------------------------------

def test_gravity_inverse_dynamics(sim):
    cid, body = sim
    pb.setGravity(0, 0, -9.81, physicsClientId=cid)
    for q in configs()[:12]:
        tau = pb.calculateInverseDynamics(body, [float(v) for v in q], [0.0] * 6, [0.0] * 6,
                                          physicsClientId=cid)
        np.testing.assert_allclose(tau, ref_gravity(q), atol=1e-3, err_msg=str(q))


def test_masses_and_inertias_reach_pybullet(sim):
    """Every tensor is physically realisable, so pybullet keeps it (it zeroes bad ones)."""
    cid, body = sim
    for j in range(-1, len(LINK_NAMES)):
        mass, _, diag = pb.getDynamicsInfo(body, j, physicsClientId=cid)[:3]
        name = "base_link" if j < 0 else LINK_NAMES[j]
        if name in ("base_link", "tool0"):
            assert mass == 0.0
            continue
        if j < 6:
            want_mass, moments = P.LINKS[j].mass, sorted(P.LINKS[j].inertia)
        else:
            part = {"flange": P.FT_SENSOR, "ft_sensor": P.TOOL}[name]
            want_mass, moments = part.mass, sorted(part.inertia())
        assert mass == pytest.approx(want_mass)
        assert sorted(diag) == pytest.approx(moments, rel=1e-9), name
        a, b, c = moments
        assert a + b >= c > 0, name
    # what lies beyond ft_sensor_joint is the tool alone
    assert pb.getDynamicsInfo(body, 7, physicsClientId=cid)[0] == pytest.approx(P.TOOL.mass)


def test_link_inertials_converted_to_urdf_frames():
    """COM/inertia in URDF frame L_i, mapped by D_i = Tz(d) Tx(a) Rx(alpha), equal the DH-frame data."""
    for i in range(1, 7):
        mass, com, inertia = urdf_writer.link_inertial(i)
        a, d, alpha = REF_DH[i - 1, :3]
        d_i = ref_dh(a, d, alpha, 0.0)
        r = d_i[:3, :3]
        np.testing.assert_allclose(r.T @ (com - d_i[:3, 3]), REF_COM[i - 1], atol=1e-12)
        np.testing.assert_allclose(r.T @ inertia @ r, np.diag(P.LINKS[i - 1].inertia), atol=1e-12)


def test_no_self_collision_at_named_configs():
    cid = pb.connect(pb.DIRECT)
    try:
        body = pb.loadURDF(str(REPO_URDF), useFixedBase=True, flags=pb.URDF_USE_SELF_COLLISION,
                           physicsClientId=cid)
        links = range(-1, pb.getNumJoints(body, physicsClientId=cid))
        parent = {j: pb.getJointInfo(body, j, physicsClientId=cid)[16] for j in links if j >= 0}
        for name, q in REF_NAMED.items():
            for j, v in enumerate(q):
                pb.resetJointState(body, j, v, physicsClientId=cid)
            pb.performCollisionDetection(physicsClientId=cid)
            for a, b in itertools.combinations(links, 2):
                if parent.get(b) == a:
                    continue  # pybullet never collides a parent with its child
                close = pb.getClosestPoints(body, body, 0.002, a, b, physicsClientId=cid)
                assert not close, f"{name}: links {a} and {b} within 2 mm"
            assert not pb.getContactPoints(body, body, physicsClientId=cid), name
    finally:
        pb.disconnect(cid)


# --- the file itself ------------------------------------------------------------------------------

def test_committed_urdf_is_generated():
    assert REPO_URDF.read_text() == urdf_writer.urdf_text(), (
        "urdf/puma560.urdf is stale: run python -m puma_uncertainty.robot.urdf_writer > urdf/puma560.urdf")


def test_installed_urdf_is_the_committed_one():
    assert urdf_file("puma560.urdf").read_text() == REPO_URDF.read_text()


def test_urdf_parses_as_the_urdf_spec_says():
    """The URDF's own structure, read as plain XML (pybullet is lenient: it fills in what is missing)."""
    root = ET.parse(REPO_URDF).getroot()
    links = {e.get("name"): e for e in root.findall("link")}
    joints = {e.get("name"): e for e in root.findall("joint")}
    assert set(links) == {"base_link", *LINK_NAMES}
    children = {j.find("child").get("link") for j in joints.values()}
    assert set(links) - children == {"base_link"}  # one tree, rooted at base_link
    revolute = [name for name, j in joints.items() if j.get("type") == "revolute"]
    assert revolute == JOINT_NAMES[:6]
    for j, name in enumerate(JOINT_NAMES[:6]):
        limit = joints[name].find("limit")
        assert float(limit.get("lower")) == pytest.approx(REF_DH[j, 3])
        assert float(limit.get("upper")) == pytest.approx(REF_DH[j, 4])
        assert float(limit.get("velocity")) > 0 and float(limit.get("effort")) > 0
    assert joints["ft_sensor_joint"].find("parent").get("link") == "flange"
    assert joints["ft_sensor_joint"].find("child").get("link") == "ft_sensor"
    for name in LINK_NAMES[:-1]:
        link = links[name]
        assert link.find("visual") is not None and link.find("collision") is not None, name
        assert link.find("visual/material") is not None, name


def test_link_index_out_of_range():
    with pytest.raises(ValueError, match="link index"):
        urdf_writer.link_inertial(7)
