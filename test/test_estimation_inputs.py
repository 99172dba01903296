"""Each input kind a robot records gives the estimate of the PoseWithCovarianceStamped form (ROS-free bags)."""
import numpy as np
import pytest
from ros_helpers import write_bag as write_rosbag2, write_ros1_bag
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from puma_uncertainty.bag.writer import BagWriter
from puma_uncertainty.cli import main
from puma_uncertainty.estimation.offline import InputOptions, estimate_from_bag
from puma_uncertainty.protocols.control import ControlUncertaintyProtocol, simulate

PROTOCOL = ControlUncertaintyProtocol(n_directions=8, n_runs=2, places=(("middle", (0.6, -0.15005, 0.5)),))
JAZZY = get_typestore(Stores.ROS2_JAZZY)
NOETIC = get_typestore(Stores.ROS1_NOETIC)
NOETIC.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage"))


@pytest.fixture(scope="module")
def streams():
    ex = simulate(PROTOCOL, 5e-4, 0.01, np.random.default_rng(7))
    return ex.command_times, ex.command_velocities, ex.pose_times, ex.pose_positions


class Build:
    """Messages of one typestore (the ROS 2 and ROS 1 ones differ by the header's seq)."""

    def __init__(self, store):
        self.s, self.ros1 = store, store is NOETIC
        self.T = store.types

    def header(self, t_ns, frame="base_link"):
        stamp = self.T["builtin_interfaces/msg/Time"](sec=t_ns // 10**9, nanosec=t_ns % 10**9)
        extra = {"seq": 0} if self.ros1 else {}
        return self.T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame, **extra)

    def vec(self, x, kind="Vector3"):
        return self.T[f"geometry_msgs/msg/{kind}"](x=float(x[0]), y=float(x[1]), z=float(x[2]))

    def quat(self, q=(0.0, 0.0, 0.0, 1.0)):
        return self.T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3])

    def twist(self, v):
        return self.T["geometry_msgs/msg/Twist"](linear=self.vec(v), angular=self.vec((0, 0, 0)))

    def pose(self, p):
        return self.T["geometry_msgs/msg/Pose"](position=self.vec(p, "Point"), orientation=self.quat())

    def transform(self, parent, child, t_ns, translation, q):
        tf = self.T["geometry_msgs/msg/Transform"](translation=self.vec(translation), rotation=self.quat(q))
        return self.T["geometry_msgs/msg/TransformStamped"](header=self.header(t_ns, parent), child_frame_id=child,
                                                            transform=tf)


def _ns(t):
    return int(round(float(t) * 1e9))


def _rot(q):
    x, y, z, w = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


Q_A = tuple(np.array([0.1, -0.2, 0.3, 0.9]) / np.linalg.norm([0.1, -0.2, 0.3, 0.9]))
T_A, T_B, Q_D = np.array([0.1, -0.05, 0.3]), np.array([0.0, 0.02, 0.11]), (0.0, 1.0, 0.0, 0.0)


def pose_messages(b: Build, kind, pt, pp):
    """(topic, type, t_ns, message) of the measured positions in form ``kind``."""
    out = []
    if kind == "tf":
        statics = [b.transform("base_link", "link_a", 0, T_A, Q_A), b.transform("flange", "tool0", 0, T_B, Q_D)]
        out.append(("/tf_static", "tf2_msgs/msg/TFMessage", 0, b.T["tf2_msgs/msg/TFMessage"](transforms=statics)))
    for t, p in zip(pt, pp):
        n = _ns(t)
        if kind == "pose_cov":
            cov = b.T["geometry_msgs/msg/PoseWithCovariance"](pose=b.pose(p), covariance=np.zeros(36))
            out.append(("/tool_pose", "geometry_msgs/msg/PoseWithCovarianceStamped", n,
                        b.T["geometry_msgs/msg/PoseWithCovarianceStamped"](header=b.header(n), pose=cov)))
        elif kind == "pose":
            out.append(("/tool_pose", "geometry_msgs/msg/PoseStamped", n,
                        b.T["geometry_msgs/msg/PoseStamped"](header=b.header(n), pose=b.pose(p))))
        elif kind == "odometry":
            cov = b.T["geometry_msgs/msg/PoseWithCovariance"](pose=b.pose(p), covariance=np.zeros(36))
            tw = b.T["geometry_msgs/msg/TwistWithCovariance"](twist=b.twist((0, 0, 0)), covariance=np.zeros(36))
            out.append(("/odom", "nav_msgs/msg/Odometry", n, b.T["nav_msgs/msg/Odometry"](
                header=b.header(n), child_frame_id="tool0", pose=cov, twist=tw)))
        elif kind == "tf":
            # base -(static A)-> link_a -(dynamic D)-> flange -(static B)-> tool0 ends at p
            d = _rot(Q_A).T @ (p - T_A) - _rot(Q_D) @ T_B
            msg = b.T["tf2_msgs/msg/TFMessage"](transforms=[b.transform("link_a", "flange", n, d, Q_D),
                                                            b.transform("base_link", "other", n, p, Q_D)])
            out.append(("/tf", "tf2_msgs/msg/TFMessage", n, msg))
    return out


def command_messages(b: Build, stamped, ct, cv):
    if stamped:
        return [("/cmd_vel", "geometry_msgs/msg/TwistStamped", _ns(t),
                 b.T["geometry_msgs/msg/TwistStamped"](header=b.header(_ns(t)), twist=b.twist(v)))
                for t, v in zip(ct, cv)]
    return [("/cmd_vel", "geometry_msgs/msg/Twist", _ns(t), b.twist(v)) for t, v in zip(ct, cv)]


def write_bag(path, records, ros1=False):
    """``records`` (messages of the typestore) serialized into a ROS 1 bag or a rosbag2."""
    if ros1:
        return write_ros1_bag(path, [(topic, type_name, t_ns, NOETIC.serialize_ros1(msg, type_name))
                                     for topic, type_name, t_ns, msg in records], NOETIC)
    return write_rosbag2(path, [(topic, type_name, t_ns, msg if isinstance(msg, bytes)
                                 else bytes(JAZZY.serialize_cdr(msg, type_name)))
                                for topic, type_name, t_ns, msg in records])


def _same(a, b):
    assert a.n_runs == b.n_runs and a.n_crossings == b.n_crossings
    assert a.sigma_c == pytest.approx(b.sigma_c, rel=1e-9)
    assert a.sigma_m == pytest.approx(b.sigma_m, rel=1e-9)
    assert a.ml.sigma_m_interval == pytest.approx(b.ml.sigma_m_interval, rel=1e-9)


@pytest.fixture(scope="module")
def reference(streams, tmp_path_factory):
    ct, cv, pt, pp = streams
    b = Build(JAZZY)
    bag = write_bag(tmp_path_factory.mktemp("ref") / "bag",
                    command_messages(b, True, ct, cv) + pose_messages(b, "pose_cov", pt, pp))
    return estimate_from_bag(bag)


@pytest.mark.parametrize("kind,stamped,ros1", [("pose", True, False), ("odometry", True, False),
                                                 ("tf", True, False), ("pose_cov", False, False),
                                                 ("pose_cov", True, True), ("tf", False, True)])
def test_each_input_kind_gives_the_pose_with_covariance_estimate(tmp_path, streams, reference, kind, stamped, ros1):
    ct, cv, pt, pp = streams
    b = Build(NOETIC if ros1 else JAZZY)
    path = tmp_path / ("bag.bag" if ros1 else "bag")
    bag = write_bag(path, command_messages(b, stamped, ct, cv) + pose_messages(b, kind, pt, pp), ros1=ros1)
    inputs = InputOptions(frame="base_link", tool_frame="tool0")
    _same(estimate_from_bag(bag, inputs=inputs), reference)


def joint_messages(b: Build, pt, pp):
    """JointState records of the PUMA reaching each position (Newton steps), and the positions reached."""
    from puma_uncertainty.robot.arm_kinematics import ArmKinematics
    from puma_uncertainty.robot.arms import resolve_arm

    spec = resolve_arm("puma560")
    q, records, positions = np.array(spec.home, dtype=float), [], []
    with ArmKinematics(spec) as kin:
        for t, p in zip(pt, pp):
            for _ in range(30):
                error = p - kin.fk(q)[:3, 3]
                if np.linalg.norm(error) < 1e-10:
                    break
                q = q + np.linalg.lstsq(kin.jacobian(q)[:3], error, rcond=None)[0]
            positions.append(kin.fk(q)[:3, 3])
            records.append(("/joint_states", "sensor_msgs/msg/JointState", _ns(t), b.T["sensor_msgs/msg/JointState"](
                header=b.header(_ns(t)), name=list(spec.joint_names)[::-1], position=np.array(q[::-1]),
                velocity=np.zeros(0), effort=np.zeros(0))))
    return records, np.array(positions)


def _rclpy_header(m):
    from std_msgs.msg import Header

    header = Header(frame_id=m.header.frame_id)
    header.stamp.sec, header.stamp.nanosec = m.header.stamp.sec, m.header.stamp.nanosec
    return header


def test_joint_states_through_the_urdf_give_the_estimate_of_their_positions(tmp_path, streams):
    ct, cv, pt, pp = streams
    b = Build(JAZZY)
    joints, positions = joint_messages(b, pt, pp)
    # as a ROS 2 driver publishes them: serialized by rclpy (Fast DDS pads the empty arrays)
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    joints = [(topic, kind, n, serialize_message(JointState(
        header=_rclpy_header(m), name=list(m.name), position=[float(x) for x in m.position])))
        for topic, kind, n, m in joints]
    commands = command_messages(b, True, ct, cv)
    from_joints = estimate_from_bag(write_bag(tmp_path / "joints", commands + joints),
                                    inputs=InputOptions(urdf="puma560", tool_frame="tool0"))
    poses = pose_messages(b, "pose_cov", pt, positions)
    _same(from_joints, estimate_from_bag(write_bag(tmp_path / "poses", commands + poses)))


def test_topics_found_by_type_and_ambiguity_listed(tmp_path, streams, capsys):
    ct, cv, pt, pp = streams
    b = Build(JAZZY)
    poses = pose_messages(b, "pose_cov", pt, pp)
    twice = poses + [("/other_pose",) + r[1:] for r in poses]
    bag = write_bag(tmp_path / "two", command_messages(b, True, ct, cv) + twice)
    with pytest.raises(ValueError, match="several candidates.*/other_pose.*/tool_pose"):
        estimate_from_bag(bag)
    assert estimate_from_bag(bag, pose_topic="other_pose").n_runs == PROTOCOL.n_lines
    # a topic without messages is no candidate
    with BagWriter(tmp_path / "one", "mcap") as w:
        w.add_topic("/idle/cmd_vel", "geometry_msgs/msg/TwistStamped")
        for topic, type_name, t_ns, msg in sorted(command_messages(b, True, ct, cv) + poses, key=lambda r: r[2]):
            if not w.has_topic(topic):
                w.add_topic(topic, type_name)
            w.write(topic, bytes(JAZZY.serialize_cdr(msg, type_name)), t_ns)
    assert estimate_from_bag(tmp_path / "one").n_runs == PROTOCOL.n_lines
    # neither usable commands nor poses: one line, exit code 2, the types looked for and found
    nothing = write_bag(tmp_path / "nothing", [("/chatter", "std_msgs/msg/String", 1,
                                                b.T["std_msgs/msg/String"](data="x"))])
    assert main(["estimate", "--bag", str(nothing)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "/chatter (std_msgs/msg/String)" in err, err
    for looked_for in ("geometry_msgs/msg/TwistStamped", "geometry_msgs/msg/Twist", "nav_msgs/msg/Odometry",
                       "tf2_msgs/msg/TFMessage", "geometry_msgs/msg/PoseStamped"):
        assert looked_for in err, err
