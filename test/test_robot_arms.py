"""Any arm: resolve_arm (PUMA-560, example-robot-data arms, URDF paths) and ArmKinematics."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pybullet as pb
import pytest

from puma_uncertainty.robot import kinematics as K
from puma_uncertainty.robot import puma560 as P
from puma_uncertainty.robot.arm_kinematics import (
    ArmKinematics,
    check_lines,
    find_start_positions,
    kinematics_for,
)
from puma_uncertainty.robot.arm_spec import START_LABELS
from puma_uncertainty.robot.arms import (
    example_robot_data_dir,
    known_robots,
    resolve_arm,
)

ARMS = ["puma560", "ur5", "panda", "ur10"]
G = 9.81


@pytest.fixture(scope="module", params=ARMS)
def arm(request):
    spec = resolve_arm(request.param)
    with ArmKinematics(spec) as kin:
        yield spec, kin


@pytest.fixture(scope="module")
def puma():
    spec = resolve_arm("puma560")
    with ArmKinematics(spec) as kin:
        yield spec, kin


def _load(urdf: Path):
    cid = pb.connect(pb.DIRECT)
    body = pb.loadURDF(str(urdf), useFixedBase=True, flags=pb.URDF_USE_INERTIA_FROM_FILE,
                       physicsClientId=cid)
    return cid, body


# --- resolving -----------------------------------------------------------------------------------

def test_known_robots_listed():
    assert {"puma560", "ur5", "panda"} <= set(known_robots())


def test_spec_fields(arm):
    spec, _ = arm
    assert spec.urdf.is_file()
    assert spec.sensor_joint == "ft_sensor_joint" and spec.sensor_link == "ft_sensor"
    assert spec.tool_link == "tool0"
    assert {spec.base_link, spec.flange_link, "ft_sensor", "tool0"} <= set(spec.links)
    n = spec.n_joints
    assert n == (7 if spec.name == "panda" else 6)
    for arr in (spec.lower, spec.upper, spec.velocity_limit, spec.effort_limit, spec.home):
        assert len(arr) == n
    assert np.all(spec.lower_array < spec.upper_array) and np.all(spec.velocity_array > 0)
    assert spec.within_limits(spec.home)
    assert spec.tool_mass == pytest.approx(P.TOOL.mass)
    assert len(spec.start_positions) == len(START_LABELS) == 3
    if spec.name != "puma560":  # processed copies: every mesh resolved to an existing file
        text = spec.urdf.read_text()
        assert "package://" not in text
        assert str(example_robot_data_dir()) in text


def test_puma_spec_matches_the_model():
    spec = resolve_arm("puma560")
    assert spec.joint_names == P.JOINT_NAMES
    assert (spec.base_link, spec.flange_link) == ("base_link", "flange")
    np.testing.assert_allclose(spec.lower, P.Q_LOWER)
    np.testing.assert_allclose(spec.upper, P.Q_UPPER)
    np.testing.assert_allclose(spec.velocity_limit, P.VELOCITY_LIMIT)


def test_processed_urdf_is_cached_by_content(tmp_path):
    a = resolve_arm("ur5", cache_dir=tmp_path)
    b = resolve_arm("ur5", cache_dir=tmp_path)
    assert a.urdf == b.urdf and a.urdf.parent == tmp_path
    assert len(list(tmp_path.iterdir())) == 1


def test_panda_hand_replaced_by_the_tool():
    spec = resolve_arm("panda")
    assert spec.flange_link == "panda_link8"
    assert not {"panda_hand", "panda_leftfinger", "panda_rightfinger"} & set(spec.links)


def test_ur_tool0_renamed_flange():
    spec = resolve_arm("ur5")
    assert spec.base_link == "base_link" and spec.flange_link == "flange"
    assert "world" not in spec.links


# --- pybullet: frames, chain, the F/T sensor -----------------------------------------------------

def test_pybullet_frames_chain_and_sensor_weight(arm):
    """Loads; the frames exist; the chain is the spec's; at home the sensor weighs the tool."""
    spec, _ = arm
    cid, body = _load(spec.urdf)
    try:
        assert pb.getBodyInfo(body, physicsClientId=cid)[0].decode() == spec.base_link
        links, joints = {}, {}
        movable = []
        for j in range(pb.getNumJoints(body, physicsClientId=cid)):
            info = pb.getJointInfo(body, j, physicsClientId=cid)
            links[info[12].decode()] = j
            joints[info[1].decode()] = (j, info)
            if info[2] != pb.JOINT_FIXED:
                assert info[2] == pb.JOINT_REVOLUTE
                movable.append(info[1].decode())
        assert {spec.flange_link, "ft_sensor", "tool0"} <= set(links)
        assert movable == list(spec.joint_names)
        for k, name in enumerate(spec.joint_names):
            info = joints[name][1]
            assert info[8] == pytest.approx(spec.lower[k]) and info[9] == pytest.approx(spec.upper[k])
        sj, sinfo = joints[spec.sensor_joint]
        assert sinfo[2] == pb.JOINT_FIXED and sinfo[12].decode() == spec.sensor_link

        pb.setGravity(0, 0, -G, physicsClientId=cid)
        idx = [joints[n][0] for n in spec.joint_names]
        for j, v in zip(idx, spec.home):
            pb.resetJointState(body, j, v, 0.0, physicsClientId=cid)
        pb.setJointMotorControlArray(body, idx, pb.VELOCITY_CONTROL, targetVelocities=[0.0] * len(idx),
                                     forces=[1e5] * len(idx), physicsClientId=cid)
        pb.enableJointForceTorqueSensor(body, sj, True, physicsClientId=cid)
        for _ in range(10):  # the reading of the very first step is a few mN off (warm start)
            pb.stepSimulation(physicsClientId=cid)
        wrench = np.array(pb.getJointState(body, sj, physicsClientId=cid)[2])
        # The tool points down: its weight lies along the sensor's z axis, no moment.
        assert np.linalg.norm(wrench[:3]) == pytest.approx(spec.tool_mass * G, abs=1e-3)
        assert abs(abs(wrench[2]) - spec.tool_mass * G) < 1e-3
        assert np.linalg.norm(wrench[3:]) < 1e-3
    finally:
        pb.disconnect(cid)


def test_home_points_the_tool_down(arm):
    spec, kin = arm
    r = kin.tool_down_rotation()
    np.testing.assert_allclose(r[:, 2], [0.0, 0.0, -1.0], atol=1e-6)
    np.testing.assert_allclose(spec.tool_down_rotation, kin.fk(spec.home_array)[:3, :3], atol=1e-6)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)


# --- start positions -----------------------------------------------------------------------------

def test_start_positions_reachable_with_lines(arm):
    """Each start: tool down, 0.14 m lines in 16 directions reachable (IK < 1e-5 m, in limits)."""
    spec, kin = arm
    p_home = kin.fk(spec.home_array)[:3, 3]
    radii = []
    for label in START_LABELS:
        p = spec.start_position(label)
        assert p[2] == pytest.approx(p_home[2], abs=1e-3)
        res = kin.start_configuration(p)
        assert res.success and kin.within_limits(res.q), label
        np.testing.assert_allclose(kin.fk(res.q)[:3, 2], [0.0, 0.0, -1.0], atol=1e-6)
        check = check_lines(kin, p, length=0.14, directions=16, tol=1e-5)
        assert check.ok, (label, check.failures)
        assert check.worst_position_error < 1e-5
        radii.append(math.hypot(p[0], p[1]))
    assert radii[0] + 0.05 < radii[1] < radii[2] - 0.05  # inner, middle, outer: distinct


def test_lines_check_can_fail(puma):
    """A start too close to the outer boundary fails the check (so the check means something)."""
    spec, kin = puma
    outer = spec.start_position("outer")
    u = np.array([outer[0], outer[1], 0.0]) / math.hypot(outer[0], outer[1])
    assert not check_lines(kin, outer + 0.15 * u).ok


def test_lines_check_on_the_dh_back_end():
    """check_lines through the interface on the PUMA's DH model: passes at a start position, fails
    too close to the outer boundary, as on pybullet."""
    spec = resolve_arm("puma560")
    dh = kinematics_for(spec)
    assert check_lines(dh, spec.start_position("middle"), directions=4).ok
    outer = spec.start_position("outer")
    u = np.array([outer[0], outer[1], 0.0]) / math.hypot(outer[0], outer[1])
    assert not check_lines(dh, outer + 0.15 * u, directions=4).ok


@pytest.mark.parametrize("name", ["puma560"])
def test_table_start_positions_are_recomputed(name):
    spec = resolve_arm(name)
    with ArmKinematics(spec) as kin:
        found = find_start_positions(kin)
    np.testing.assert_allclose(found, spec.start_positions, atol=1.5e-3)


# --- ArmKinematics against the PUMA DH model -----------------------------------------------------

def _configs(n: int = 12) -> np.ndarray:
    rng = np.random.default_rng(7)
    return rng.uniform(P.Q_LOWER, P.Q_UPPER, size=(n, 6))


def test_puma_fk_matches_dh(puma):
    _, kin = puma
    for q in _configs():
        np.testing.assert_allclose(kin.fk(q), K.tool_pose(q), atol=1e-6)
        np.testing.assert_allclose(kin.fk(q, "link_6"), K.wrist_pose(q), atol=1e-6)


def test_puma_jacobian_matches_dh(puma):
    _, kin = puma
    for q in _configs():
        np.testing.assert_allclose(kin.jacobian(q), K.jacobian(q), atol=1e-6)
        np.testing.assert_allclose(kin.jacobian(q, "link_6"), K.jacobian(q, tool_offset=0.0), atol=1e-6)


def test_puma_ik_matches_dh(puma):
    spec, kin = puma
    r = kin.tool_down_rotation()
    for p in spec.start_positions:
        res = kin.ik(p, r)
        assert res.success and spec.within_limits(res.q)
        pose = K.tool_pose(res.q)  # the DH model agrees with where pybullet's IK put the tool
        np.testing.assert_allclose(pose[:3, 3], p, atol=1e-6)
        np.testing.assert_allclose(pose[:3, :3], r, atol=1e-6)
        dh = K.inverse_kinematics(p, r, res.q)
        assert dh.success and np.linalg.norm(dh.q - res.q) < 1e-5


def test_kinematics_for_picks_the_dh_model_for_the_puma_and_pybullet_otherwise(tmp_path):
    spec = resolve_arm("puma560")
    assert isinstance(kinematics_for(None), K.PumaKinematics)
    assert isinstance(kinematics_for(spec), K.PumaKinematics)
    moved = resolve_arm("puma560", home=[0.1, *spec.home[1:]], cache_dir=tmp_path)  # not the table's home
    for arm in (moved, resolve_arm("ur5")):
        with kinematics_for(arm) as kin:
            assert isinstance(kin, ArmKinematics) and kin.joint_names == arm.joint_names


def test_both_back_ends_agree_through_the_interface(puma):
    """The same calls on the DH model and on pybullet give the same tool poses and Jacobians, and
    start configurations that put the tool at the start positions."""
    spec, arm_kin = puma
    dh = kinematics_for(spec)
    for q in _configs(4):
        np.testing.assert_allclose(dh.fk(q), arm_kin.fk(q), atol=1e-6)
        np.testing.assert_allclose(dh.jacobian(q), arm_kin.jacobian(q), atol=1e-6)
        assert dh.sigma_min(q) == pytest.approx(arm_kin.sigma_min(q), abs=1e-6)
    np.testing.assert_array_equal(dh.tool_down_rotation(), spec.tool_down_rotation)
    for p in spec.start_positions:
        for kin in (dh, arm_kin):
            res = kin.start_configuration(p)
            assert res.success and kin.within_limits(res.q)
            np.testing.assert_allclose(kin.fk(res.q)[:3, 3], p, atol=1e-6)
            path = kin.ik_path([np.add(p, [0.01 * k, 0.0, 0.0]) for k in range(1, 4)], kin.tool_down_rotation(), res.q)
            assert len(path) == 3 and all(r.success for r in path)
    # the DH start configuration is the IK from qn the experiments have always used
    p = np.array(spec.start_positions[1])
    np.testing.assert_array_equal(dh.start_configuration(p).q, K.inverse_kinematics(p, np.diag([-1.0, 1, -1])).q)
    with pytest.raises(ValueError, match="q must have"):
        dh.fk([0.0] * 5)
    with pytest.raises(ValueError, match="position target"):
        dh.ik(None, np.eye(3))


def test_rotation_error_matches_scipy():
    from scipy.spatial.transform import Rotation

    from puma_uncertainty.robot.arm_kinematics import _rotation_error

    rng = np.random.default_rng(3)
    for angle in (0.0, 1e-9, 0.3, 2.0, math.pi - 1e-4, math.pi):
        axis = rng.normal(size=3)
        rt = Rotation.from_rotvec(axis / np.linalg.norm(axis) * angle).as_matrix()
        rc = Rotation.random(random_state=rng).as_matrix()
        got = _rotation_error(rt @ rc, rc)
        want = K.orientation_error(rt @ rc, rc)
        assert np.linalg.norm(got - want) < 1e-9 or (angle > 3.14 and abs(np.linalg.norm(got) - math.pi) < 1e-3)


def test_ik_respects_joint_limits_and_reports_failure(puma):
    spec, kin = puma
    res = kin.ik([3.0, 0.0, 0.5], restarts=1, max_iterations=50)  # 3 m away: out of reach
    assert not res.success and spec.within_limits(res.q)


def test_private_client(puma):
    """The kinematics' client is its own: closing it leaves another client alone."""
    spec, _ = puma
    other = pb.connect(pb.DIRECT)
    try:
        kin = ArmKinematics(spec)
        assert kin._cid != other
        kin.close()
        assert pb.getConnectionInfo(other)["isConnected"]
    finally:
        pb.disconnect(other)


def test_bad_kinematics_input(puma):
    _, kin = puma
    with pytest.raises(ValueError, match="q must be 6"):
        kin.fk([0.0] * 5)
    with pytest.raises(ValueError, match="link 'nope'"):
        kin.fk([0.0] * 6, "nope")
    with pytest.raises(ValueError, match="rotation or z_axis"):
        kin.ik([0.5, 0.0, 0.5], np.eye(3), z_axis=[0, 0, -1])


# --- URDF paths ----------------------------------------------------------------------------------

def test_urdf_path_with_flange_gets_sensor_and_tool(tmp_path):
    """The package's own panda file by path: hand and fingers replaced by sensor and tool."""
    path = example_robot_data_dir() / "robots/panda_description/urdf/panda.urdf"
    home = resolve_arm("panda").home
    spec = resolve_arm(str(path), flange_link="panda_link8", home=home, cache_dir=tmp_path)
    assert spec.urdf.parent == tmp_path and spec.sensor_joint == "ft_sensor_joint"
    assert spec.base_link == "panda_link0" and spec.joint_names == resolve_arm("panda").joint_names
    with ArmKinematics(spec) as kin:  # (find_start_positions checked them all already)
        assert check_lines(kin, spec.start_position("middle"), tol=1e-5).ok


def test_urdf_path_discovers_names_and_computes_home():
    spec = resolve_arm(str(resolve_arm("puma560").urdf))
    assert (spec.base_link, spec.flange_link, spec.tool_link, spec.sensor_joint) == (
        "base_link", "flange", "tool0", "ft_sensor_joint")
    with ArmKinematics(spec) as kin:
        np.testing.assert_allclose(kin.fk(spec.home_array)[:3, 2], [0, 0, -1], atol=1e-6)
        np.testing.assert_allclose(kin.tool_down_rotation()[:, 2], [0, 0, -1], atol=1e-9)
    assert all(np.isfinite(spec.start_positions).ravel())


# --- bad input -----------------------------------------------------------------------------------

def test_unknown_robot_lists_the_known_ones():
    with pytest.raises(ValueError, match=r"unknown robot 'kuka'.*puma560.*ur5.*panda"):
        resolve_arm("kuka")


def test_missing_urdf_path():
    with pytest.raises(FileNotFoundError, match="no/such/arm.urdf"):
        resolve_arm("/no/such/arm.urdf")


@pytest.mark.parametrize("kw, match", [
    ({"base_link": "nope"}, "base_link 'nope' not found"),
    ({"flange_link": "nope"}, "flange_link 'nope' not found"),
    ({"tool_link": "nope"}, "tool_link 'nope' not found"),
    ({"sensor_joint": "nope"}, "sensor_joint 'nope' not found"),
    ({"sensor_joint": "joint_3"}, "sensor_joint 'joint_3' .* must be a fixed joint"),
    ({"sensor_joint": "flange_joint"}, "sensor_joint 'flange_joint' is not between"),
    ({"tool_link": "link_4"}, "flange_link 'flange' is not on the chain"),
])
def test_bad_names(kw, match):
    with pytest.raises(ValueError, match=match):
        resolve_arm("puma560", **kw)


def test_bad_names_on_processed_arm():
    with pytest.raises(ValueError, match="sensor_joint 'wrist_ft' not found"):
        resolve_arm("panda", sensor_joint="wrist_ft")


def _write(tmp_path: Path, body: str) -> Path:
    path = tmp_path / "arm.urdf"
    path.write_text(f'<?xml version="1.0"?><robot name="two">{body}</robot>')
    return path


_LINKS = ('<link name="a"/><link name="b"/><link name="c"/>'
          '<joint name="j1" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/>'
          '<limit lower="-1" upper="1" effort="1" velocity="1"/></joint>')


def test_path_without_flange(tmp_path):
    path = _write(tmp_path, _LINKS + '<joint name="j2" type="fixed"><parent link="b"/><child link="c"/></joint>')
    with pytest.raises(ValueError, match="flange_link not given"):
        resolve_arm(str(path))
    with pytest.raises(ValueError, match="flange_link 'd' not found"):
        resolve_arm(str(path), flange_link="d")


def test_path_with_prismatic_chain(tmp_path):
    path = _write(tmp_path, _LINKS + '<joint name="j2" type="prismatic"><parent link="b"/><child link="c"/>'
                  '<axis xyz="0 0 1"/><limit lower="0" upper="1" effort="1" velocity="1"/></joint>')
    with pytest.raises(ValueError, match=r"revolute joints only.*j2 \(prismatic\)"):
        resolve_arm(str(path), flange_link="c", home=(0.0, 0.0))


def test_path_with_missing_mesh(tmp_path):
    path = _write(tmp_path, '<link name="a"><visual><geometry><mesh filename="package://example-robot-data/'
                  'robots/none.stl"/></geometry></visual></link>')
    with pytest.raises(FileNotFoundError, match="none.stl"):
        resolve_arm(str(path), flange_link="a")


def test_path_not_xml(tmp_path):
    path = tmp_path / "bad.urdf"
    path.write_text("not xml <")
    with pytest.raises(ValueError, match="not valid XML"):
        resolve_arm(str(path))
