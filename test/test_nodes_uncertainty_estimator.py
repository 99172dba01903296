"""The uncertainty_estimator node in-process: topics, services, bad input, persistence; and the
control-uncertainty experiment through puma_sim's public topics, with a bag fed to the offline
estimator.

The puma_sim experiment here is the CI-sized one (16 directions x 1 place x 3 runs = 48 lines with a
shorter move and settle: puma_sim runs a few times faster than real time on the shared
CI machine, the paper's 720 lines take tens of minutes); `-m slow` runs the paper's 720 lines through
ROS instead.
"""
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseWithCovarianceStamped, TwistStamped
from rclpy.executors import MultiThreadedExecutor
from rclpy.parameter import Parameter
from std_srvs.srv import Trigger

from puma_uncertainty.estimation.estimator import EstimatorConfig, UncertaintyEstimator
from puma_uncertainty.protocols.control import ControlUncertaintyProtocol, effective_sigma_c, simulate
from puma_uncertainty.nodes.uncertainty_estimator import UncertaintyEstimatorNode
from puma_uncertainty.ros.estimate_message import STATUS_NAME, estimate_key_values, parse_estimate
from puma_uncertainty.ros.conversions import array_to_point, array_to_vector3, to_time
from puma_uncertainty.ros.qos import COMMANDS, LATCHED, SENSOR_STREAM
from test_experiments_control_uncertainty import assert_ls_and_ml_agree
from puma_uncertainty.ros.spinning import spin_in_thread

pytestmark = pytest.mark.ros  # starts ROS 2 nodes

SIGMA_C, SIGMA_M = 2.54e-4, 1.4e-3
MIDDLE = (("middle", (0.60, -0.15005, 0.50)),)
SMALL = ControlUncertaintyProtocol(n_runs=3, places=MIDDLE, move_time=1.0, settle=0.3, hold=0.55)
REAL_TIME_FACTOR = 5.0
FEED = ControlUncertaintyProtocol(n_runs=2, places=MIDDLE)  # 32 lines for the node tests


class Ros:
    """Nodes spun by one executor on a background thread; everything torn down at the end."""

    def __init__(self) -> None:
        self.executor = MultiThreadedExecutor(num_threads=4)
        self.nodes: list = []
        self.processes: list = []
        self.thread = spin_in_thread(self.executor)

    def add(self, node):
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def remove(self, node) -> None:
        self.executor.remove_node(node)
        self.nodes.remove(node)
        close = getattr(node, "close", None)
        if callable(close):
            close()
        node.destroy_node()

    def call(self, client, timeout=60.0):
        assert client.wait_for_service(timeout_sec=10.0), client.srv_name
        future = client.call_async(Trigger.Request())
        deadline = time.monotonic() + timeout
        while not future.done():
            assert time.monotonic() < deadline, f"{client.srv_name} did not answer"
            time.sleep(0.01)
        return future.result()

    def shutdown(self) -> None:
        for proc in self.processes:  # only the processes this harness started
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGINT)
                try:
                    proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    os.killpg(proc.pid, signal.SIGKILL)
                    proc.wait()
        for node in list(self.nodes):
            self.remove(node)
        self.executor.shutdown()
        self.thread.join(timeout=10)


@pytest.fixture
def ros():
    rclpy.init()
    harness = Ros()
    try:
        yield harness
    finally:
        harness.shutdown()
        rclpy.try_shutdown()


def wait_for(predicate, timeout=30.0, what="condition"):
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.01)


def feed(ros, node, estimator_node, streams, chunk=90):
    """Publish the streams in time order, in chunks, waiting for the estimator to take each."""
    cmd = node.create_publisher(TwistStamped, "cmd_vel", COMMANDS)
    pose = node.create_publisher(PoseWithCovarianceStamped, "tool_pose", SENSOR_STREAM)
    wait_for(lambda: cmd.get_subscription_count() > 0 and pose.get_subscription_count() > 0, what="subscribers")
    ct, cv, pt, pp = streams
    est = estimator_node.estimator
    n_c0, n_p0 = est.n_commands, est.n_poses
    for t, v in zip(ct, cv):
        msg = TwistStamped()
        msg.header.stamp = to_time(float(t))
        msg.header.frame_id = "base_link"
        msg.twist.linear = array_to_vector3(v)
        cmd.publish(msg)
    for i in range(0, len(pt), chunk):
        for t, p in zip(pt[i:i + chunk], pp[i:i + chunk]):
            msg = PoseWithCovarianceStamped()
            msg.header.stamp = to_time(float(t))
            msg.header.frame_id = "base_link"
            msg.pose.pose.position = array_to_point(p)
            pose.publish(msg)
        target = n_p0 + min(i + chunk, len(pt))
        wait_for(lambda: est.n_poses + est.n_invalid >= target, what="poses delivered")
    wait_for(lambda: est.n_commands >= n_c0 + len(ct), what="commands delivered")


@pytest.fixture(scope="module")
def small_streams():
    ex = simulate(FEED, SIGMA_C, SIGMA_M, np.random.default_rng(7), rate=25.0, lines=FEED.lines(with_ik=False))
    return ex.command_times, ex.command_velocities, ex.pose_times, ex.pose_positions


def latest_estimate(ros, node, timeout=10.0) -> dict:
    got = []
    sub = node.create_subscription(DiagnosticArray, "uncertainty/estimate", got.append, LATCHED)
    wait_for(lambda: got, timeout, "a latched estimate")
    node.destroy_subscription(sub)
    return parse_estimate(got[-1])


def test_fit_publishes_the_documented_keys_latched(ros, small_streams):
    est_node = ros.add(UncertaintyEstimatorNode())
    peer = ros.add(rclpy.create_node("estimator_test_peer"))
    feed(ros, peer, est_node, small_streams)
    answer = ros.call(peer.create_client(Trigger, "/uncertainty_estimator/fit"))
    assert answer.success, answer.message
    assert "sigma_c=" in answer.message
    values = latest_estimate(ros, peer)  # a late subscriber still gets it
    reference = UncertaintyEstimator()
    ct, cv, pt, pp = small_streams
    reference.add_commands(ct, cv)
    reference.add_poses(pt, pp)
    expected = dict(estimate_key_values(reference.fit()))
    assert set(values) == set(expected)
    for key in ("sigma_c", "sigma_m", "ml.sigma_c.low", "ls.sigma_m.high", "wls.sigma_c", "n_runs",
                "distance.5.verdict", "distance.1.chi2", "distance.3.confidence", "model_accepted"):
        assert key in values
    # same numbers (up to the nanosecond rounding of the stamps), same estimate
    assert float(values["sigma_c"]) == pytest.approx(float(expected["sigma_c"]), rel=1e-9)
    assert int(values["n_runs"]) == FEED.n_lines
    assert float(values["ml.sigma_c.low"]) <= SIGMA_C <= float(values["ml.sigma_c.high"])
    assert float(values["ml.sigma_m.low"]) <= SIGMA_M <= float(values["ml.sigma_m.high"])


def test_bad_input_is_refused_and_the_previous_estimate_kept(ros, small_streams):
    est_node = ros.add(UncertaintyEstimatorNode())
    peer = ros.add(rclpy.create_node("estimator_test_peer"))
    fit = peer.create_client(Trigger, "/uncertainty_estimator/fit")
    answer = ros.call(fit)
    assert not answer.success and "no commands" in answer.message
    # runs too short for the first circle
    short = ControlUncertaintyProtocol(n_runs=1, n_directions=4, length=0.02, places=SMALL.places)
    ex = simulate(short, SIGMA_C, SIGMA_M, np.random.default_rng(1), lines=short.lines(with_ik=False))
    feed(ros, peer, est_node, (ex.command_times, ex.command_velocities, ex.pose_times, ex.pose_positions))
    answer = ros.call(fit)
    assert not answer.success and "first circle" in answer.message
    ros.call(peer.create_client(Trigger, "/uncertainty_estimator/reset"))
    feed(ros, peer, est_node, small_streams)
    assert ros.call(fit).success
    first = est_node.estimator.estimate
    # a NaN pose is refused, counted, and changes nothing
    ct, cv, pt, pp = small_streams
    feed(ros, peer, est_node, (ct[:0], cv[:0], pt[:1] + 1e4, np.full((1, 3), np.nan)))
    assert est_node.estimator.n_invalid == 1
    # too few samples now (only a dangling command): the fit fails, the estimate stays
    feed(ros, peer, est_node, (np.array([2e4]), np.array([[0.05, 0.0, 0.0]]), pt[:0], pp[:0]))
    answer = ros.call(fit)
    assert answer.success  # the dangling run is just rejected; the lines still fit
    before = est_node.estimator.estimate
    assert before.sigma_c == first.sigma_c and before.rejected_reasons == {"not finished": 1}
    est_node.estimator.config = EstimatorConfig(min_samples=10_000)
    answer = ros.call(fit)
    assert not answer.success and "too few samples" in answer.message and "previous estimate kept" in answer.message
    assert est_node.estimator.estimate is before
    assert float(latest_estimate(ros, peer)["sigma_c"]) == before.sigma_c


def test_parameters_have_ranges(ros):
    est_node = ros.add(UncertaintyEstimatorNode())
    results = est_node.set_parameters([Parameter("confidence", value=1.5)])
    assert not results[0].successful
    results = est_node.set_parameters([Parameter("circle_spacing", value=0.01)])
    assert results[0].successful and est_node.estimator.config.circle_spacing == 0.01
    assert not est_node.set_parameters([Parameter("chi2_bins", value=2)])[0].successful


def test_samples_survive_a_restart(ros, small_streams, tmp_path):
    state = tmp_path / "estimator_state.npz"
    overrides = [Parameter("state_file", value=str(state))]
    first = ros.add(UncertaintyEstimatorNode(parameter_overrides=overrides))
    peer = ros.add(rclpy.create_node("estimator_test_peer"))
    feed(ros, peer, first, small_streams)
    assert ros.call(peer.create_client(Trigger, "/uncertainty_estimator/fit")).success
    sigma_c = first.estimator.estimate.sigma_c
    n_poses = first.estimator.n_poses
    ros.remove(first)  # close() saves
    assert state.is_file()
    second = ros.add(UncertaintyEstimatorNode(parameter_overrides=overrides))
    assert second.estimator.n_poses == n_poses
    assert second.estimator.estimate is not None and second.estimator.estimate.sigma_c == sigma_c
    assert float(latest_estimate(ros, peer)["sigma_c"]) == sigma_c
    answer = ros.call(peer.create_client(Trigger, "/uncertainty_estimator/reset"))
    assert answer.success and second.estimator.n_poses == 0
    ros.remove(second)
    third = ros.add(UncertaintyEstimatorNode(parameter_overrides=overrides))
    assert third.estimator.n_poses == 0  # the reset emptied the file too


def test_a_corrupt_state_file_does_not_stop_the_node(ros, tmp_path):
    state = tmp_path / "state.npz"
    state.write_text("not numpy")
    node = ros.add(UncertaintyEstimatorNode(parameter_overrides=[Parameter("state_file", value=str(state))]))
    assert node.estimator.n_poses == 0


# ------------------------------------------------------------------------- through puma_sim

def set_paused(node, paused: bool) -> None:
    from std_srvs.srv import SetBool

    client = node.create_client(SetBool, "/puma_sim/set_paused")
    assert client.wait_for_service(timeout_sec=10.0)
    future = client.call_async(SetBool.Request(data=paused))
    wait_for(future.done, what="set_paused")
    assert future.result().success, future.result().message
    node.destroy_client(client)


INTERVAL_LEVEL = 0.9973  # 3 sigma: one run per setting is asserted to cover the truth


def run_sim_experiment(ros, tmp_path, protocol, sigma_c, sigma_m, quantization, seed, lines=None):
    """puma_sim + estimator + recorder + client.

    Returns (live estimate, bag path, wall seconds, poses the bag should hold).
    """
    from puma_uncertainty.clients.control import ControlUncertaintyClient

    # puma_sim and the recorder in processes of their own, as deployed: in-process the physics
    # thread would hold the GIL against the subscribers, and a recorder sharing this process's GIL
    # with the estimator and the client falls behind puma_sim's reliable KEEP_LAST pose stream and
    # loses samples.  Started paused: the live node and the bag must see the same first pose.
    args = {"real_time_factor": REAL_TIME_FACTOR, "seed": seed, "sigma_c": sigma_c, "sigma_m": sigma_m,
            "quantization": quantization, "publish_rate": 50.0, "start_paused": True, "cmd_vel_timeout": 0.5,
            # the line's speed reached within one control period: no ramp between the commanded
            # path length and the travelled one (a ramp biases sigma_c low; docs/ARCHITECTURE.md)
            "max_tool_acceleration": 50.0}
    sim = subprocess.Popen([sys.executable, "-m", "puma_uncertainty.nodes.puma_sim", "--ros-args"]
                           + [x for k, v in args.items() for x in ("-p", f"{k}:={v}")],
                           stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    ros.processes.append(sim)
    bag = tmp_path / f"bag_{seed}"
    recorder = subprocess.Popen([sys.executable, "-m", "puma_uncertainty.nodes.recorder", "--ros-args",
                                 "-p", f"output:={bag}", "-p", "topics:=[/cmd_vel,/tool_pose]",
                                 "-p", "discovery_period:=0.2"],
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    ros.processes.append(recorder)
    # at 95 % per sigma about one seed in ten would not cover (seeds 4-8: 1 of 10 missed)
    est_node = ros.add(UncertaintyEstimatorNode(parameter_overrides=[
        Parameter("command_timeout", value=args["cmd_vel_timeout"]), Parameter("interval_level", value=INTERVAL_LEVEL)]))
    client_node = ros.add(rclpy.create_node("control_uncertainty_client"))
    client = ControlUncertaintyClient(client_node, spin=time.sleep)
    status: list[dict[str, str]] = []
    client_node.create_subscription(DiagnosticArray, "/recorder/status",
                                    lambda m: status.append({kv.key: kv.value for kv in m.status[0].values}), LATCHED)

    def recorded() -> int:  # poses in the bag so far (the recorder's ~/status)
        return int(status[-1].get("/tool_pose", 0)) if status else 0

    def subscribed() -> bool:
        for proc, name in ((sim, "puma_sim"), (recorder, "recorder")):
            assert proc.poll() is None, f"{name} exited with {proc.returncode}: {proc.stderr.read().decode()[-2000:]}"
        return bool(status) and "/cmd_vel" in status[-1] and "/tool_pose" in status[-1]

    wait_for(subscribed, timeout=120.0, what="puma_sim started and the recorder subscribed")
    wait_for(lambda: client.cmd_vel.get_subscription_count() >= 2, what="cmd_vel subscribers")
    # A subscription exists a little before puma_sim's writer has matched it, and the first poses
    # reach only the readers matched by then: run until both readers have poses, pause, let the
    # ones in flight arrive; what came before (reaching one of them only) is counted out.
    start_counts = (est_node.estimator.n_poses, recorded())
    set_paused(client_node, False)
    wait_for(lambda: est_node.estimator.n_poses > start_counts[0] and recorded() > start_counts[1],
             what="poses in the estimator and the recorder")
    set_paused(client_node, True)
    time.sleep(1.0)
    before = (est_node.estimator.n_poses, recorded())
    set_paused(client_node, False)
    start = time.monotonic()
    commanded = client.run(protocol, lines=lines)
    wall = time.monotonic() - start
    # Pause the simulation so that the bag and the live node end with the same samples.
    set_paused(client_node, True)
    time.sleep(1.0)  # the messages in flight arrive
    # On a loaded machine the estimator (in this process, sharing the GIL with the client) can be
    # seconds behind puma_sim's pose stream: its queue (depth 10 000) still holds the last runs'
    # poses.  Fitting then would reject those runs ("0 stationary measurements before the run": no
    # pose after the last one taken) and count too few poses for the bag.  Wait until it has poses
    # past the last command (the stop of the last line), then until its count stops growing.
    t_stop = float(est_node.estimator.arrays()[0].max())

    def caught_up() -> bool:
        t = est_node.estimator.arrays()[2]
        return t.size > 0 and float(t.max()) >= t_stop

    wait_for(caught_up, timeout=120.0, what=f"the estimator's poses up to the last command (t = {t_stop:.3f} s)")
    while True:
        n_poses = est_node.estimator.n_poses
        time.sleep(0.5)
        if est_node.estimator.n_poses == n_poses:
            break
    during = n_poses - before[0]
    deadline = time.monotonic() + 10.0
    while recorded() - before[1] < during and time.monotonic() < deadline:
        time.sleep(0.05)
    os.killpg(recorder.pid, signal.SIGINT)  # finishes the bag
    assert recorder.wait(timeout=30) == 0, recorder.stderr.read().decode()[-2000:]
    answer = ros.call(client_node.create_client(Trigger, "/uncertainty_estimator/fit"))
    if not answer.success:
        est_node.estimator.save_state(tmp_path.parent / "failed_state.npz")
    assert answer.success, (answer.message, [r.reason for r in est_node.estimator.runs().rejected[:3]])
    assert len(commanded) == len(lines if lines is not None else protocol.lines())
    return est_node.estimator.estimate, bag, wall, n_poses - before[0] + before[1]


# The quantized setting keeps sigma_c above the paper's pixel (0.007 in): below it the rounding
# error of a reading depends on where the tool is, not only on chance, and the sigma_c estimate
# of a 48-line run came out low in 1 run of 3 (open: docs/ROBUSTNESS.md).  Over seeds 4-8 (this
# setting and sigma_c = 2e-4 unquantized) the 95 % intervals covered sigma_c 10 times in 10.
SIM_SETTINGS = {  # name: (sigma_c, sigma_m, quantization, seed)
    "sde": (2.54e-4, 1.4e-3, 0.0, 3),
    "sde_quantized": (2.0e-4, 1.4e-3, 1.778e-4, 4),
}


@pytest.mark.parametrize("full", [pytest.param(False, id="ci"), pytest.param(True, id="paper", marks=pytest.mark.slow)])
@pytest.mark.parametrize("setting", [s if s == "sde" else pytest.param(s, marks=pytest.mark.slow) for s in sorted(SIM_SETTINGS)])
def test_puma_sim_experiment_recovers_sigmas_and_the_bag_gives_the_same_estimate(ros, tmp_path, setting, full):
    from puma_uncertainty.estimation.offline import estimate_from_bag

    sigma_c, sigma_m, q, seed = SIM_SETTINGS[setting]
    protocol = ControlUncertaintyProtocol() if full else SMALL
    live, bag, wall, n_poses = run_sim_experiment(ros, tmp_path, protocol, sigma_c, sigma_m, q, seed)
    print(f"\n{setting}: {protocol.n_lines} lines through puma_sim in {wall:.1f} s wall; {live.summary()}")
    assert live.n_runs == protocol.n_lines
    truth_c = effective_sigma_c(sigma_c, q)
    assert live.ml.covers(truth_c, sigma_m) == (True, True), live.summary()
    assert_ls_and_ml_agree(live.ml, live.wls)
    assert_ls_and_ml_agree(live.ml, live.ols)
    # the same settings as the live node: puma_sim's cmd_vel_timeout
    offline = estimate_from_bag(bag, "cmd_vel", "tool_pose", config=EstimatorConfig(command_timeout=0.5,
                                                                                   interval_level=INTERVAL_LEVEL))
    lost = n_poses - offline.n_poses
    # The recorder may drop a few poses when the machine is loaded (reported, at most 0.1 %).
    assert 0 <= lost <= 0.001 * n_poses, f"the bag lost {lost} of {n_poses} poses"
    assert offline.n_runs == live.n_runs and offline.n_commands == live.n_commands
    if lost == 0:  # the same samples: the same estimate, to the last bit
        assert offline.sigma_c == live.sigma_c and offline.sigma_m == live.sigma_m
        assert offline.ml.sigma_m_interval == live.ml.sigma_m_interval
    else:
        print(f"the bag lost {lost} of {n_poses} poses: estimates compared to 1 % of the interval widths")
        for a, b, (lo, hi) in ((offline.sigma_c, live.sigma_c, live.ml.sigma_c_interval),
                               (offline.sigma_m, live.sigma_m, live.ml.sigma_m_interval)):
            assert abs(a - b) <= 0.01 * (hi - lo)


def _importable(type_name: str) -> bool:
    from puma_uncertainty.bag.reader import BagReadError, message_class

    try:
        message_class(type_name)
        return True
    except BagReadError:
        return False


INPUT_KINDS = {  # name: (pose kind of test_estimation_inputs, stamped commands, parameters of the node)
    "PoseStamped": ("pose", True, {"pose_type": "geometry_msgs/msg/PoseStamped"}),
    "Odometry": ("odometry", True, {"pose_type": "nav_msgs/msg/Odometry", "pose_topic": "odom"}),
    "JointState": ("joints", True, {"pose_type": "sensor_msgs/msg/JointState", "pose_topic": "joint_states",
                                    "urdf": "puma560"}),
    "TFMessage": ("tf", True, {"pose_type": "tf2_msgs/msg/TFMessage", "pose_topic": "/tf"}),
    "Twist": ("pose_cov", False, {"command_type": "geometry_msgs/msg/Twist"}),
}


@pytest.mark.parametrize("kind", sorted(INPUT_KINDS))
def test_each_importable_input_kind_gives_the_offline_numbers(ros, tmp_path, kind):
    """The node fed an input kind publishes the estimate the offline path makes of the same messages' bag."""
    from rosgraph_msgs.msg import Clock

    from puma_uncertainty.bag.reader import message_class
    from puma_uncertainty.estimation.offline import InputOptions, estimate_from_bag
    from test_estimation_inputs import JAZZY, Build, command_messages, joint_messages, pose_messages, write_bag

    pose_kind, stamped, params = INPUT_KINDS[kind]
    needed = [params.get("pose_type", "geometry_msgs/msg/PoseWithCovarianceStamped")]
    if not all(_importable(t) for t in needed):
        pytest.skip(f"{needed} not importable here (tf2_msgs is not among this machine's wheels)")
    ex = simulate(FEED, SIGMA_C, SIGMA_M, np.random.default_rng(7), rate=25.0, lines=FEED.lines(with_ik=False))
    b = Build(JAZZY)
    commands = command_messages(b, stamped, ex.command_times, ex.command_velocities)
    poses = (joint_messages(b, ex.pose_times, ex.pose_positions)[0] if pose_kind == "joints"
             else pose_messages(b, pose_kind, ex.pose_times, ex.pose_positions))
    offline = estimate_from_bag(write_bag(tmp_path / "bag", commands + poses),
                                inputs=InputOptions(frame="base_link", tool_frame="tool0", urdf=params.get("urdf", "")))
    overrides = [Parameter(k, value=v) for k, v in params.items()]
    if not stamped:  # a Twist is stamped on receipt: simulation time from /clock, as in a bag's record time
        overrides.append(Parameter("use_sim_time", value=True))
    est_node = ros.add(UncertaintyEstimatorNode(parameter_overrides=overrides))
    peer = ros.add(rclpy.create_node("estimator_input_peer"))
    est = est_node.estimator
    publishers = {}
    clock = peer.create_publisher(Clock, "/clock", 10) if not stamped else None
    for topic, type_name, _, _ in commands[:1] + poses:
        if topic not in publishers:
            qos = LATCHED if topic == "/tf_static" else COMMANDS if topic == "/cmd_vel" else SENSOR_STREAM
            publishers[topic] = peer.create_publisher(message_class(type_name), topic, qos)
    wait_for(lambda: all(p.get_subscription_count() > 0 for p in publishers.values()), what="subscribers")
    for k, (topic, type_name, t_ns, msg) in enumerate(commands):
        if clock is not None:
            stamp = Clock()
            stamp.clock.sec, stamp.clock.nanosec = t_ns // 10**9, t_ns % 10**9
            clock.publish(stamp)
            wait_for(lambda: est_node.get_clock().now().nanoseconds == t_ns, what="the clock")
        publishers[topic].publish(bytes(JAZZY.serialize_cdr(msg, type_name)))
        if clock is not None:
            wait_for(lambda: est.n_commands == k + 1, what="the command")
    wait_for(lambda: est.n_commands == len(commands), what="the commands")
    for i in range(0, len(poses), 90):
        for topic, type_name, _, msg in poses[i:i + 90]:
            publishers[topic].publish(bytes(JAZZY.serialize_cdr(msg, type_name)))
        target = min(i + 90, len(poses)) - (1 if pose_kind == "tf" else 0)  # the static message adds no pose
        wait_for(lambda: est.n_poses >= target, what="poses delivered")
    answer = ros.call(peer.create_client(Trigger, "/uncertainty_estimator/fit"))
    assert answer.success, answer.message
    values = latest_estimate(ros, peer)
    assert int(values["n_runs"]) == offline.n_runs == FEED.n_lines
    assert float(values["sigma_c"]) == pytest.approx(offline.sigma_c, rel=1e-12)
    assert float(values["sigma_m"]) == pytest.approx(offline.sigma_m, rel=1e-12)
    assert float(values["ml.sigma_m.high"]) == pytest.approx(offline.ml.sigma_m_interval[1], rel=1e-12)
