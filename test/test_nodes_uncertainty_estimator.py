"""The uncertainty_estimator node in-process: topics, services, bad input, persistence; and the
control-uncertainty experiment through puma_sim's public topics, with a bag fed to the offline
estimator.

The puma_sim experiment here is the CI-sized one (16 directions x 1 place x 3 runs = 48 lines with a
shorter move and settle: puma_sim runs a few times faster than real time on the shared
CI machine, the paper's 720 lines take tens of minutes); `-m slow` runs the paper's 720 lines through
ROS instead.
"""
import time

import numpy as np
import pytest
from geometry_msgs.msg import PoseWithCovarianceStamped, TwistStamped
from rclpy.parameter import Parameter
from std_srvs.srv import Trigger

from puma_uncertainty.estimation.estimator import EstimatorConfig, UncertaintyEstimator
from puma_uncertainty.protocols.control import ControlUncertaintyProtocol, effective_sigma_c, simulate
from puma_uncertainty.nodes.uncertainty_estimator import UncertaintyEstimatorNode
from puma_uncertainty.ros.estimate_message import estimate_key_values, parse_estimate
from puma_uncertainty.ros.conversions import array_to_point, array_to_vector3, to_time
from puma_uncertainty.ros.qos import COMMANDS, LATCHED, SENSOR_STREAM
from ros_helpers import Collector, RosSession, idle, last_stamp, set_sim_paused, wait_until
from test_experiments_control_uncertainty import assert_ls_and_ml_agree

pytestmark = pytest.mark.ros  # starts ROS 2 nodes

SIGMA_C, SIGMA_M = 2.54e-4, 1.4e-3
MIDDLE = (("middle", (0.60, -0.15005, 0.50)),)
SMALL = ControlUncertaintyProtocol(n_runs=3, places=MIDDLE, move_time=1.0, settle=0.3, hold=0.55)
REAL_TIME_FACTOR = 5.0
FEED = ControlUncertaintyProtocol(n_runs=2, places=MIDDLE)  # 32 lines for the node tests


@pytest.fixture
def ros():
    """A RosSession with four executor threads: the estimator in process, its peers, a client."""
    with RosSession("estimator_test", threads=4) as session:
        yield session


def estimator(ros, **parameters):
    """An UncertaintyEstimatorNode in ``ros`` (its parameters overridden)."""
    return ros.add(UncertaintyEstimatorNode(context=ros.context, parameter_overrides=[
        Parameter(k, value=v) for k, v in parameters.items()]))


def trigger(ros, service, timeout=60.0):
    answer = ros.call(Trigger, service, timeout=timeout)
    assert answer is not None, f"{service} did not answer"
    return answer


def feed(ros, node, estimator_node, streams, chunk=90):
    """Publish the streams in time order, in chunks, waiting for the estimator to take each."""
    cmd = node.create_publisher(TwistStamped, "cmd_vel", COMMANDS)
    pose = node.create_publisher(PoseWithCovarianceStamped, "tool_pose", SENSOR_STREAM)
    wait_until(lambda: cmd.get_subscription_count() > 0 and pose.get_subscription_count() > 0, what="subscribers")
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
        wait_until(lambda: est.n_poses + est.n_invalid >= target, what="poses delivered")
    wait_until(lambda: est.n_commands >= n_c0 + len(ct), what="commands delivered")


@pytest.fixture(scope="module")
def small_streams():
    ex = simulate(FEED, SIGMA_C, SIGMA_M, np.random.default_rng(7), rate=25.0, lines=FEED.lines(with_ik=False))
    return ex.command_times, ex.command_velocities, ex.pose_times, ex.pose_positions


def latest_estimate(ros, timeout=10.0) -> dict:
    msg = ros.latest("/uncertainty/estimate", "diagnostic_msgs/msg/DiagnosticArray", timeout)
    assert msg is not None, "no latched estimate"
    return parse_estimate(msg)


def test_fit_publishes_the_documented_keys_latched(ros, small_streams):
    est_node = estimator(ros)
    peer = ros.node
    feed(ros, peer, est_node, small_streams)
    answer = trigger(ros, "/uncertainty_estimator/fit")
    assert answer.success, answer.message
    assert "sigma_c=" in answer.message
    values = latest_estimate(ros)  # a late subscriber still gets it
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
    est_node = estimator(ros)
    peer = ros.node
    answer = trigger(ros, "/uncertainty_estimator/fit")
    assert not answer.success and "no commands" in answer.message
    # runs too short for the first circle
    short = ControlUncertaintyProtocol(n_runs=1, n_directions=4, length=0.02, places=SMALL.places)
    ex = simulate(short, SIGMA_C, SIGMA_M, np.random.default_rng(1), lines=short.lines(with_ik=False))
    feed(ros, peer, est_node, (ex.command_times, ex.command_velocities, ex.pose_times, ex.pose_positions))
    answer = trigger(ros, "/uncertainty_estimator/fit")
    assert not answer.success and "first circle" in answer.message
    trigger(ros, "/uncertainty_estimator/reset")
    feed(ros, peer, est_node, small_streams)
    assert trigger(ros, "/uncertainty_estimator/fit").success
    first = est_node.estimator.estimate
    # a NaN pose is refused, counted, and changes nothing
    ct, cv, pt, pp = small_streams
    feed(ros, peer, est_node, (ct[:0], cv[:0], pt[:1] + 1e4, np.full((1, 3), np.nan)))
    assert est_node.estimator.n_invalid == 1
    # too few samples now (only a dangling command): the fit fails, the estimate stays
    feed(ros, peer, est_node, (np.array([2e4]), np.array([[0.05, 0.0, 0.0]]), pt[:0], pp[:0]))
    answer = trigger(ros, "/uncertainty_estimator/fit")
    assert answer.success  # the dangling run is just rejected; the lines still fit
    before = est_node.estimator.estimate
    assert before.sigma_c == first.sigma_c and before.rejected_reasons == {"not finished": 1}
    est_node.estimator.config = EstimatorConfig(min_samples=10_000)
    answer = trigger(ros, "/uncertainty_estimator/fit")
    assert not answer.success and "too few samples" in answer.message and "previous estimate kept" in answer.message
    assert est_node.estimator.estimate is before
    assert float(latest_estimate(ros)["sigma_c"]) == before.sigma_c


def test_parameters_have_ranges(ros):
    est_node = estimator(ros)
    results = est_node.set_parameters([Parameter("confidence", value=1.5)])
    assert not results[0].successful
    results = est_node.set_parameters([Parameter("circle_spacing", value=0.01)])
    assert results[0].successful and est_node.estimator.config.circle_spacing == 0.01
    assert not est_node.set_parameters([Parameter("chi2_bins", value=2)])[0].successful


def test_samples_survive_a_restart(ros, small_streams, tmp_path):
    state = tmp_path / "estimator_state.npz"
    first = estimator(ros, state_file=str(state))
    peer = ros.node
    feed(ros, peer, first, small_streams)
    assert trigger(ros, "/uncertainty_estimator/fit").success
    sigma_c = first.estimator.estimate.sigma_c
    n_poses = first.estimator.n_poses
    ros.remove(first)  # close() saves
    assert state.is_file()
    second = estimator(ros, state_file=str(state))
    assert second.estimator.n_poses == n_poses
    assert second.estimator.estimate is not None and second.estimator.estimate.sigma_c == sigma_c
    assert float(latest_estimate(ros)["sigma_c"]) == sigma_c
    answer = trigger(ros, "/uncertainty_estimator/reset")
    assert answer.success and second.estimator.n_poses == 0
    ros.remove(second)
    third = estimator(ros, state_file=str(state))
    assert third.estimator.n_poses == 0  # the reset emptied the file too


def test_a_corrupt_state_file_does_not_stop_the_node(ros, tmp_path):
    state = tmp_path / "state.npz"
    state.write_text("not numpy")
    node = estimator(ros, state_file=str(state))
    assert node.estimator.n_poses == 0


# ------------------------------------------------------------------------- through puma_sim

def caught_up(estimator_node, paused_at: float, rate: float) -> None:
    """Until the in-process estimator holds the last pose puma_sim published before it paused at
    ``paused_at`` [s] (reliable and in order: all before it too).  On a loaded machine the estimator
    (sharing this process's GIL with the client) can be seconds behind puma_sim's pose stream."""
    last = last_stamp(paused_at, rate)
    wait_until(lambda: (t := estimator_node.estimator.arrays()[2]).size and float(t.max()) >= last, 300.0,
               f"the estimator's poses up to t = {last:.3f} s")


INTERVAL_LEVEL = 0.9973  # 3 sigma: one run per setting is asserted to cover the truth


def run_sim_experiment(ros, procs, tmp_path, protocol, sigma_c, sigma_m, quantization, seed, lines=None):
    """puma_sim + estimator + recorder + client.

    Returns (live estimate, bag path, wall seconds, the live node's pose stamps of the experiment).
    """
    from puma_uncertainty.clients.control import ControlUncertaintyClient
    from puma_uncertainty.ros.status import status_counts

    # puma_sim and the recorder in processes of their own, as deployed: in-process the physics
    # thread would hold the GIL against the subscribers, and a recorder sharing this process's GIL
    # with the estimator and the client falls behind puma_sim's reliable KEEP_LAST pose stream and
    # loses samples.  Started paused: nothing is published before the readers are there.
    rate = 50.0
    args = {"real_time_factor": REAL_TIME_FACTOR, "seed": seed, "sigma_c": sigma_c, "sigma_m": sigma_m,
            "quantization": quantization, "publish_rate": rate, "start_paused": True, "cmd_vel_timeout": 0.5,
            # the line's speed reached within one control period: no ramp between the commanded
            # path length and the travelled one (a ramp biases sigma_c low; docs/ARCHITECTURE.md)
            "max_tool_acceleration": 50.0}
    sim = procs.start("puma_sim", args)
    bag = tmp_path / f"bag_{seed}"
    recorder = procs.start("recorder", {"output": str(bag), "topics": ["/cmd_vel", "/tool_pose"],
                                        "discovery_period": 0.2})
    # at 95 % per sigma about one seed in ten would not cover (seeds 4-8: 1 of 10 missed)
    est_node = estimator(ros, command_timeout=args["cmd_vel_timeout"], interval_level=INTERVAL_LEVEL)
    client = ControlUncertaintyClient(ros.node, spin=idle)
    status = Collector(ros, {"/recorder/status": "diagnostic_msgs/msg/DiagnosticArray"})

    def counts() -> dict[str, int]:  # messages in the bag so far (the recorder's ~/status)
        seen = status.since("/recorder/status")
        return status_counts(seen[-1]) if seen else {}

    wait_until(lambda: {"/cmd_vel", "/tool_pose"} <= set(counts()), 120.0,
               "puma_sim started and the recorder subscribed", [sim, recorder])
    wait_until(lambda: client.cmd_vel.get_subscription_count() >= 2, what="cmd_vel subscribers")
    # A subscription exists a little before puma_sim's writer has matched it, and the first poses
    # reach only the readers matched by then: run until both readers have poses (matched), pause;
    # every pose after that reaches both.
    set_sim_paused(ros, False)
    wait_until(lambda: est_node.estimator.n_poses > 0 and counts()["/tool_pose"] > 0,
               what="poses in the estimator and the recorder")
    warm = set_sim_paused(ros, True)
    caught_up(est_node, warm, rate)
    before = (est_node.estimator.n_poses, counts()["/tool_pose"])   # (the recorder's: at least)
    set_sim_paused(ros, False)
    start = time.monotonic()
    commanded = client.run(protocol, lines=lines)
    wall = time.monotonic() - start
    # Paused, the bag and the live node end with the same samples: the estimator's up to the pause,
    # then the recorder's as many more (it had taken the warm-up's when counted, or a few less).
    caught_up(est_node, set_sim_paused(ros, True), rate)
    during = est_node.estimator.n_poses - before[0]
    wait_until(lambda: counts()["/tool_pose"] >= before[1] + during, 300.0, "the recorder's poses of the run",
               [recorder])
    assert recorder.stop() == 0, recorder.log_tail(20)   # SIGINT finishes the bag
    answer = trigger(ros, "/uncertainty_estimator/fit")
    if not answer.success:
        est_node.estimator.save_state(tmp_path.parent / "failed_state.npz")
    assert answer.success, (answer.message, [r.reason for r in est_node.estimator.runs().rejected[:3]])
    assert len(commanded) == len(lines if lines is not None else protocol.lines())
    pose_times = est_node.estimator.arrays()[2]
    return est_node.estimator.estimate, bag, wall, pose_times[pose_times > warm]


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
def test_puma_sim_experiment_recovers_sigmas_and_the_bag_gives_the_same_estimate(ros, node_processes, tmp_path,
                                                                                  setting, full):
    from puma_uncertainty.bag.reader import read_messages
    from puma_uncertainty.estimation.offline import estimate_from_bag
    from puma_uncertainty.ros.conversions import to_seconds

    sigma_c, sigma_m, q, seed = SIM_SETTINGS[setting]
    protocol = ControlUncertaintyProtocol() if full else SMALL
    live, bag, wall, run_poses = run_sim_experiment(ros, node_processes, tmp_path, protocol, sigma_c, sigma_m, q,
                                                    seed)
    print(f"\n{setting}: {protocol.n_lines} lines through puma_sim in {wall:.1f} s wall; {live.summary()}")
    assert live.n_runs == protocol.n_lines
    truth_c = effective_sigma_c(sigma_c, q)
    assert live.ml.covers(truth_c, sigma_m) == (True, True), live.summary()
    assert_ls_and_ml_agree(live.ml, live.wls)
    assert_ls_and_ml_agree(live.ml, live.ols)
    # the same settings as the live node: puma_sim's cmd_vel_timeout
    offline = estimate_from_bag(bag, "cmd_vel", "tool_pose", config=EstimatorConfig(command_timeout=0.5,
                                                                                   interval_level=INTERVAL_LEVEL))
    in_bag = {round(to_seconds(m.header.stamp), 6) for _, _, _, m in read_messages(bag, ["/tool_pose"])}
    live_stamps = {round(float(s), 6) for s in run_poses}
    lost = len(live_stamps - in_bag)
    # The recorder may drop a few poses when the machine is loaded (reported, at most 0.1 %); every
    # pose it recorded since the warm-up the live node had too.
    assert lost <= 0.001 * len(live_stamps), f"the bag lost {lost} of the run's {len(live_stamps)} poses"
    assert {s for s in in_bag if s >= min(live_stamps)} <= live_stamps
    assert offline.n_runs == live.n_runs and offline.n_commands == live.n_commands
    if lost == 0:  # the same samples: the same estimate, to the last bit
        assert offline.sigma_c == live.sigma_c and offline.sigma_m == live.sigma_m
        assert offline.ml.sigma_m_interval == live.ml.sigma_m_interval
    else:
        print(f"the bag lost {lost} of {len(live_stamps)} poses: estimates compared to 1 % of the interval widths")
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
    # a Twist is stamped on receipt: simulation time from /clock, as in a bag's record time
    est_node = estimator(ros, **params, **({} if stamped else {"use_sim_time": True}))
    peer = ros.node
    est = est_node.estimator
    publishers = {}
    clock = peer.create_publisher(Clock, "/clock", 10) if not stamped else None
    for topic, type_name, _, _ in commands[:1] + poses:
        if topic not in publishers:
            qos = LATCHED if topic == "/tf_static" else COMMANDS if topic == "/cmd_vel" else SENSOR_STREAM
            publishers[topic] = peer.create_publisher(message_class(type_name), topic, qos)
    wait_until(lambda: all(p.get_subscription_count() > 0 for p in publishers.values()), what="subscribers")
    for k, (topic, type_name, t_ns, msg) in enumerate(commands):
        if clock is not None:
            stamp = Clock()
            stamp.clock.sec, stamp.clock.nanosec = t_ns // 10**9, t_ns % 10**9
            clock.publish(stamp)
            wait_until(lambda: est_node.get_clock().now().nanoseconds == t_ns, what="the clock")
        publishers[topic].publish(bytes(JAZZY.serialize_cdr(msg, type_name)))
        if clock is not None:
            wait_until(lambda: est.n_commands == k + 1, what="the command")
    wait_until(lambda: est.n_commands == len(commands), what="the commands")
    for i in range(0, len(poses), 90):
        for topic, type_name, _, msg in poses[i:i + 90]:
            publishers[topic].publish(bytes(JAZZY.serialize_cdr(msg, type_name)))
        target = min(i + 90, len(poses)) - (1 if pose_kind == "tf" else 0)  # the static message adds no pose
        wait_until(lambda: est.n_poses >= target, what="poses delivered")
    answer = trigger(ros, "/uncertainty_estimator/fit")
    assert answer.success, answer.message
    values = latest_estimate(ros)
    assert int(values["n_runs"]) == offline.n_runs == FEED.n_lines
    assert float(values["sigma_c"]) == pytest.approx(offline.sigma_c, rel=1e-12)
    assert float(values["sigma_m"]) == pytest.approx(offline.sigma_m, rel=1e-12)
    assert float(values["ml.sigma_m.high"]) == pytest.approx(offline.ml.sigma_m_interval[1], rel=1e-12)
