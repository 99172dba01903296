"""ros.spinning: an executor thread that outlives entities destroyed by another thread."""
from __future__ import annotations

import pytest

rclpy = pytest.importorskip("rclpy")
from rclpy.executors import MultiThreadedExecutor  # noqa: E402
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy  # noqa: E402
from std_msgs.msg import String  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from puma_uncertainty.ros.spinning import spin_in_thread  # noqa: E402
from ros_helpers import RosSession, future_result  # noqa: E402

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
    with RosSession("spinning_test", spin=False) as session:  # spun here by the executor under test
        node = session.node
        node.create_service(Trigger, "~/ping", lambda req, res: setattr(res, "success", True) or res)
        executor = RacedExecutor(num_threads=2, context=session.context)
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
            # served: the executor still spins
            assert future_result(client.call_async(Trigger.Request()), 30.0, "ping").success
            assert executor.raced == 1
        finally:
            executor.shutdown()
            thread.join(timeout=10.0)
    assert not thread.is_alive()
