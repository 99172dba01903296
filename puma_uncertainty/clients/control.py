"""Runs the control-uncertainty lines on puma_sim through its public interface only.

The runner (:class:`~puma_uncertainty.protocols.control_lines.LineRunner`: the timeline, the
batches a whole batch ahead of the simulation, the resets and seeds) drives a
:class:`~puma_uncertainty.transport.ros.PumaSimClient`: the lines' ``joint_trajectory``
(trajectory_msgs/JointTrajectory) and ``cmd_vel`` (geometry_msgs/TwistStamped, base frame) on
the simulator's topics, its clock on ``/clock`` (rosgraph_msgs/Clock), ``<sim>/reset`` and
``<sim>/set_paused``, the queue's length from its ``~/status``.  Synchronised to SIMULATION time
only, so the sim may run as fast as it can (``real_time_factor`` 0).

The client does not spin on its own thread: it calls ``spin(timeout)`` while it waits; the default
spins its node once (``rclpy.spin_once``).  When the node is already spun by an executor on another
thread, pass ``spin=time.sleep``.
"""
from __future__ import annotations

from collections.abc import Callable
from typing import Any

from rclpy.node import Node
from rclpy.publisher import Publisher

from puma_uncertainty.transport.factory import open_simulator
from puma_uncertainty.protocols.control_lines import LineRunner

__all__ = ["ControlUncertaintyClient"]


class ControlUncertaintyClient(LineRunner):
    """The line runner on puma_sim ``sim_name``, its topics under the prefix of ``cmd_vel_topic``
    (``cmd_vel``: the node's namespace; ``/sim_0/cmd_vel``: ``/sim_0``'s, its clock ``/sim_0/clock``);
    ``runner_options``: :class:`~puma_uncertainty.protocols.control_lines.LineRunner`'s."""

    def __init__(self, node: Node, sim_name: str = "puma_sim", cmd_vel_topic: str = "cmd_vel",
                 spin: Callable[[float], Any] | None = None, wall_timeout: float = 60.0,
                 **runner_options: Any) -> None:
        prefix = cmd_vel_topic[:-len("cmd_vel")].rstrip("/") if cmd_vel_topic.endswith("cmd_vel") else None
        if prefix is None:
            raise ValueError(f"cmd_vel_topic={cmd_vel_topic!r}: expected <namespace>/cmd_vel")
        self.node = node
        spin = spin or (lambda t: __import__("rclpy").spin_once(node, timeout_sec=t))
        super().__init__(open_simulator(node=node, name=sim_name, topics=prefix, streams=("clock",),
                                        timeout=wall_timeout, spin=spin), **runner_options)

    @property
    def cmd_vel(self) -> Publisher:
        return self.sim.cmd_vel

    def close(self) -> None:
        """Destroy the client's publishers, subscriptions and service clients."""
        self.sim.close()
