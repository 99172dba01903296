"""``recorder``: records topics into a rosbag2 bag (MCAP or sqlite3) until stopped.

Parameters (read-only; set at start):
  * ``output`` — the bag directory to create (must not exist); empty: ``rosbag2_<UTC time>``
    in the working directory;
  * ``storage`` — ``mcap`` (default) or ``sqlite3``;
  * ``topics`` — list of topics to record; empty = every topic discovered;
  * ``discovery_period`` [s] — how often new topics are looked for;
  * ``tf``, ``tf_rate``, ``tf_joint_states``, ``tf_robot_description`` — the transforms (below).

Ctrl-C (SIGINT) or SIGTERM finishes the bag: ``run_node`` stops spinning after the callback at
work (Ctrl-C) or when rclpy's SIGTERM handler has shut the context down, then calls
:meth:`Recorder.close`, which writes the index and metadata.yaml.  A Python SIGTERM handler is added only when
rclpy was initialised without its SIGTERM handler.  The per-topic counts go to the log and, as one JSON line
``recorded: {...}``, to stdout.

The recording itself is :class:`TopicRecorder`, which attaches to any rclpy node (tests use it on
their own nodes).  It subscribes the chosen topics (or every
topic it discovers, refreshed every ``discovery_period`` s) with ``raw=True`` subscriptions, so
the serialized CDR bytes go into the bag unchanged.  Like ``ros2 bag record`` it adapts its
QoS to the publishers: reliable when every publisher offers reliable, transient-local when
every publisher offers transient-local (so latched values are recorded too), volatile /
best-effort otherwise; the publishers' offered profiles are written to the bag's metadata.
Each message is stamped with its receive time (system clock, ns), monotonically within the bag;
a burst waiting on one topic is taken in one callback (:mod:`puma_uncertainty.ros.draining`).
:meth:`TopicRecorder.stop` removes the subscriptions and finishes the bag: every message
handed to a callback before the stop is in it.

Transforms (``tf``, on by default): the bag also gets ``/tf`` and ``/tf_static``, what
robot_state_publisher would have published: the recorded URDF's (``tf_robot_description``) forward
kinematics of the recorded joint states (``tf_joint_states``), at most ``tf_rate`` per second of
stamp time, computed from the serialized messages in batches (:mod:`puma_uncertainty.bag.transforms`;
this node only hands them over).  A missing input, a URDF it cannot use or joint names that do not
match are said once in the log, and the recording goes on; when another node publishes ``/tf``
(robot_state_publisher on a full install) that is recorded instead.

Publishes ``~/status`` (diagnostic_msgs/DiagnosticArray, latched, not recorded), every
``discovery_period`` while the counts change: one key per recorded topic with the messages
received so far, and the topics that cannot be recorded with the reason (level WARN).  Waiting for
a topic's count to leave zero is how a client knows the bag holds what it publishes from now on.
"""
from __future__ import annotations

import json
import signal
import sys
import threading
import time
from collections.abc import Sequence
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions, get_current_signal_handlers_options

from puma_uncertainty.bag.reader import BagReadError, message_class
from puma_uncertainty.bag.transforms import TF_STATIC_TOPIC, TF_TOPIC, BagTransforms
from puma_uncertainty.bag.writer import STORAGES, BagWriteError, BagWriter
from puma_uncertainty.ros.draining import create_draining_subscription
from puma_uncertainty.ros.node_main import run_node
from puma_uncertainty.ros.parameters import Param, ParameterTable
from puma_uncertainty.ros.status import CountsStatus


# Per-topic backlog the recorder may fall behind by before the oldest unread messages are
# dropped: ~12 s of a 400 Hz stream (puma_sim at 4x real time) on a machine whose cores are busy.
RECORD_DEPTH = 5000


def subscription_qos(offered: Sequence[QoSProfile]) -> QoSProfile:
    """The QoS to subscribe with, compatible with every offered profile and as strong as they allow."""
    reliable = bool(offered) and all(p.reliability == ReliabilityPolicy.RELIABLE for p in offered)
    latched = bool(offered) and all(p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in offered)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=RECORD_DEPTH,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def _hidden(topic: str) -> bool:
    return any(part.startswith("_") for part in topic.split("/") if part)


class TopicRecorder:
    """Records ``topics`` (absolute or relative to the node's namespace; empty = all) of ``node``.

    ``exclude``: topics never recorded.  Hidden topics (a name part starting with ``_``) are
    recorded only when asked for by name.  ``on_new_topic(topic, type)`` is called for each
    subscription made (for logging).  ``transforms`` (optional) gets the messages of its two
    input topics and writes ``/tf`` after each burst of them.
    """

    def __init__(self, node: Node, writer: BagWriter, topics: Sequence[str] = (),
                 discovery_period: float = 1.0, exclude: Sequence[str] = (),
                 on_new_topic: Any = None, transforms: BagTransforms | None = None) -> None:
        if not discovery_period > 0:
            raise ValueError(f"discovery_period={discovery_period!r}: must be positive [s]")
        self._node = node
        self._writer = writer
        self._wanted = {node.resolve_topic_name(t) for t in topics if t}
        self._exclude = {node.resolve_topic_name(t) for t in exclude if t}
        self._on_new_topic = on_new_topic
        self._lock = threading.Lock()
        self._subscriptions: dict[str, Any] = {}
        self._received: dict[str, int] = {}
        self._last_ns = 0
        self._stopped = False
        self._skipped: dict[str, str] = {}
        self._transforms = transforms
        self._tf_inputs = set() if transforms is None else {transforms.joint_state_topic,
                                                             transforms.robot_description_topic}
        self.refresh()
        self._timer = node.create_timer(discovery_period, self.refresh)

    # -- discovery -----------------------------------------------------------------------------
    def _chosen(self, topic: str) -> bool:
        if topic in self._exclude:
            return False
        if self._wanted:
            return topic in self._wanted
        return not _hidden(topic)

    def refresh(self) -> None:
        """Subscribe every chosen topic that has publishers and no subscription yet."""
        if self._stopped:
            return
        for topic, types in self._node.get_topic_names_and_types():
            if topic in self._subscriptions or topic in self._skipped or not self._chosen(topic):
                continue
            infos = self._node.get_publishers_info_by_topic(topic)
            if not infos:
                continue  # only subscribers so far: the type is known, the QoS is not
            if topic in (TF_TOPIC, TF_STATIC_TOPIC) and self._transforms is not None:
                with self._lock:  # two sources in one topic would fight: the publisher's wins
                    self._transforms.stop(f"{topic} is published by {infos[0].node_name}: recording that "
                                          f"instead of computing the transforms")
            type_name = types[0]
            if len(types) > 1:
                self._node.get_logger().warning(
                    f"topic {topic} has several types {types}: recording {type_name} only")
            offered = [info.qos_profile for info in infos]
            self._subscribe(topic, type_name, offered)

    def _subscribe(self, topic: str, type_name: str, offered: list[QoSProfile]) -> None:
        try:
            self._writer.add_topic(topic, type_name, offered)
            msg_type = message_class(type_name)
        except (BagWriteError, BagReadError) as error:
            # one topic we cannot record must not stop the others: say why, once
            self._skipped[topic] = str(error)
            self._node.get_logger().error(f"not recording {topic}: {error}")
            return
        with self._lock:
            if self._stopped:
                return
            self._received.setdefault(topic, 0)
            # a burst in one callback: the executor's per-message cost was 88 % of the recorder's
            self._subscriptions[topic] = create_draining_subscription(
                self._node, msg_type, topic, lambda data, t=topic: self._on_message(t, data),
                subscription_qos(offered), raw=True,
                after=self._flush_transforms if topic in self._tf_inputs else None)
        if self._on_new_topic is not None:
            self._on_new_topic(topic, type_name)

    def _on_message(self, topic: str, data: bytes) -> None:
        with self._lock:
            if self._stopped:
                return
            # receive time, never earlier than the bag's last record (callbacks may run in threads)
            self._last_ns = max(time.time_ns(), self._last_ns)
            self._writer.write(topic, data, self._last_ns)
            self._received[topic] += 1
            if topic in self._tf_inputs:
                self._guarded(self._transforms.message, topic, data)  # type: ignore[union-attr]

    def _flush_transforms(self) -> None:
        """The transforms of the joint states just recorded (a burst at a time: the kinematics is batched)."""
        with self._lock:
            if not self._stopped:
                self._guarded(self._transforms.flush, self._last_ns)  # type: ignore[union-attr]

    def _guarded(self, function: Any, *args: Any) -> None:
        try:
            function(*args)
        except Exception as error:  # the transforms are an extra: a fault in them must not stop the recording
            self._transforms.stop(f"no more /tf: {type(error).__name__}: {error}")  # type: ignore[union-attr]

    # -- state and stop ------------------------------------------------------------------------
    @property
    def received(self) -> dict[str, int]:
        """Messages recorded so far, per subscribed topic."""
        with self._lock:
            return dict(self._received)

    @property
    def skipped(self) -> dict[str, str]:
        """Topics that cannot be recorded, with the reason."""
        return dict(self._skipped)

    @property
    def transforms_written(self) -> dict[str, int]:
        """Messages written on /tf and /tf_static so far (empty without transforms)."""
        with self._lock:
            return {} if self._transforms is None else dict(self._transforms.written)

    @property
    def subscribed(self) -> list[str]:
        with self._lock:
            return sorted(self._subscriptions)

    def stop(self) -> dict[str, int]:
        """Stop recording and finish the bag; idempotent. Returns the per-topic counts."""
        with self._lock:
            if self._stopped:
                return dict(self._received)
            self._stopped = True
            subscriptions = list(self._subscriptions.values())
        try:
            self._timer.cancel()
            self._node.destroy_timer(self._timer)
            for subscription in subscriptions:
                self._node.destroy_subscription(subscription)
        except Exception:  # the context may already be shut down by a signal: the bag matters
            pass
        finally:
            if self._transforms is not None:
                with self._lock:
                    self._guarded(self._transforms.flush, self._last_ns)
                    self._guarded(self._transforms.finish)
            self._writer.close()
        return dict(self._received)


def default_bag_name() -> str:
    return datetime.now(timezone.utc).strftime("rosbag2_%Y_%m_%d-%H_%M_%S")


PARAMS = [
    Param("output", "", "bag directory to create (must not exist); empty: rosbag2_<UTC time> here",
          read_only=True),
    Param("storage", "mcap", "storage plugin", choices=tuple(STORAGES), read_only=True),
    # typed declaration: an empty list default would be taken for a byte array
    Param("topics", Parameter.Type.STRING_ARRAY, "topics to record; empty or unset: all discovered",
          read_only=True),
    Param("discovery_period", 1.0, "period of the search for new topics [s]", low=0.05, high=60.0,
          read_only=True),
    Param("tf", True, "also write /tf and /tf_static: the recorded URDF's forward kinematics of the recorded "
                      "joint states, as robot_state_publisher publishes them", read_only=True),
    Param("tf_rate", 50.0, "largest rate of /tf in the joint states' stamp time [Hz] (robot_state_publisher's "
                           "publish_frequency); 0: one per joint state", low=0.0, high=100000.0, read_only=True),
    Param("tf_joint_states", "joint_states", "the sensor_msgs/JointState topic /tf is computed from",
          read_only=True),
    Param("tf_robot_description", "robot_description", "the std_msgs/String topic of the URDF", read_only=True),
]


class Recorder(Node):
    def __init__(self) -> None:
        super().__init__("recorder")
        self.params = ParameterTable(self, PARAMS)
        output = self.params["output"] or default_bag_name()
        self.path = Path(output).expanduser().absolute()
        self.writer = BagWriter(self.path, self.params["storage"],
                                custom_data={"recorded_by": "puma_uncertainty recorder"})
        topics = list(self.params["topics"] or [])
        self.status = CountsStatus(self, "recorder")
        transforms = None
        if self.params["tf"]:
            transforms = BagTransforms(self.writer, self._warn, rate=self.params["tf_rate"],
                                       joint_state_topic=self.resolve_topic_name(self.params["tf_joint_states"]),
                                       robot_description_topic=self.resolve_topic_name(
                                           self.params["tf_robot_description"]))
        self.recorder = TopicRecorder(
            self, self.writer, topics, self.params["discovery_period"], exclude=[self.status.publisher.topic_name],
            on_new_topic=lambda topic, type_name: self.get_logger().info(f"recording {topic} [{type_name}]"),
            transforms=transforms)
        self.create_timer(self.params["discovery_period"], self.publish_status)
        what = ", ".join(topics) if topics else "all topics"
        self.get_logger().info(f"recording {what} to {self.path} ({self.params['storage']})")

    def publish_status(self) -> None:
        """The per-topic counts on ~/status, when they changed since the last time."""
        counts = dict(sorted(self.recorder.received.items()))
        skipped = {t: f"not recorded: {why}" for t, why in sorted(self.recorder.skipped.items())}
        self.status.publish(counts, f"{sum(counts.values())} messages on {len(counts)} topics to {self.path}",
                            skipped)

    def _say(self, text: str, warning: bool = False) -> None:
        if self.context.ok():
            (self.get_logger().warning if warning else self.get_logger().info)(text)
        else:  # stopped by a signal: the logger's /rosout publisher is gone
            print(f"[recorder] {text}", file=sys.stderr, flush=True)

    def _warn(self, text: str) -> None:
        self._say(text, warning=True)

    def close(self) -> None:
        """Finish the bag (idempotent); log and print the counts."""
        counts = self.recorder.stop()
        total = sum(counts.values())
        computed = self.recorder.transforms_written
        extra = f" and {computed[TF_TOPIC]} on /tf, {computed[TF_STATIC_TOPIC]} on /tf_static computed" \
            if computed else ""
        self._say(f"bag {self.path} finished: {total} messages on {len(counts)} topics{extra}")
        print("recorded: " + json.dumps({"path": str(self.path), "counts": counts}), flush=True)


def _ensure_sigterm_stops() -> None:
    """Make SIGTERM stop the node like Ctrl-C when rclpy's handlers do not cover it.

    rclpy installs its handlers in C (Jazzy's default: SIGINT and SIGTERM); replacing them by
    a Python handler would lose the executor wake-up, so this only fills a gap.
    """
    if get_current_signal_handlers_options() in (SignalHandlerOptions.ALL, SignalHandlerOptions.SIGTERM):
        return

    def stop(signum, frame):  # noqa: ARG001
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, stop)


def _factory() -> Recorder:
    _ensure_sigterm_stops()
    return Recorder()


def main(args: list[str] | None = None) -> int:
    return run_node(_factory, args)


if __name__ == "__main__":
    sys.exit(main())
