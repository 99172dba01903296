"""Subscriptions that take every message already waiting in one callback.

rclpy's executors take one message per subscription per wait: each message pays a wait set
built anew, a task and its bookkeeping, several times what recording or parsing it costs (the
recorder spent 88 % of its time there on the suite's 7 streams).  A fast stream arrives in
bursts, so the first message's callback takes the others waiting behind it straight from the
subscription's queue, in order, up to ``limit`` (so that other entities are still served).
"""
from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.subscription import Subscription

__all__ = ["DRAIN_LIMIT", "create_draining_subscription", "take_pending"]

DRAIN_LIMIT = 500   # messages per callback, the first included


def take_pending(subscription: Subscription, limit: int) -> Iterator[Any]:
    """Up to ``limit`` messages waiting in ``subscription``'s queue (serialized bytes when it is
    raw), oldest first; none once it is destroyed."""
    handle = subscription.handle
    try:
        with handle:
            for _ in range(limit):
                taken = handle.take_message(subscription.msg_type, subscription.raw)
                if taken is None:
                    return
                yield taken[0]
    except _rclpy.InvalidHandle:
        return   # destroyed meanwhile: the executor drops it too


def create_draining_subscription(node: Node, msg_type: Any, topic: str, callback: Callable[[Any], None],
                                 qos: QoSProfile, *, raw: bool = False, limit: int = DRAIN_LIMIT,
                                 after: Callable[[], None] | None = None) -> Subscription:
    """``node.create_subscription`` whose ``callback(message)`` runs for the message the executor
    took and then for each one waiting behind it (:func:`take_pending`), in arrival order;
    ``after()`` (optional) once after the burst (work that is cheaper on a batch)."""
    if limit < 1:
        raise ValueError(f"limit={limit!r}: must be >= 1")
    holder: list[Subscription] = []

    def on_message(message: Any) -> None:
        callback(message)
        if holder:
            for more in take_pending(holder[0], limit - 1):
                callback(more)
        if after is not None:
            after()

    subscription = node.create_subscription(msg_type, topic, on_message, qos, raw=raw)
    holder.append(subscription)
    return subscription
