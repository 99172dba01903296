"""/tf and /tf_static written by bag.transforms, read back with rosbags and checked against other kinematics.

The bag is written as the recorder writes it (BagWriter; the URDF and the joint states handed to
BagTransforms as serialized messages) and read with rosbags' own reader and deserializer, not with
the code that wrote it.  Each link's pose, composed from the bag's transforms at sampled stamps, is
compared with pybullet's forward kinematics of the arm's URDF file (ArmKinematics, single precision:
1e-6 m and 1e-6 rad) and, for the PUMA, with its DH model (1e-9).  The mcap package validates the
file (CRCs) and decodes /tf with the schema the file carries.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.serialization import serialize_message
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore
from scipy.spatial.transform import Rotation
from sensor_msgs.msg import JointState

from puma_uncertainty.bag.transforms import (MAX_PENDING, TF_STATIC_TOPIC, TF_TOPIC, BagTransforms, JointStateReader,
                                             TFMessageLayout)
from puma_uncertainty.bag.writer import BagWriter
from puma_uncertainty.robot import kinematics as K
from puma_uncertainty.robot.arm_kinematics import ArmKinematics
from puma_uncertainty.robot.arms import resolve_arm
from puma_uncertainty.ros.robot_description import robot_description

STORE = get_typestore(Stores.ROS2_JAZZY)
JS, STRING = "sensor_msgs/msg/JointState", "std_msgs/msg/String"
PYBULLET_TOL = 1e-6  # m and rad: pybullet's link states are single precision (~3e-7 seen)


def _string(text: str) -> bytes:
    return bytes(STORE.serialize_cdr(STORE.types[STRING](data=text), STRING))


def _joint_state(stamp_ns: int, names, positions, frame_id: str = "") -> bytes:
    """Serialized by rclpy (Fast CDR): its padding bytes are whatever was in memory."""
    msg = JointState(name=list(names), position=[float(p) for p in positions])
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(stamp_ns), 1_000_000_000)
    msg.header.frame_id = frame_id
    return serialize_message(msg)


def _record(path: Path, description: str | None, states, *, rate: float = 0.0, burst: int = 7) -> tuple[list, dict]:
    """Write a bag as the recorder does: every message, then the transforms after each burst."""
    said: list[str] = []
    writer = BagWriter(path)
    transforms = BagTransforms(writer, said.append, rate=rate)
    t_ns = 1_000_000_000
    if description is not None:
        writer.add_topic("/robot_description", STRING)
        writer.write("/robot_description", _string(description), t_ns)
        transforms.message("/robot_description", _string(description))
    writer.add_topic("/joint_states", JS)
    for i, data in enumerate(states):
        t_ns += 1_000_000
        writer.write("/joint_states", data, t_ns)
        transforms.message("/joint_states", data)
        if i % burst == burst - 1 or i == len(states) - 1:
            transforms.flush(t_ns)
    transforms.finish()
    writer.close()
    return said, transforms.written


def _read(path: Path) -> dict[str, list]:
    """topic -> [(log time, message)] by rosbags alone (the transforms deserialized, the rest raw:
    rosbags refuses rclpy's JointState with empty arrays)."""
    out: dict[str, list] = {}
    with Reader(path) as reader:
        for connection, t_ns, data in reader.messages():
            tf = connection.topic in (TF_TOPIC, TF_STATIC_TOPIC)
            out.setdefault(connection.topic, []).append(
                (t_ns, STORE.deserialize_cdr(data, connection.msgtype) if tf else data))
    return out


def _matrix(transform) -> np.ndarray:
    t, r = transform.translation, transform.rotation
    out = np.eye(4)
    out[:3, :3] = Rotation.from_quat([r.x, r.y, r.z, r.w]).as_matrix()
    out[:3, 3] = [t.x, t.y, t.z]
    return out


def _link_poses(static, moving) -> dict[str, np.ndarray]:
    """Every frame's pose in the tree's root, composed from TFMessages' transforms."""
    parent = {}
    for message in (static, moving):
        for tf in message.transforms:
            parent[tf.child_frame_id] = (tf.header.frame_id, _matrix(tf.transform))
    roots = {p for p, _ in parent.values()} - set(parent)
    assert len(roots) == 1, roots
    poses = {roots.pop(): np.eye(4)}

    def pose(frame: str) -> np.ndarray:
        if frame not in poses:
            up, local = parent[frame]
            poses[frame] = pose(up) @ local
        return poses[frame]

    for frame in parent:
        pose(frame)
    return poses


def _angle(a: np.ndarray, b: np.ndarray) -> float:
    return float(Rotation.from_matrix(a[:3, :3].T @ b[:3, :3]).magnitude())


def _random_states(spec, n: int, seed: int, rate_hz: float = 100.0):
    rng = np.random.default_rng(seed)
    q = rng.uniform(spec.lower_array, spec.upper_array, size=(n, spec.n_joints))
    stamps = (5_000_000_000 + np.arange(n) * round(1e9 / rate_hz)).astype(np.int64)
    return stamps, q


@pytest.mark.parametrize("robot", ["puma560", "ur5", "panda"])
def test_every_link_in_the_bag_matches_pybullet_forward_kinematics(tmp_path: Path, robot: str) -> None:
    spec = resolve_arm(robot)
    description = robot_description(spec)
    stamps, q = _random_states(spec, 60, seed=25)
    # the names in another order than the URDF's, as a driver may publish them
    order = np.random.default_rng(1).permutation(spec.n_joints)
    names = [spec.joint_names[i] for i in order]
    states = [_joint_state(s, names, row[order]) for s, row in zip(stamps, q)]
    said, written = _record(tmp_path / "bag", description, states)
    assert said == [] and written == {TF_TOPIC: 60, TF_STATIC_TOPIC: 1}

    bag = _read(tmp_path / "bag")
    ((_, static),) = bag[TF_STATIC_TOPIC]
    moving = bag[TF_TOPIC]
    assert [m.transforms[0].header.stamp.sec * 10**9 + m.transforms[0].header.stamp.nanosec
            for _, m in moving] == stamps.tolist()
    assert all(tf.header.stamp == moving[0][1].transforms[0].header.stamp for tf in static.transforms)
    # every link of the URDF, under base_link; moving joints in /tf, fixed ones in /tf_static
    import xml.etree.ElementTree as ET
    urdf = ET.fromstring(description)
    links = {e.get("name") for e in urdf.findall("link")}
    fixed = {e.find("child").get("link") for e in urdf.findall("joint") if e.get("type") == "fixed"}
    assert {tf.child_frame_id for tf in static.transforms} == fixed
    assert {tf.child_frame_id for tf in moving[0][1].transforms} == links - fixed - {"base_link"}
    with ArmKinematics(spec) as kin:
        for k in range(0, 60, 7):
            poses = _link_poses(static, moving[k][1])
            assert set(poses) == links and poses["base_link"].tolist() == np.eye(4).tolist()
            for link in links - {"base_link"}:
                # base_link is above the panda's own root (robot_description's identity joint)
                expected = kin.fk(q[k], link) if link in kin.link_index else np.eye(4)
                assert np.abs(poses[link][:3, 3] - expected[:3, 3]).max() < PYBULLET_TOL, (k, link)
                assert _angle(poses[link], expected) < PYBULLET_TOL, (k, link)
            if robot == "puma560":  # the DH model, in double precision: link_i is DH frame i-1 turned by q_i
                dh = K.dh_frames(q[k])
                for i in range(1, 7):
                    turn = np.eye(4)
                    turn[:2, :2] = [[math.cos(q[k, i - 1]), -math.sin(q[k, i - 1])],
                                    [math.sin(q[k, i - 1]), math.cos(q[k, i - 1])]]
                    np.testing.assert_allclose(poses[f"link_{i}"], dh[i - 1] @ turn, atol=1e-9)
                np.testing.assert_allclose(poses["link_6"], dh[6], atol=1e-9)
                np.testing.assert_allclose(poses["tool0"], K.tool_pose(q[k]), atol=1e-9)


def test_the_mcap_library_validates_the_file_and_decodes_tf_with_its_schema(tmp_path: Path) -> None:
    spec = resolve_arm("puma560")
    stamps, q = _random_states(spec, 20, seed=3)
    _record(tmp_path / "bag", robot_description(spec), [_joint_state(s, spec.joint_names, r) for s, r in zip(stamps, q)])
    counts: dict[str, int] = {}
    with (tmp_path / "bag" / "bag.mcap").open("rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()], validate_crcs=True)
        summary = reader.get_summary()
        assert {s.name for s in summary.schemas.values()} >= {"tf2_msgs/msg/TFMessage"}
        last = -1
        for _, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
            assert message.log_time >= last, "records out of time order"
            last = message.log_time
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.topic == TF_TOPIC:
                assert [t.child_frame_id for t in decoded.transforms] == [f"link_{i}" for i in range(1, 7)]
                norms = [math.hypot(r.x, r.y, r.z, r.w) for r in (t.transform.rotation for t in decoded.transforms)]
                np.testing.assert_allclose(norms, 1.0, atol=1e-12)
    assert counts == {"/robot_description": 1, "/joint_states": 20, TF_TOPIC: 20, TF_STATIC_TOPIC: 1}


def test_the_rate_thins_fast_streams_and_keeps_a_jittery_one_at_the_rate(tmp_path: Path) -> None:
    spec = resolve_arm("puma560")
    description = robot_description(spec)

    def kept(stamps_ns, name) -> list[int]:
        states = [_joint_state(s, spec.joint_names, spec.home) for s in stamps_ns]
        _record(tmp_path / name, description, states, rate=50.0)
        return [m.transforms[0].header.stamp.sec * 10**9 + m.transforms[0].header.stamp.nanosec
                for _, m in _read(tmp_path / name)[TF_TOPIC]]

    grid = [i * 10_000_000 for i in range(200)]  # 100 Hz
    assert kept(grid, "half") == grid[::2]
    kilo = [i * 1_000_000 for i in range(2000)]  # 1 kHz: one in twenty (a quarter period early accepted)
    assert kept(kilo, "kilo") == kilo[:1] + kilo[15::20]
    jitter = np.random.default_rng(7).uniform(-2e6, 2e6, 100)  # 50 Hz +- 2 ms: less than an eighth of a period
    stamps = [int(i * 20_000_000 + 1e9 + j) for i, j in enumerate(jitter)]
    assert kept(stamps, "jitter") == stamps
    # a clock that starts again (a restarted simulation) is followed, after a pause nothing bursts
    restart = [10**9 + i * 10_000_000 for i in range(10)] + [i * 10_000_000 for i in range(10)] \
        + [5 * 10**9 + i * 10_000_000 for i in range(10)]
    assert kept(restart, "restart") == restart[0:10:2] + restart[10:20:2] + restart[20:30:2]


def test_a_bag_without_the_urdf_or_the_joint_states_gets_no_tf_and_says_so_once(tmp_path: Path) -> None:
    spec = resolve_arm("puma560")
    states = [_joint_state(i * 10_000_000, spec.joint_names, spec.home) for i in range(30)]
    said, written = _record(tmp_path / "no_urdf", None, states)
    assert written == {TF_TOPIC: 0, TF_STATIC_TOPIC: 0}
    assert said == ["no /tf in the bag: /robot_description not recorded (the transforms come from the URDF and "
                    "the joint states)"]
    assert set(_read(tmp_path / "no_urdf")) == {"/joint_states"}  # nothing recorded is lost
    said, _ = _record(tmp_path / "no_states", robot_description(spec), [])
    assert len(said) == 1 and "/joint_states not recorded" in said[0]


def test_joint_states_before_the_urdf_wait_for_it(tmp_path: Path) -> None:
    spec = resolve_arm("puma560")
    said: list[str] = []
    writer = BagWriter(tmp_path / "bag")
    transforms = BagTransforms(writer, said.append, rate=0.0)
    for i in range(MAX_PENDING + 50):
        transforms.message("/joint_states", _joint_state(i * 1_000_000, spec.joint_names, spec.home))
        transforms.flush(10**9 + i)
    transforms.message("/robot_description", _string(robot_description(spec)))
    transforms.flush(2 * 10**9)
    writer.close()
    stamps = [m.transforms[0].header.stamp.sec * 10**9 + m.transforms[0].header.stamp.nanosec
              for _, m in _read(tmp_path / "bag")[TF_TOPIC]]
    assert stamps == [i * 1_000_000 for i in range(50, MAX_PENDING + 50)] and said == []


def test_a_urdf_whose_joints_the_joint_states_do_not_name_is_refused_in_one_line(tmp_path: Path) -> None:
    spec = resolve_arm("ur5")
    names = list(spec.joint_names[:4]) + ["wrist_a", "wrist_b"]
    states = [_joint_state(i * 10_000_000, names, np.zeros(6)) for i in range(40)]
    said, written = _record(tmp_path / "bag", robot_description(spec), states)
    assert written == {TF_TOPIC: 0, TF_STATIC_TOPIC: 0}
    assert said == [f"no /tf: the URDF's joints {spec.joint_names[4]}, {spec.joint_names[5]} are not in "
                    f"/joint_states (it names {', '.join(names)})"]
    assert len(_read(tmp_path / "bag")["/joint_states"]) == 40


@pytest.mark.parametrize("urdf, reason", [
    ("<robot><link name='a'/></robot", "not XML"),
    ("<robot><link name='a'/><link name='b'/><joint name='j' type='floating'><parent link='a'/>"
     "<child link='b'/></joint></robot>", "type 'floating' is not supported"),
])
def test_a_urdf_that_cannot_be_used_is_refused_and_the_recording_goes_on(tmp_path: Path, urdf: str,
                                                                           reason: str) -> None:
    states = [_joint_state(i * 10_000_000, ["j"], [0.1]) for i in range(10)]
    said, written = _record(tmp_path / "bag", urdf, states)
    assert written == {TF_TOPIC: 0, TF_STATIC_TOPIC: 0} and len(said) == 1
    assert said[0].startswith("no /tf: the URDF of /robot_description is refused:") and reason in said[0]
    assert len(_read(tmp_path / "bag")["/joint_states"]) == 10


def test_unreadable_and_non_finite_joint_states_are_skipped_and_said_once(tmp_path: Path) -> None:
    spec = resolve_arm("puma560")
    good = [_joint_state(i * 10_000_000, spec.joint_names, spec.home) for i in range(10)]
    nan = [_joint_state(10**8 + i * 10_000_000, spec.joint_names, [math.nan] * 6) for i in range(3)]
    short = [good[0][:30], _joint_state(0, spec.joint_names, [])]  # cut short; names without positions
    said, written = _record(tmp_path / "bag", robot_description(spec), good + short + nan)
    assert written[TF_TOPIC] == 10
    assert len(said) == 2 and any("non-finite" in s for s in said)
    assert any(s.startswith("no /tf for a /joint_states message: a string at byte") for s in said)


def _rosbags_joint_state(stamp_ns: int, names, positions, frame_id: str = "") -> bytes:
    """Serialized by rosbags: zero padding."""
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    header = STORE.types["std_msgs/msg/Header"](stamp=STORE.types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec),
                                                frame_id=frame_id)
    message = STORE.types[JS](header=header, name=list(names), position=np.asarray(positions, dtype=float),
                              velocity=np.array([1.0]), effort=np.array([]))
    return bytes(STORE.serialize_cdr(message, JS))


def test_joint_state_reader_reads_every_layout_whatever_the_padding() -> None:
    reader = JointStateReader()
    rng = np.random.default_rng(2)
    for names, frame in ((("joint_1", "j2"), ""), ((), "x"), (("a", "bb", "ccc", "dddd"), "base")):
        for k in range(5):
            positions = rng.normal(size=len(names))
            # rclpy's serializer leaves whatever was in memory in the padding, rosbags' writes zeros
            for raw in (_joint_state(7 * 10**9 + k, names, positions, frame),
                        _rosbags_joint_state(7 * 10**9 + k, names, positions, frame)):
                stamp, got, values = reader.read(raw)
                assert stamp == 7 * 10**9 + k and got == names
                assert values.tolist() == positions.tolist()
    with pytest.raises(ValueError, match="2 names and 1 positions"):
        reader.read(_rosbags_joint_state(0, ["a", "b"], [1.0]))
    with pytest.raises(ValueError, match="not a little-endian CDR"):
        reader.read(b"\x00\x00" + _rosbags_joint_state(0, ["a"], [1.0])[2:])


def test_tf_message_layout_gives_what_rosbags_deserializes() -> None:
    frames = [("base_link", "link_1"), ("a", "bb"), ("ccc", "dddd_e")]
    layout = TFMessageLayout(frames)
    rng = np.random.default_rng(4)
    stamps = np.array([0, 1_500_000_001, 2**31 * 10**9 - 1], dtype=np.int64)
    t, q = rng.normal(size=(3, 3, 3)), rng.normal(size=(3, 3, 4))
    for k, data in enumerate(layout.pack(stamps, t, q)):
        message = STORE.deserialize_cdr(data, "tf2_msgs/msg/TFMessage")
        assert len(data) == layout.size
        assert bytes(STORE.serialize_cdr(message, "tf2_msgs/msg/TFMessage")) == data  # padding and all
        for i, tf in enumerate(message.transforms):
            assert (tf.header.frame_id, tf.child_frame_id) == frames[i]
            assert tf.header.stamp.sec * 10**9 + tf.header.stamp.nanosec == stamps[k]
            assert [tf.transform.translation.x, tf.transform.translation.y, tf.transform.translation.z] == t[k, i].tolist()
            r = tf.transform.rotation
            assert [r.x, r.y, r.z, r.w] == q[k, i].tolist()
