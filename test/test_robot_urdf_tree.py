"""robot.urdf_tree: the joint transforms of a URDF, against poses worked out by hand, and its refusals."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from puma_uncertainty.robot.urdf_tree import UrdfTree

# base --(revolute about z, origin 0.1 up, rpy yaw pi/2)--> arm --(prismatic along the arm's x,
# origin rpy roll pi/2)--> slider --(continuous mimicking the revolute: 2 q + 0.5, about y)--> wheel
# --(fixed, 0.05 along z)--> tip
URDF = """<robot name="t">
  <link name="base"/><link name="arm"/><link name="slider"/><link name="wheel"/><link name="tip"/>
  <joint name="turn" type="revolute"><parent link="base"/><child link="arm"/>
    <origin xyz="0 0 0.1" rpy="0 0 1.5707963267948966"/><axis xyz="0 0 2"/></joint>
  <joint name="slide" type="prismatic"><parent link="arm"/><child link="slider"/>
    <origin xyz="0.2 0 0" rpy="1.5707963267948966 0 0"/><axis xyz="1 0 0"/></joint>
  <joint name="spin" type="continuous"><parent link="slider"/><child link="wheel"/>
    <axis xyz="0 1 0"/><mimic joint="turn" multiplier="2" offset="0.5"/></joint>
  <joint name="mount" type="fixed"><parent link="wheel"/><child link="tip"/><origin xyz="0 0 0.05"/></joint>
</robot>"""


def _pose(translation, rotation: Rotation) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3], out[:3, 3] = rotation.as_matrix(), translation
    return out


def _expected_local(turn: float, slide: float) -> dict[str, np.ndarray]:
    """Each child's pose in its parent, written out from the URDF above."""
    return {
        "arm": _pose([0, 0, 0.1], Rotation.from_euler("z", math.pi / 2) * Rotation.from_euler("z", turn)),
        "slider": _pose([0.2 + slide, 0, 0], Rotation.from_euler("x", math.pi / 2)),
        "wheel": _pose([0, 0, 0], Rotation.from_euler("y", 2 * turn + 0.5)),
        "tip": _pose([0, 0, 0.05], Rotation.identity()),
    }


def test_moving_fixed_prismatic_and_mimic_joints_give_the_poses_written_out_by_hand() -> None:
    tree = UrdfTree.from_text(URDF)
    assert tree.root == "base" and tree.actuated == ("turn", "slide")
    assert [j.name for j in tree.moving] == ["turn", "slide", "spin"] and [j.name for j in tree.fixed] == ["mount"]
    q = np.array([[0.3, 0.05], [-2.0, -0.1], [0.0, 0.0]])
    translations, quaternions = tree.moving_transforms(q)
    static_t, static_q = tree.static_transforms()
    for k, (turn, slide) in enumerate(q):
        expected = _expected_local(turn, slide)
        for i, joint in enumerate(tree.moving):
            got = _pose(translations[k, i], Rotation.from_quat(quaternions[k, i]))
            np.testing.assert_allclose(got, expected[joint.child], atol=1e-12)
            assert abs(np.linalg.norm(quaternions[k, i]) - 1.0) < 1e-12
        np.testing.assert_allclose(_pose(static_t[0], Rotation.from_quat(static_q[0])), expected["tip"], atol=1e-12)


def test_rpy_is_roll_pitch_yaw_about_the_fixed_axes() -> None:
    urdf = ("<robot><link name='a'/><link name='b'/><joint name='j' type='fixed'><parent link='a'/>"
            "<child link='b'/><origin xyz='1 2 3' rpy='0.1 -0.7 2.5'/></joint></robot>")
    _, quaternions = UrdfTree.from_text(urdf).static_transforms()
    expected = Rotation.from_euler("z", 2.5) * Rotation.from_euler("y", -0.7) * Rotation.from_euler("x", 0.1)
    assert Rotation.from_quat(quaternions[0]).approx_equal(expected, atol=1e-12)


@pytest.mark.parametrize("joints, reason", [
    ("<joint name='j' type='revolute'><parent link='a'/><child link='x'/></joint>", "child link 'x' is not a link"),
    ("<joint name='j' type='planar'><parent link='a'/><child link='b'/></joint>", "type 'planar' is not supported"),
    ("", "form 3 trees"),
    ("<joint name='j' type='fixed'><parent link='a'/><child link='b'/></joint>"
     "<joint name='k' type='fixed'><parent link='a'/><child link='b'/></joint>", "two parent joints"),
    ("<joint name='j' type='fixed'><parent link='a'/><child link='b'/></joint>"
     "<joint name='k' type='fixed'><parent link='c'/><child link='c'/></joint>", "cycle through link"),
    ("<joint name='j' type='revolute'><parent link='a'/><child link='b'/><axis xyz='0 0 0'/></joint>"
     "<joint name='k' type='fixed'><parent link='b'/><child link='c'/></joint>", "axis of zero length"),
    ("<joint name='j' type='revolute'><parent link='a'/><child link='b'/><origin xyz='0 nan 0'/></joint>"
     "<joint name='k' type='fixed'><parent link='b'/><child link='c'/></joint>", "not 3 finite numbers"),
    ("<joint name='j' type='revolute'><parent link='a'/><child link='b'/><mimic joint='q'/></joint>"
     "<joint name='k' type='fixed'><parent link='b'/><child link='c'/></joint>", "mimics 'q'"),
])
def test_a_urdf_that_is_not_one_tree_of_supported_joints_is_refused_naming_why(joints: str, reason: str) -> None:
    with pytest.raises(ValueError, match=reason):
        UrdfTree.from_text(f"<robot><link name='a'/><link name='b'/><link name='c'/>{joints}</robot>")


def test_positions_of_the_wrong_shape_are_refused() -> None:
    tree = UrdfTree.from_text(URDF)
    with pytest.raises(ValueError, match=r"expected \(N, 2\)"):
        tree.moving_transforms(np.zeros((3, 3)))
