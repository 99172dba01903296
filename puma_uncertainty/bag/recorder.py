"""Recording ROS topics into a bag: raw subscriptions, the publishers' QoS, receive timestamps.

:class:`TopicRecorder` attaches to any rclpy node.  It subscribes the chosen topics (or every
topic it discovers, refreshed every ``discovery_period`` s) with ``raw=True`` subscriptions, so
the serialized CDR bytes go into the bag unchanged.  Like ``ros2 bag record`` it adapts its
QoS to the publishers: reliable when every publisher offers reliable, transient-local when
every publisher offers transient-local (so latched values are recorded too), volatile /
best-effort otherwise; the publishers' offered profiles are written to the bag's metadata.
Each message is stamped with its receive time (system clock, ns), monotonically within the bag;
a burst waiting on one topic is taken in one callback (:mod:`puma_uncertainty.ros.draining`).
:meth:`TopicRecorder.stop` removes the subscriptions and finishes the bag: every message
handed to a callback before the stop is in it.
"""
from __future__ import annotations

import threading
import time
from collections.abc import Sequence
from typing import Any

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from puma_uncertainty.bag.writer import BagWriteError, BagWriter
from puma_uncertainty.ros.draining import create_draining_subscription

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
    subscription made (for logging).
    """

    def __init__(self, node: Node, writer: BagWriter, topics: Sequence[str] = (),
                 discovery_period: float = 1.0, exclude: Sequence[str] = (),
                 on_new_topic: Any = None) -> None:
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
            type_name = types[0]
            if len(types) > 1:
                self._node.get_logger().warning(
                    f"topic {topic} has several types {types}: recording {type_name} only")
            offered = [info.qos_profile for info in infos]
            self._subscribe(topic, type_name, offered)

    def _subscribe(self, topic: str, type_name: str, offered: list[QoSProfile]) -> None:
        from puma_uncertainty.bag.reader import BagReadError, message_class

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
                subscription_qos(offered), raw=True)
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
            self._writer.close()
        return dict(self._received)
