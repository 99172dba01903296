"""Publishers -> recorder -> bag, read back with rclpy and, independently, with the mcap package."""
from __future__ import annotations

import json
import signal
from collections.abc import Iterator
from pathlib import Path

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from mcap.reader import make_reader
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from puma_uncertainty.bag.reader import read_messages, topics
from puma_uncertainty.nodes.recorder import TopicRecorder, subscription_qos
from puma_uncertainty.bag.writer import BagWriter
from puma_uncertainty.ros.qos import LATCHED, SENSOR_STREAM
from ros_helpers import RosSession, wait_until

pytestmark = pytest.mark.ros  # starts ROS 2 nodes

WAIT = 30.0  # generous upper bound for discovery on a loaded machine, not a timing assertion


@pytest.fixture
def ros() -> Iterator[RosSession]:
    with RosSession("bag_recorder_test", threads=1) as session:
        yield session


def _mcap_counts(path: Path) -> dict[str, int]:
    counts: dict[str, int] = {}
    last = -1
    with path.open("rb") as stream:
        for _, channel, message in make_reader(stream).iter_messages(log_time_order=False):
            assert message.log_time >= last, "mcap records out of time order"
            last = message.log_time
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    return counts


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_in_process_recording_is_complete(tmp_path: Path, ros, storage: str) -> None:
    pub_node = ros.create_node("test_publisher")
    rec_node = ros.create_node("test_recorder")
    latched = pub_node.create_publisher(String, "/latched", LATCHED)
    stream = pub_node.create_publisher(JointState, "/joint_states", SENSOR_STREAM)
    # published before the recorder exists: only transient-local durability brings it in
    latched.publish(String(data="estimate"))
    bag = tmp_path / "bag"
    writer = BagWriter(bag, storage)
    recorder = TopicRecorder(rec_node, writer, ["/latched", "joint_states", "/later"], discovery_period=0.1)
    wait_until(lambda: set(recorder.subscribed) >= {"/latched", "/joint_states"}, WAIT, "subscriptions")
    wait_until(lambda: stream.get_subscription_count() > 0, WAIT, "matching")
    wait_until(lambda: recorder.received.get("/latched") == 1, WAIT, "the latched message")
    later = pub_node.create_publisher(String, "/later", SENSOR_STREAM)
    wait_until(lambda: "/later" in recorder.subscribed and later.get_subscription_count() > 0, WAIT, "late topic")
    for i in range(200):
        # every third one with empty arrays (the case rosbags' decoder rejects)
        stream.publish(JointState(name=["j"] * (i % 3 > 0), position=[float(i)] * (i % 3 > 0)))
        if i % 10 == 0:
            later.publish(String(data=f"later {i}"))
    wait_until(lambda: recorder.received.get("/joint_states") == 200
               and recorder.received.get("/later") == 20, WAIT, "all messages")
    counts = recorder.stop()
    assert counts == {"/latched": 1, "/joint_states": 200, "/later": 20}
    assert (bag / "metadata.yaml").is_file()

    assert {t: c for t, (_, c) in topics(bag).items()} == counts
    records = list(read_messages(bag))
    stamps = [t for _, _, t, _ in records]
    assert stamps == sorted(stamps)
    positions = [list(m.position) for topic, _, _, m in records if topic == "/joint_states"]
    assert positions == [[float(i)] * (i % 3 > 0) for i in range(200)]
    assert [m.data for topic, _, _, m in records if topic == "/latched"] == ["estimate"]
    if storage == "mcap":
        assert _mcap_counts(bag / "bag.mcap") == counts


def test_all_topics_mode_records_what_it_discovers(tmp_path: Path, ros) -> None:
    pub_node = ros.create_node("test_all_publisher")
    rec_node = ros.create_node("test_all_recorder")
    pub = pub_node.create_publisher(String, "/chatter", SENSOR_STREAM)
    hidden = pub_node.create_publisher(String, "/_hidden/chatter", SENSOR_STREAM)
    writer = BagWriter(tmp_path / "bag")
    recorder = TopicRecorder(rec_node, writer, discovery_period=0.1, exclude=["/rosout"])
    wait_until(lambda: "/chatter" in recorder.subscribed and pub.get_subscription_count() > 0, WAIT, "discovery")
    for i in range(30):
        pub.publish(String(data=str(i)))
        hidden.publish(String(data="no"))
    wait_until(lambda: recorder.received.get("/chatter") == 30, WAIT, "messages")
    counts = recorder.stop()
    assert "/_hidden/chatter" not in counts and "/rosout" not in counts
    assert {t: c for t, (_, c) in topics(tmp_path / "bag").items()} == counts
    assert _mcap_counts(tmp_path / "bag" / "bag.mcap") == {t: c for t, c in counts.items() if c}


def test_subscription_qos_follows_the_publishers() -> None:
    assert subscription_qos([LATCHED]).durability == LATCHED.durability
    assert subscription_qos([LATCHED, SENSOR_STREAM]).durability == SENSOR_STREAM.durability
    assert subscription_qos([SENSOR_STREAM]).reliability == SENSOR_STREAM.reliability
    best_effort = subscription_qos([])
    assert best_effort.reliability != SENSOR_STREAM.reliability


def _start_recorder(procs, bag: Path, storage: str):
    return procs.start("recorder", {"output": str(bag), "storage": storage, "topics": ["/counter"],
                                    "discovery_period": 0.1})


@pytest.mark.parametrize(("storage", "signum"), [("mcap", signal.SIGINT), ("sqlite3", signal.SIGTERM)])
def test_recorder_process_stopped_by_signal_keeps_everything(tmp_path: Path, ros, node_processes, storage: str,
                                                              signum: int) -> None:
    node = ros.create_node("test_counter")
    pub = node.create_publisher(String, "/counter", SENSOR_STREAM)
    bag = tmp_path / "bag"
    proc = _start_recorder(node_processes, bag, storage)
    published = []

    def publish() -> None:  # a stream at 500 Hz of the node's clock
        pub.publish(String(data=str(len(published))))
        published.append(len(published))

    status: list[dict[str, str]] = []
    node.create_subscription(DiagnosticArray, "/recorder/status",
                             lambda m: status.append({kv.key: kv.value for kv in m.status[0].values}), LATCHED)
    wait_until(lambda: pub.get_subscription_count() > 0, WAIT, "the recorder's subscription")
    timer = node.create_timer(0.002, publish)
    try:
        wait_until(lambda: len(published) > 300, WAIT, "publishing")
        # ~/status reports what is in the bag so far: the count of /counter grows
        wait_until(lambda: int(status[-1].get("/counter", 0) if status else 0) > 0, WAIT, "the recorder's status")
        reported = int(status[-1]["/counter"])
        code = proc.stop(signum)  # in the middle of the stream
    finally:
        timer.cancel()
    assert code == 0, proc.log_text()[-3000:]
    line = next(x for x in proc.log_text().splitlines() if x.startswith("recorded: "))
    counts = json.loads(line[len("recorded: "):])["counts"]
    assert counts["/counter"] >= reported > 0
    assert {t: c for t, (_, c) in topics(bag).items()} == counts
    values = [int(m.data) for _, _, _, m in read_messages(bag)]
    # reliable and in order: a gap-free run of what was published from the first (matched before
    # the stream began), up to the stop
    assert values == list(range(len(values)))
    assert len(values) == counts["/counter"] and values[-1] < len(published)
    if storage == "mcap":
        assert _mcap_counts(bag / "bag.mcap") == counts
        with (bag / "bag.mcap").open("rb") as stream:
            reader = make_reader(stream)
            (_, _, message), = [next(reader.iter_messages())]
            assert deserialize_message(message.data, String).data == str(values[0])


def test_recorder_node_refuses_an_existing_output(tmp_path: Path, node_processes) -> None:
    (tmp_path / "bag").mkdir()
    proc = _start_recorder(node_processes, tmp_path / "bag", "mcap")
    assert proc.wait(timeout=WAIT) == 1
    assert "exists already" in proc.log_text()


# -- /tf and /tf_static computed by the recorder -------------------------------------------------------
def _tf_records(bag: Path) -> dict[str, list]:
    """/tf and /tf_static of a bag, deserialized by rosbags alone (not by the code that wrote them)."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    out: dict[str, list] = {"/tf": [], "/tf_static": []}
    with Reader(bag) as reader:
        wanted = [c for c in reader.connections if c.topic in out]
        for connection, _, data in reader.messages(connections=wanted):
            out[connection.topic].append(store.deserialize_cdr(data, connection.msgtype))
    return out


def test_the_recorder_writes_the_transforms_of_the_joint_states_it_records(tmp_path: Path, ros) -> None:
    """The wiring: URDF (latched) and joint states through DDS, the transforms after each burst."""
    import numpy as np
    from scipy.spatial.transform import Rotation

    from puma_uncertainty.bag.transforms import BagTransforms
    from puma_uncertainty.robot.arm_kinematics import ArmKinematics
    from puma_uncertainty.robot.arms import resolve_arm
    from puma_uncertainty.ros.robot_description import robot_description

    pub_node = ros.create_node("test_arm")
    rec_node = ros.create_node("test_tf_recorder")
    spec = resolve_arm("panda")  # any robot:= of puma_sim: its URDF is what /robot_description carries
    description = pub_node.create_publisher(String, "/robot_description", LATCHED)
    description.publish(String(data=robot_description(spec)))
    states = pub_node.create_publisher(JointState, "/joint_states", SENSOR_STREAM)
    said: list[str] = []
    writer = BagWriter(tmp_path / "bag")
    recorder = TopicRecorder(rec_node, writer, ["/robot_description", "/joint_states"], discovery_period=0.1,
                             transforms=BagTransforms(writer, said.append, rate=50.0))
    wait_until(lambda: recorder.received.get("/robot_description") == 1 and states.get_subscription_count() > 0,
               WAIT, "the URDF and the matching")
    rng = np.random.default_rng(11)
    q = rng.uniform(spec.lower_array, spec.upper_array, size=(200, spec.n_joints))
    for i, row in enumerate(q):  # 100 Hz of stamp time: every other one gets its transforms
        msg = JointState(name=list(spec.joint_names), position=row.tolist())
        msg.header.stamp.sec, msg.header.stamp.nanosec = 3 + i // 100, (i % 100) * 10_000_000
        states.publish(msg)
    wait_until(lambda: recorder.received.get("/joint_states") == 200, WAIT, "the joint states")
    recorder.stop()
    assert said == []
    records = _tf_records(tmp_path / "bag")
    assert len(records["/tf_static"]) == 1 and len(records["/tf"]) == 100
    fixed = {tf.child_frame_id: tf for tf in records["/tf_static"][0].transforms}
    with ArmKinematics(spec) as kin:
        for message in records["/tf"][::9]:
            stamp = message.transforms[0].header.stamp
            i = (stamp.sec - 3) * 100 + stamp.nanosec // 10_000_000
            assert i % 2 == 0
            frames = {tf.child_frame_id: tf for tf in message.transforms} | fixed
            for link in set(frames) - {"base_link"}:
                pose, frame = np.eye(4), link
                while frame in frames:  # up the tree: pose of link in base_link
                    tf = frames[frame]
                    local = np.eye(4)
                    r, t = tf.transform.rotation, tf.transform.translation
                    local[:3, :3] = Rotation.from_quat([r.x, r.y, r.z, r.w]).as_matrix()
                    local[:3, 3] = [t.x, t.y, t.z]
                    pose, frame = local @ pose, tf.header.frame_id
                assert frame == "base_link"
                expected = kin.fk(q[i], link) if link in kin.link_index else np.eye(4)
                assert np.abs(pose[:3, 3] - expected[:3, 3]).max() < 1e-6
                assert Rotation.from_matrix(pose[:3, :3].T @ expected[:3, :3]).magnitude() < 1e-6


@pytest.mark.parametrize("case", ["no_urdf", "other_arm"])
def test_the_recorder_process_says_once_why_a_bag_gets_no_tf_and_records_on(tmp_path: Path, ros, node_processes,
                                                                            case: str) -> None:
    from puma_uncertainty.robot.arms import resolve_arm
    from puma_uncertainty.ros.robot_description import robot_description

    node = ros.create_node("test_tf_refusals")
    puma = resolve_arm("puma560")
    if case == "other_arm":  # a UR5's URDF, a PUMA's joint names
        node.create_publisher(String, "/robot_description", LATCHED).publish(
            String(data=robot_description(resolve_arm("ur5"))))
    pub = node.create_publisher(JointState, "/joint_states", SENSOR_STREAM)
    status: list[dict[str, str]] = []
    node.create_subscription(DiagnosticArray, "/recorder/status",
                             lambda m: status.append({kv.key: kv.value for kv in m.status[0].values}), LATCHED)
    bag = tmp_path / "bag"
    proc = node_processes.start("recorder", {"output": str(bag), "topics": ["/joint_states", "/robot_description"],
                                             "discovery_period": 0.1})
    wait_until(lambda: pub.get_subscription_count() > 0, WAIT, "the recorder's subscription")
    for _ in range(100):
        pub.publish(JointState(name=list(puma.joint_names), position=list(puma.home)))
    counts = {"/joint_states": "100", **({"/robot_description": "1"} if case == "other_arm" else {})}
    wait_until(lambda: bool(status) and counts.items() <= status[-1].items(), WAIT, "the recorder's counts")
    assert proc.stop(signal.SIGINT) == 0, proc.log_text()[-3000:]
    log = proc.log_text()
    lines = [x for x in log.splitlines() if "no /tf" in x]
    assert len(lines) == 1, log
    if case == "no_urdf":
        assert "no /tf in the bag: /robot_description not recorded" in lines[0], log
    else:
        assert ("no /tf: the URDF's joints shoulder_pan_joint, shoulder_lift_joint, elbow_joint, wrist_1_joint, "
                "wrist_2_joint, wrist_3_joint are not in /joint_states (it names joint_1,") in lines[0]
    counts = {t: c for t, (_, c) in topics(bag).items()}
    assert "/tf" not in counts and counts["/joint_states"] == 100  # the recording went on
