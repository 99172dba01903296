"""ros.spinning: an executor thread that outlives entities destroyed by another thread."""
from __future__ import annotations

import time

import pytest

rclpy = pytest.importorskip("rclpy")
from rclpy.context import Context  # noqa: E402
from rclpy.executors import MultiThreadedExecutor  # noqa: E402
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy  # noqa: E402
from std_msgs.msg import String  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from puma_uncertainty.ros.spinning import spin_in_thread  # noqa: E402

pytestmark = pytest.mark.ros  # starts ROS 2 nodes


class RacedExecutor(MultiThreadedExecutor):
    """Its first wait set meets an entity destroyed meanwhile, as rclpy raises it then."""

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        self.raced = 0

    def wait_for_ready_callbacks(self, *args, **kwargs):
        if self.raced == 0:
            self.raced += 1
            raise _rclpy.InvalidHandle("cannot use Destroyable because destruction was requested")
        return super().wait_for_ready_callbacks(*args, **kwargs)


def test_the_spin_survives_entities_destroyed_meanwhile_and_stops_at_shutdown():
    context = Context()
    rclpy.init(context=context)
    node = rclpy.create_node("spinning_test", context=context)
    node.create_service(Trigger, "~/ping", lambda req, res: setattr(res, "success", True) or res)
    executor = RacedExecutor(num_threads=2, context=context)
    executor.add_node(node)
    thread = spin_in_thread(executor, "spinning-test")
    try:
        # what a client does between experiments, hundreds of times: subscribe, then destroy
        for _ in range(300):
            sub = node.create_subscription(String, "/spinning_churn", lambda m: None, 10)
            node.destroy_subscription(sub)
        assert thread.is_alive()
        client = node.create_client(Trigger, "/spinning_test/ping")
        assert client.wait_for_service(timeout_sec=30.0)
        future = client.call_async(Trigger.Request())
        deadline = time.monotonic() + 30.0
        while not future.done():  # served: the executor still spins
            assert time.monotonic() < deadline, "the executor stopped serving"
            time.sleep(0.01)
        assert future.result().success and executor.raced == 1
    finally:
        executor.shutdown()
        thread.join(timeout=10.0)
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    assert not thread.is_alive()
