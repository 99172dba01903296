"""The tests' one set of helpers for ROS and node processes (every test uses these; issue 26).

* The loopback guard: :func:`isolate_worker` (conftest calls it before any rclpy import) applies the
  loopback-only DDS profile and gives each pytest-xdist worker ROS domains of its own
  (:func:`domain`: the worker's, and spare ones for a run beside it, e.g. two suites at once).
* Waiting: :func:`wait_until` is the one bounded wait on a condition; nothing sleeps to let
  something happen.
* ROS sessions: :class:`RosSession` is an rclpy context of the test's own with a client node spun
  by an executor thread; in-process nodes join it (``add``), it calls services (asked again when a
  fresh client's first answer is lost), reads the graph, parameters and ``/rosout``.
  :class:`SimHarness` is puma_sim in-process in such a session, with what its tests record.
* Node processes: :class:`ChildNode` (the package's NodeProcess of ``puma_uncertainty.nodes.<name>``:
  its own process group, one log file, stopped by signals then SIGKILL of the group) and
  :class:`Processes` (a set of them, stopped together); :func:`run_command` runs any command in a
  process group of its own and ends the group whatever happens.
* Bags: :func:`write_bag` writes a temporary rosbag2 from (topic, type, time, CDR bytes) records,
  :func:`stream_records` the control experiment's streams as such records.

ROS is imported lazily: the ROS-free tests import this module without rclpy.
"""
from __future__ import annotations

import contextlib
import math
import os
import random
import re
import signal
import subprocess
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from puma_uncertainty.clients.processes import NodeProcess

# -- the loopback guard and the ROS domains --------------------------------------------------------
DOMAINS_PER_WORKER = 4      # the worker's own and 3 spare ones (3 simulators, 2 suites at once)
DOMAIN_BASE = "PUMA_UNCERTAINTY_TEST_DOMAIN"   # the run's first domain: the workers count from it


def worker_index() -> int:
    """0, 1, ... for pytest-xdist's workers gw0, gw1, ...; 0 without xdist."""
    name = os.environ.get("PYTEST_XDIST_WORKER", "")
    return int(name[2:]) if name.startswith("gw") and name[2:].isdigit() else 0


def domain(spare: int = 0) -> int:
    """This worker's ROS domain (``spare`` 0) or one of its spare ones (1 .. DOMAINS_PER_WORKER - 1),
    in 1 .. 200 (the port range of every domain stays below 65535)."""
    if not 0 <= spare < DOMAINS_PER_WORKER:
        raise ValueError(f"spare={spare}: a worker has domains 0 .. {DOMAINS_PER_WORKER - 1}")
    base = int(os.environ[DOMAIN_BASE])
    return 1 + (base - 1 + DOMAINS_PER_WORKER * worker_index() + spare) % 200


def isolate_worker() -> None:
    """The loopback DDS profile and this worker's ROS domain in os.environ (the child processes
    inherit both).  Before any rclpy import: the profile is read at the first participant."""
    from puma_uncertainty.ros.dds import apply_dds_profile

    apply_dds_profile()
    # ./dev gives the run a random domain; the controller passes it to its workers
    os.environ.setdefault(DOMAIN_BASE, os.environ.get("ROS_DOMAIN_ID")
                          or str(random.Random(os.getpid()).randint(100, 199)))
    os.environ["ROS_DOMAIN_ID"] = str(domain())


# -- waiting ---------------------------------------------------------------------------------------
def wait_until(predicate: Callable[[], Any], timeout: float = 30.0, what: str = "the condition",
               processes: Iterable[NodeProcess] = ()) -> Any:
    """``predicate()``'s first true value within ``timeout`` [s] (a bound, not a timing claim);
    AssertionError naming ``what`` otherwise, or as soon as one of ``processes`` has exited."""
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        for proc in processes:
            if not proc.alive():
                raise AssertionError(f"{proc.name} exited ({proc.proc.returncode}) while waiting for {what}: "
                                     f"{proc.log_tail(20)}")
        if time.monotonic() > deadline:
            raise AssertionError(f"gave up waiting {timeout:g} s for {what}")
        idle(0.005)


def idle(seconds: float) -> None:
    """Let ``seconds`` pass: the tests' one poll (:func:`wait_until`'s, and the package's clients',
    ``spin=idle``, whose nodes an executor thread spins), for conditions that signal nothing."""
    time.sleep(seconds)


def future_result(future: Any, timeout: float, what: str) -> Any:
    """The result of an rclpy future that another thread completes, waited for on its callback."""
    done = threading.Event()
    future.add_done_callback(lambda _f: done.set())
    if not (future.done() or done.wait(timeout)):
        raise AssertionError(f"no result within {timeout:g} s: {what}")
    return future.result()


# -- ROS sessions ----------------------------------------------------------------------------------
@dataclass
class LogLine:
    name: str
    level: int
    msg: str
    wall: float


class RosoutListener:
    """Collects /rosout lines (reliable, transient local, depth 1000: what rcl's rosout offers)."""

    def __init__(self, node: Any) -> None:
        from rcl_interfaces.msg import Log
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

        qos = QoSProfile(depth=1000, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.lines: list[LogLine] = []
        self._lock = threading.Lock()
        self.sub = node.create_subscription(Log, "/rosout", self._on_log, qos)

    def _on_log(self, msg: Any) -> None:
        level = msg.level[0] if isinstance(msg.level, (bytes, bytearray)) else int(msg.level)  # `byte` field
        with self._lock:
            self.lines.append(LogLine(msg.name, level, msg.msg, time.monotonic()))

    def select(self, node: str | None = None, min_level: int = 30, pattern: str | None = None,
               since: float = 0.0) -> list[LogLine]:
        rx = re.compile(pattern, re.IGNORECASE) if pattern else None
        with self._lock:
            lines = list(self.lines)
        return [ln for ln in lines if (node is None or ln.name == node) and ln.level >= min_level
                and ln.wall >= since and (rx is None or rx.search(ln.msg))]

    def wait_for(self, pattern: str, node: str | None = None, timeout: float = 10.0, since: float = 0.0,
                 min_level: int = 30) -> LogLine | None:
        """The first line matching ``pattern`` within ``timeout`` [s], None if none came."""
        try:
            return wait_until(lambda: self.select(node, min_level, pattern, since), timeout, pattern)[0]
        except AssertionError:
            return None


class RosSession:
    """An rclpy context of the test's own, a client node ``node``, an executor thread spinning it and
    the in-process nodes added to it (``threads`` 1: a single-threaded executor; ``spin`` False: no
    thread, the test spins ``executor`` itself); ``rosout``: a /rosout listener from the start.
    ``close()`` (or the ``with`` block) tears it all down."""

    def __init__(self, name: str = "test_client", threads: int = 2, rosout: bool = False, spin: bool = True) -> None:
        import rclpy
        from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions

        from puma_uncertainty.ros.spinning import spin_in_thread

        self.context = rclpy.Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.executor = (SingleThreadedExecutor(context=self.context) if threads == 1
                         else MultiThreadedExecutor(num_threads=threads, context=self.context))
        self.nodes: list[Any] = []
        self.node = self.add(rclpy.create_node(name, context=self.context))
        self._thread = spin_in_thread(self.executor, name) if spin else None
        self.rosout = RosoutListener(self.node) if rosout else None
        self._clients: dict[tuple[str, str], Any] = {}

    # nodes ----------------------------------------------------------------------------------
    def add(self, node: Any) -> Any:
        """``node`` (made with ``context=session.context``) spun by this session; returned."""
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def create_node(self, name: str, **kwargs: Any) -> Any:
        import rclpy

        return self.add(rclpy.create_node(name, context=self.context, **kwargs))

    def remove(self, node: Any) -> None:
        """Stop spinning ``node``, close it (what a node saves at shutdown) and destroy it."""
        self.executor.remove_node(node)
        self.nodes.remove(node)
        close = getattr(node, "close", None)
        if callable(close):
            close()
        node.destroy_node()

    def close(self) -> None:
        import rclpy

        for node in reversed(self.nodes):
            close = getattr(node, "close", None)
            if callable(close) and node is not self.node:
                close()
        try:
            self.executor.shutdown(timeout_sec=5.0)
            if self._thread is not None:
                self._thread.join(timeout=10.0)
            for node in reversed(self.nodes):
                node.destroy_node()
        finally:
            rclpy.try_shutdown(context=self.context)

    def __enter__(self) -> RosSession:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    # graph ----------------------------------------------------------------------------------
    def wait_for_node(self, name: str, timeout: float = 60.0, proc: NodeProcess | None = None,
                      services: Iterable[str] = ()) -> None:
        """Until node ``name`` (at the root) is in the graph and ``services`` (absolute names) are offered.

        The services are looked up in the whole graph, not by node: a restarted node's predecessor
        may linger in the graph under the same name a while, and a query by node answers for the
        first of the two (rmw's graph cache), which offers nothing."""
        wanted = set(services)

        def up() -> bool:
            if (name, "/") not in self.node.get_node_names_and_namespaces():
                return False
            return wanted <= {n for n, _ in self.node.get_service_names_and_types()}
        try:
            wait_until(up, timeout, f"{name} in the graph with {sorted(wanted)}", [proc] if proc else [])
        except AssertionError as error:   # what the graph held instead
            nodes = self.node.get_node_names_and_namespaces()
            offered = (sorted(n for n, _ in self.node.get_service_names_and_types_by_node(name, "/"))
                       if (name, "/") in nodes else None)
            raise AssertionError(f"{error}; nodes {sorted(nodes)}, {name}'s services {offered}") from None

    def subscriptions_of(self, name: str) -> dict[str, str]:
        return {t: types[0] for t, types in self.node.get_subscriber_names_and_types_by_node(name, "/")}

    def publications_of(self, name: str) -> dict[str, str]:
        return {t: types[0] for t, types in self.node.get_publisher_names_and_types_by_node(name, "/")}

    def services_of(self, name: str) -> dict[str, str]:
        return {t: types[0] for t, types in self.node.get_service_names_and_types_by_node(name, "/")}

    def subscription_qos(self, topic: str, node_name: str) -> Any:
        for info in self.node.get_subscriptions_info_by_topic(topic):
            if info.node_name == node_name:
                return info.qos_profile
        return None

    def publisher_for(self, topic: str, type_name: str, node_name: str, depth: int = 5000) -> Any:
        """A publisher matching ``node_name``'s subscription QoS (reliability, durability), deep."""
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

        qos = self.subscription_qos(topic, node_name)
        rel = ReliabilityPolicy.RELIABLE if qos is None or qos.reliability == ReliabilityPolicy.RELIABLE \
            else ReliabilityPolicy.BEST_EFFORT
        dur = DurabilityPolicy.TRANSIENT_LOCAL if qos is not None and \
            qos.durability == DurabilityPolicy.TRANSIENT_LOCAL else DurabilityPolicy.VOLATILE
        profile = QoSProfile(depth=depth, history=HistoryPolicy.KEEP_LAST, reliability=rel, durability=dur)
        return self.node.create_publisher(message_class(type_name), topic, profile)

    @staticmethod
    def wait_matched(pub: Any, n: int = 1, timeout: float = 30.0) -> None:
        wait_until(lambda: pub.get_subscription_count() >= n, timeout, f"{n} subscriber(s) on {pub.topic_name}")

    # topics ---------------------------------------------------------------------------------
    def latest(self, topic: str, type_name: str, timeout: float = 10.0) -> Any:
        """The latched (transient local) message on ``topic``; None if none within ``timeout`` [s]."""
        from puma_uncertainty.ros.qos import LATCHED

        got: list[Any] = []
        sub = self.node.create_subscription(message_class(type_name), topic, got.append, LATCHED)
        try:
            wait_until(lambda: got, timeout, f"a message on {topic}")
            return got[-1]
        except AssertionError:
            return None
        finally:
            self.node.destroy_subscription(sub)

    # services -------------------------------------------------------------------------------
    def client(self, srv_type: type | str, name: str) -> Any:
        cls = service_class(srv_type) if isinstance(srv_type, str) else srv_type
        key = (name, cls.__name__)
        if key not in self._clients:
            self._clients[key] = self.node.create_client(cls, name)
        return self._clients[key]

    def call(self, srv_type: type | str, name: str, request: Any = None, timeout: float = 30.0,
             attempt: float = 5.0) -> Any:
        """The answer of service ``name`` to ``request`` (its type's default request if None), asked
        again every ``attempt`` [s] while none comes (a fresh client's first answer can be lost);
        None if there is none within ``timeout`` [s]."""
        from puma_uncertainty.ros.service_call import ServiceCallError, call_service

        cli = self.client(srv_type, name)
        if request is None:
            request = (service_class(srv_type) if isinstance(srv_type, str) else srv_type).Request()
        try:
            return call_service(cli, request, timeout=timeout, attempt=attempt)
        except ServiceCallError:
            return None

    # parameters -----------------------------------------------------------------------------
    def list_parameters(self, node: str) -> list[str]:
        from rcl_interfaces.srv import ListParameters

        res = self.call(ListParameters, f"/{node}/list_parameters", ListParameters.Request())
        assert res is not None, f"/{node}/list_parameters did not answer"
        return list(res.result.names)

    def describe_parameters(self, node: str, names: Sequence[str]) -> dict[str, Any]:
        from rcl_interfaces.srv import DescribeParameters

        res = self.call(DescribeParameters, f"/{node}/describe_parameters", DescribeParameters.Request(names=list(names)))
        assert res is not None, f"/{node}/describe_parameters did not answer"
        return {d.name: d for d in res.descriptors}

    def get_parameters(self, node: str, names: Sequence[str]) -> dict[str, Any]:
        """name -> Python value (from ParameterValue)."""
        from rcl_interfaces.srv import GetParameters

        res = self.call(GetParameters, f"/{node}/get_parameters", GetParameters.Request(names=list(names)))
        assert res is not None, f"/{node}/get_parameters did not answer"
        if len(res.values) == len(names):
            return {n: parameter_value(v) for n, v in zip(names, res.values)}
        out = {}  # rclpy leaves unset parameters out of the answer: one at a time then
        for name in names:
            one = self.call(GetParameters, f"/{node}/get_parameters", GetParameters.Request(names=[name]))
            assert one is not None, f"/{node}/get_parameters did not answer"
            out[name] = parameter_value(one.values[0]) if one.values else None
        return out

    def set_parameter(self, node: str, name: str, value: Any) -> Any:
        """Set one parameter from a rcl_interfaces ParameterValue; the SetParametersResult (None: no answer)."""
        from rcl_interfaces.msg import Parameter
        from rcl_interfaces.srv import SetParameters

        res = self.call(SetParameters, f"/{node}/set_parameters",
                        SetParameters.Request(parameters=[Parameter(name=name, value=value)]), timeout=20.0)
        return None if res is None else res.results[0]


def message_class(type_name: str) -> type:
    """The Python class of ``pkg/msg/Name`` (or ``pkg/Name``)."""
    import importlib

    parts = type_name.split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    return getattr(importlib.import_module(".".join(parts[:-1])), parts[-1])


def service_class(type_name: str) -> type:
    return message_class(type_name if type_name.count("/") == 2 else type_name.replace("/", "/srv/", 1))


def parameter_value(v: Any) -> Any:
    """The Python value of a rcl_interfaces/ParameterValue."""
    return {1: lambda: v.bool_value, 2: lambda: v.integer_value, 3: lambda: v.double_value,
            4: lambda: v.string_value, 5: lambda: bytes(v.byte_array_value), 6: lambda: list(v.bool_array_value),
            7: lambda: list(v.integer_array_value), 8: lambda: list(v.double_array_value),
            9: lambda: list(v.string_array_value)}.get(v.type, lambda: None)()


def make_parameter_value(type_id: int, value: Any) -> Any:
    from rcl_interfaces.msg import ParameterValue

    attr = {1: "bool_value", 2: "integer_value", 3: "double_value", 4: "string_value", 5: "byte_array_value",
            6: "bool_array_value", 7: "integer_array_value", 8: "double_array_value", 9: "string_array_value"}
    pv = ParameterValue(type=type_id)
    if type_id in attr:
        setattr(pv, attr[type_id], [bytes([b]) for b in value] if type_id == 5 else value)
    return pv


# Topics the project publishes latched (transient local): subscribe to them the same way.
LATCHED_TOPICS = {"/uncertainty/estimate", "/uncertainty_estimator/status", "/recorder/status",
                  "/velocity_profile", "/planner/success_probability",
                  "/planner/success_map", "/peg_in_hole/success_probability", "/peg_in_hole/plan"}


class Collector:
    """Subscribes to topics (any types) and keeps every message with its arrival time, thread-safe."""

    def __init__(self, session: RosSession, topics: Mapping[str, str], keep: int = 100_000) -> None:
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

        self.messages: dict[str, list[tuple[float, Any]]] = {t: [] for t in topics}
        self._lock = threading.Lock()
        self._keep = keep
        self.session = session
        self.subs = []
        for topic, type_name in topics.items():
            qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL if topic in LATCHED_TOPICS
                             else DurabilityPolicy.VOLATILE)
            self.subs.append(session.node.create_subscription(message_class(type_name), topic,
                                                              self._callback(topic), qos))

    def _callback(self, topic: str) -> Callable[[Any], None]:
        def on(msg: Any) -> None:
            with self._lock:
                box = self.messages[topic]
                if len(box) < self._keep:
                    box.append((time.monotonic(), msg))
        return on

    def count(self, topic: str) -> int:
        with self._lock:
            return len(self.messages[topic])

    def since(self, topic: str, t: float = 0.0) -> list[Any]:
        with self._lock:
            return [m for w, m in self.messages[topic] if w >= t]

    def close(self) -> None:
        for sub in self.subs:
            self.session.node.destroy_subscription(sub)
        self.subs = []


def publish_paced(pub: Any, messages: Iterable[Any], chunk: int = 50, timeout: float = 30.0) -> int:
    """Publish ``messages`` reliably, ``chunk`` at a time, each chunk acknowledged by the matched
    readers before the next (the loopback profile's 50 ms heartbeat makes that prompt), so that a
    reader's history (depth >= 2 chunks) is not overrun by a burst; the number published."""
    from rclpy.duration import Duration

    n = 0
    for msg in messages:
        pub.publish(msg)
        n += 1
        if n % chunk == 0:
            assert pub.wait_for_all_acked(Duration(seconds=timeout)), \
                f"{pub.topic_name}: chunk {n // chunk} not acknowledged"
    assert pub.wait_for_all_acked(Duration(seconds=timeout)), f"{pub.topic_name}: the last messages not acknowledged"
    return n


# -- puma_sim in-process -----------------------------------------------------------------------------
SIM_TOPICS = {  # puma_sim's streams a SimHarness can record, with their types' names
    "joint_states": "sensor_msgs/msg/JointState",
    "wrist_wrench": "geometry_msgs/msg/WrenchStamped",
    "tool_pose": "geometry_msgs/msg/PoseWithCovarianceStamped",
    "ground_truth/joint_states": "sensor_msgs/msg/JointState",
    "ground_truth/tool_pose": "geometry_msgs/msg/PoseStamped",
    "ground_truth/wrist_wrench": "geometry_msgs/msg/WrenchStamped",
}


class SimHarness:
    """puma_sim (``node``) and a client node (``client``) in a RosSession of their own, one executor
    thread.  ``topics``: which of SIM_TOPICS (and "/clock") to record; messages are kept by topic
    in arrival order.  Always call :meth:`close` (the ``sim_harness`` fixture does)."""

    def __init__(self, topics: tuple[str, ...] = tuple(SIM_TOPICS), **params: Any) -> None:
        from rclpy.parameter import Parameter
        from std_srvs.srv import SetBool, Trigger

        from puma_uncertainty.nodes.puma_sim import PumaSim
        from puma_uncertainty.ros.qos import COMMANDS, SENSOR_STREAM

        self.session = RosSession("sim_test", threads=1)
        self.client = self.session.node
        self.node = self.session.add(PumaSim(context=self.session.context,
                                             parameter_overrides=[Parameter(k, value=v) for k, v in params.items()]))
        self.lock = threading.Lock()
        self.messages: dict[str, list] = {}
        subscriptions = [
            self.client.create_subscription(
                message_class("rosgraph_msgs/msg/Clock" if name == "/clock" else SIM_TOPICS[name]), name,
                lambda m, n=name: self._record(n, m), 10 if name == "/clock" else SENSOR_STREAM)
            for name in topics]
        self.cmd_vel = self.client.create_publisher(message_class("geometry_msgs/msg/TwistStamped"), "cmd_vel",
                                                    COMMANDS)
        self.trajectory = self.client.create_publisher(message_class("trajectory_msgs/msg/JointTrajectory"),
                                                       "joint_trajectory", COMMANDS)
        self.reset_client = self.client.create_client(Trigger, "puma_sim/reset")
        self.pause_client = self.client.create_client(SetBool, "puma_sim/set_paused")
        self._closed = False
        # a stream's samples reach only the readers its writer has matched: all of them, first
        self.wait_for(lambda: self.cmd_vel.get_subscription_count() > 0
                      and all(sub.get_publisher_count() > 0 for sub in subscriptions), 30.0, "puma_sim matched")

    def _record(self, name: str, msg: Any) -> None:
        with self.lock:
            self.messages.setdefault(name, []).append(msg)

    def received(self, name: str) -> list:
        with self.lock:
            return list(self.messages.get(name, ()))

    def clear(self) -> None:
        with self.lock:
            self.messages.clear()

    @property
    def sim_time(self) -> float:
        return self.node.sim.time

    @staticmethod
    def wait_for(predicate: Callable[[], Any], timeout: float = 30.0, what: str = "the condition") -> Any:
        return wait_until(predicate, timeout, what)

    def wait_sim(self, t: float, timeout: float = 60.0) -> None:
        """Until the simulation passed ``t`` and the client received that stamp's messages (on every
        recorded topic that has delivered anything: reliable and in order, so all earlier ones too;
        on a loaded machine the client's callbacks can lag the simulation a while)."""
        self.wait_for(lambda: self.sim_time >= t, timeout, f"simulation time {t} s")
        self.wait_received(lambda name: t, timeout)

    def wait_received(self, due: Callable[[str], float], timeout: float = 60.0) -> None:
        """Until each recorded topic that has delivered anything delivered its message stamped
        ``due(topic)`` [s] (a reliable stream delivers in order: all earlier ones too)."""
        from puma_uncertainty.ros.conversions import to_seconds

        def latest(msg: Any) -> float:
            return to_seconds(msg.clock if hasattr(msg, "clock") else msg.header.stamp)

        def caught_up() -> bool:
            with self.lock:
                return all(latest(msgs[-1]) >= due(name) - 1e-9 for name, msgs in self.messages.items() if msgs)
        self.wait_for(caught_up, timeout, "the client caught up with the simulation")

    def last_published(self, name: str) -> float:
        """The stamp [s] of the last message the (paused) node published on topic ``name``."""
        rate = {"/clock": "clock_rate", "joint_states": "joint_state_rate",
                "ground_truth/joint_states": "joint_state_rate"}.get(name, "publish_rate")
        sim = self.node.sim
        dec = int(round(sim.config.physics_rate / self.node.params[rate]))
        return (sim.step_count // dec) * dec * sim.dt

    def call(self, client: Any, request: Any, timeout: float = 30.0) -> Any:
        from puma_uncertainty.ros.service_call import call_service

        return call_service(client, request, timeout=timeout)

    def pause(self, paused: bool) -> None:
        """Pause (then wait for the messages in flight when it paused) or resume."""
        from std_srvs.srv import SetBool

        result = self.call(self.pause_client, SetBool.Request(data=paused))
        assert result.success, result.message
        if paused:
            self.wait_received(self.last_published)

    def reset(self) -> None:
        from std_srvs.srv import Trigger

        result = self.call(self.reset_client, Trigger.Request())
        assert result.success, result.message

    def send_velocity(self, linear: Sequence[float], stamp: float = 0.0, frame: str = "base_link",
                      angular: Sequence[float] = (0.0, 0.0, 0.0)) -> None:
        from puma_uncertainty.ros.conversions import to_time

        msg = message_class("geometry_msgs/msg/TwistStamped")()
        msg.header.frame_id = frame
        msg.header.stamp = to_time(stamp)
        msg.twist.linear.x, msg.twist.linear.y, msg.twist.linear.z = (float(x) for x in linear)
        msg.twist.angular.x, msg.twist.angular.y, msg.twist.angular.z = (float(x) for x in angular)
        self.cmd_vel.publish(msg)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self.session.close()


def set_sim_paused(session: RosSession, paused: bool, sim: str = "/puma_sim") -> float:
    """Pause or resume the puma_sim process ``sim`` through its services; the simulation time [s]
    its ~/status gives once it shows the change."""
    from std_srvs.srv import SetBool

    from puma_uncertainty.protocols.simulator import SimStatus
    from puma_uncertainty.ros.status import key_values

    answer = session.call(SetBool, f"{sim}/set_paused", SetBool.Request(data=paused))
    assert answer is not None and answer.success, f"{sim}/set_paused: {answer}"

    def changed() -> SimStatus | None:
        msg = session.latest(f"{sim}/status", "diagnostic_msgs/msg/DiagnosticArray")
        status = SimStatus.from_key_values(key_values(msg)) if msg is not None else None
        return status if status is not None and status.paused == paused else None
    return wait_until(changed, 30.0, f"{sim}'s ~/status {'paused' if paused else 'running'}").sim_time


def last_stamp(paused_at: float, rate: float) -> float:
    """The stamp [s] of the last message a stream at ``rate`` [Hz] (on the sim-time grid) had
    published when puma_sim paused at ``paused_at`` [s], less a microsecond for the rounding."""
    return math.floor(paused_at * rate + 1e-6) / rate - 1e-6


def by_stamp(messages: list) -> dict[float, Any]:
    """Stamped messages by their stamp [s] rounded to the microsecond."""
    from puma_uncertainty.ros.conversions import to_seconds

    return {round(to_seconds(m.header.stamp), 6): m for m in messages}


# -- node processes ----------------------------------------------------------------------------------
class ChildNode(NodeProcess):
    """The package's :class:`NodeProcess` of ``puma_uncertainty.nodes.<name>`` with what the tests
    read and do besides: its output, one signal's own exit code.  The command line, process group,
    log file and the final SIGKILL of the group are the package's."""

    def __init__(self, name: str, log_dir: Path, parameters: Mapping[str, Any] | None = None,
                 env: Mapping[str, str] | None = None, ros_args: Sequence[str] = ()) -> None:
        super().__init__(name, f"puma_uncertainty.nodes.{name}", Path(log_dir) / f"{name}.log", parameters,
                         env=env, ros_args=ros_args)

    def start(self) -> ChildNode:
        super().start()
        return self

    @property
    def pid(self) -> int:
        assert self.proc is not None
        return self.proc.pid

    def stdout(self) -> str:
        """stdout and stderr of every start so far: one log holds both."""
        return self.log_text()

    stderr = stdout

    def send_signal(self, signum: int) -> None:
        """``signum`` to the node process alone (as a user's kill would)."""
        if self.alive():
            os.kill(self.pid, signum)

    def wait(self, timeout: float) -> int | None:
        """The exit code, or None if the node still runs after ``timeout`` s."""
        assert self.proc is not None
        try:
            return self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            return None

    def stop(self, signum: int = signal.SIGINT, timeout: float = 30.0) -> int | None:  # type: ignore[override]
        """``signum`` to the process group: the exit code it gives within ``timeout`` s, which a test
        asserts on (None if it did not stop; the package's escalating stop then ends the group)."""
        if self.proc is None:
            return None
        if self.alive():
            try:
                os.killpg(self.pid, signum)
            except ProcessLookupError:
                pass
        code = self.wait(timeout)
        super().stop(grace=1.0)
        return code


class Processes:
    """A set of ChildNode stopped together (use as a context manager or through the ``node_processes``
    fixture); their logs in ``log_dir``."""

    def __init__(self, log_dir: Path, env: Mapping[str, str] | None = None) -> None:
        self.log_dir = Path(log_dir)
        self.env = env
        self.items: list[ChildNode] = []

    def start(self, name: str, parameters: Mapping[str, Any] | None = None, env: Mapping[str, str] | None = None,
              ros_args: Sequence[str] = ()) -> ChildNode:
        proc = ChildNode(name, self.log_dir, parameters, env=env if env is not None else self.env, ros_args=ros_args)
        self.items.append(proc)
        return proc.start()

    def stop_all(self) -> None:
        for proc in reversed(self.items):
            proc.stop(signal.SIGINT, timeout=15)

    def __enter__(self) -> Processes:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.stop_all()


def tracebacks(text: str) -> list[str]:
    """The Python tracebacks in a process's output."""
    return [m.group(0) for m in re.finditer(r"Traceback \(most recent call last\):(?:\n.+)+", text)]


@dataclass
class Finished:
    """What :func:`run_command` saw: the exit code (None: ended after ``timeout``) and the output."""

    returncode: int | None
    output: str


def run_command(cmd: Sequence[str], timeout: float, env: Mapping[str, str] | None = None,
                stdin: int | None = subprocess.DEVNULL) -> Finished:
    """``cmd`` in a process group of its own, stdout and stderr together; after ``timeout`` [s] the
    group gets SIGINT, then SIGKILL.  Whatever happens, nothing of the group is left running."""
    proc = subprocess.Popen(list(cmd), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=stdin, text=True,
                            start_new_session=True, env=None if env is None else dict(env))
    code: int | None = None
    try:
        output, _ = proc.communicate(timeout=timeout)
        code = proc.returncode
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            output, _ = proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            output, _ = proc.communicate()
    finally:
        kill_group(proc.pid)
    return Finished(code, output)


@contextlib.contextmanager
def process_group(cmd: Sequence[str], env: Mapping[str, str] | None = None, **popen: Any) -> Iterator[subprocess.Popen]:
    """``cmd`` started in a process group of its own (text pipes for stdout and stderr unless
    ``popen`` says otherwise); at the end of the block what is left of the group is killed."""
    options = {"stdout": subprocess.PIPE, "stderr": subprocess.PIPE, "stdin": subprocess.DEVNULL, "text": True,
               **popen}
    proc = subprocess.Popen(list(cmd), start_new_session=True, env=None if env is None else dict(env), **options)
    try:
        yield proc
    finally:
        kill_group(proc.pid)
        proc.wait()


def signal_group(proc: subprocess.Popen, signum: int) -> None:
    """``signum`` to the process group of ``proc`` (started by :func:`process_group`)."""
    os.killpg(proc.pid, signum)


def kill_group(pgid: int) -> None:
    """SIGKILL to what is left of process group ``pgid`` (its children that outlived it)."""
    try:
        os.killpg(pgid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass


def group_gone(pgid: int) -> bool:
    """Whether nothing of process group ``pgid`` runs any more."""
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return True
    return False


# -- temporary bags ----------------------------------------------------------------------------------
Record = tuple[str, str, int, bytes]   # (topic, type name, receive time [ns], CDR-serialized message)


def write_bag(path: Path, records: Iterable[Record], storage: str = "mcap") -> Path:
    """A rosbag2 at ``path`` holding ``records`` in time order (stable); ``path``."""
    from puma_uncertainty.bag.writer import BagWriter

    with BagWriter(path, storage) as bag:
        for topic, type_name, t_ns, data in sorted(records, key=lambda r: r[2]):
            if not bag.has_topic(topic):
                bag.add_topic(topic, type_name)
            bag.write(topic, data, t_ns)
    return path


def stream_records(streams: tuple, topics: tuple[str, str] = ("/cmd_vel", "/tool_pose"),
                   nan_pose: int | None = None) -> Iterator[Record]:
    """The control experiment's streams (command times, velocities, pose times, positions) as
    TwistStamped and PoseWithCovarianceStamped records stamped and received at their times (pose
    number ``nan_pose`` made NaN)."""
    import numpy as np
    from geometry_msgs.msg import PoseWithCovarianceStamped, TwistStamped
    from rclpy.serialization import serialize_message

    from puma_uncertainty.ros.conversions import array_to_point, array_to_vector3, to_time

    ct, cv, pt, pp = streams
    for t, v in zip(ct, cv):
        msg = TwistStamped()
        msg.header.stamp = to_time(float(t))
        msg.header.frame_id = "base_link"
        msg.twist.linear = array_to_vector3(v)
        yield topics[0], "geometry_msgs/msg/TwistStamped", int(round(float(t) * 1e9)), serialize_message(msg)
    for k, (t, p) in enumerate(zip(pt, pp)):
        msg = PoseWithCovarianceStamped()
        msg.header.stamp = to_time(float(t))
        msg.header.frame_id = "base_link"
        msg.pose.pose.position = array_to_point(np.full(3, np.nan) if k == nan_pose else p)
        msg.pose.pose.orientation.w = 1.0
        yield topics[1], "geometry_msgs/msg/PoseWithCovarianceStamped", int(round(float(t) * 1e9)), \
            serialize_message(msg)


def write_ros1_bag(path: Path, records: Iterable[Record], typestore: Any) -> Path:
    """A ROS 1 bag at ``path`` holding ``records`` (serialized for ROS 1, their types known to the
    rosbags ``typestore``) in time order; ``path``."""
    from rosbags.rosbag1 import Writer

    with Writer(path) as bag:
        connections: dict[str, Any] = {}
        for topic, type_name, t_ns, data in sorted(records, key=lambda r: r[2]):
            if topic not in connections:
                connections[topic] = bag.add_connection(topic, type_name, typestore=typestore)
            bag.write(connections[topic], t_ns, data)
    return path
