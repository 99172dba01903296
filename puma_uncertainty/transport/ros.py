"""The one client of ``puma_sim``: the :class:`~puma_uncertainty.protocols.simulator.Simulator` over ROS.

:class:`PumaSimClient` owns every connection to one puma_sim (as nav2_simple_commander's
navigator owns its action clients): the ``~/reset`` (std_srvs/Trigger), ``~/set_paused``
(std_srvs/SetBool), ``~/set_parameters`` and ``~/get_parameters`` service clients, the
``cmd_vel`` (TwistStamped) and ``joint_trajectory`` (JointTrajectory) publishers, its latched
``~/status`` (DiagnosticArray: :class:`~puma_uncertainty.protocols.simulator.SimStatus`, the state
as data) and the streams a protocol asks for (``wrist_wrench``, ``tool_pose``,
``ground_truth/tool_pose``, ``clock``).  The answers of reset and set_paused stay human-readable;
what a client needs of them (the reset's sim time, the queue's length) is read from the status
the node publishes before it answers.

The node it lives on is spun by the caller: by an executor in another thread (the default
``spin=time.sleep`` between looks), or by ``spin(seconds)`` itself (e.g. ``rclpy.spin_once``).
"""
from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped, TwistStamped, WrenchStamped
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.parameter import parameter_value_to_python
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from puma_uncertainty.protocols.simulator import STREAMS, Sample, SimStatus
from puma_uncertainty.ros.conversions import to_duration, to_seconds, to_time
from puma_uncertainty.ros.draining import create_draining_subscription
from puma_uncertainty.ros.matching import wait_for_subscribers
from puma_uncertainty.ros.parameter_client import refusals, set_parameters_request
from puma_uncertainty.ros.qos import COMMANDS, LATCHED, SENSOR_STREAM
from puma_uncertainty.ros.service_call import call_service
from puma_uncertainty.ros.status import key_values

__all__ = ["PumaSimClient"]


def _wrench(msg: WrenchStamped) -> tuple[float, ...]:
    f, t = msg.wrench.force, msg.wrench.torque
    return (f.x, f.y, f.z, t.x, t.y, t.z)


def _pose(pose: Any) -> tuple[float, ...]:
    p, o = pose.position, pose.orientation
    return (p.x, p.y, p.z, o.x, o.y, o.z, o.w)


# stream -> (message type, values of a message, QoS)
_STREAM_TYPES: dict[str, tuple[Any, Callable[[Any], tuple[float, ...]]]] = {
    "wrist_wrench": (WrenchStamped, _wrench),
    "tool_pose": (PoseWithCovarianceStamped, lambda msg: _pose(msg.pose.pose)),
    "ground_truth/tool_pose": (PoseStamped, lambda msg: _pose(msg.pose)),
}


class PumaSimClient:
    """puma_sim ``sim`` (its full name, e.g. ``/puma_sim`` or ``/sim_0/puma_sim``) from ``node``.

    ``topics``: the prefix of its topics (``""``: the node's own namespace, relative names;
    ``/sim_0``: that namespace's); ``streams``: which of :data:`~puma_uncertainty.protocols.simulator.STREAMS`
    to subscribe (``clock`` is ``<topics>/clock``, best effort); ``timeout`` [s wall]: for
    every wait.
    """

    def __init__(self, node: Node, sim: str = "/puma_sim", topics: str = "", streams: Sequence[str] = (),
                 timeout: float = 60.0, spin: Callable[[float], Any] = time.sleep) -> None:
        unknown = [s for s in streams if s not in STREAMS]
        if unknown:
            raise ValueError(f"streams: unknown {unknown!r}; expected some of {STREAMS!r}")
        if not (math.isfinite(timeout) and timeout > 0):
            raise ValueError(f"timeout={timeout!r}: must be > 0 [s]")
        self.node, self.name, self.timeout, self._spin = node, "/" + sim.strip("/"), float(timeout), spin
        prefix = topics.rstrip("/") + "/" if topics else ""
        self._lock = threading.Lock()
        self._status: SimStatus | None = None
        self._since = -math.inf               # samples stamped at or before it (the last reset) are dropped
        self._samples: dict[str, list[Sample]] = {s: [] for s in streams}
        self._services = {
            "reset": node.create_client(Trigger, f"{self.name}/reset"),
            "pause": node.create_client(SetBool, f"{self.name}/set_paused"),
            "set": node.create_client(SetParameters, f"{self.name}/set_parameters"),
            "get": node.create_client(GetParameters, f"{self.name}/get_parameters"),
        }
        self.cmd_vel = node.create_publisher(TwistStamped, f"{prefix}cmd_vel", COMMANDS)
        self.joint_trajectory = node.create_publisher(JointTrajectory, f"{prefix}joint_trajectory", COMMANDS)
        self._matched = False
        self._subs = [node.create_subscription(DiagnosticArray, f"{self.name}/status", self._on_status, LATCHED)]
        for stream in streams:
            if stream == "clock":
                # best effort is compatible with either kind of /clock publisher
                self._subs.append(node.create_subscription(
                    Clock, f"{prefix}clock" if prefix else "/clock", self._on_clock,
                    QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)))
            else:
                msg_type, values = _STREAM_TYPES[stream]
                self._subs.append(create_draining_subscription(
                    node, msg_type, f"{prefix}{stream}",
                    lambda msg, s=stream, v=values: self._add(s, to_seconds(msg.header.stamp), v(msg)), SENSOR_STREAM))

    def close(self) -> None:
        """Destroy every subscription, publisher and service client of this client."""
        for sub in self._subs:
            self.node.destroy_subscription(sub)
        for pub in (self.cmd_vel, self.joint_trajectory):
            self.node.destroy_publisher(pub)
        for cli in self._services.values():
            self.node.destroy_client(cli)
        self._subs = []

    # ---------------------------------------------------------------- callbacks
    def _on_status(self, msg: DiagnosticArray) -> None:
        status = SimStatus.from_key_values(key_values(msg))
        with self._lock:
            self._status = status

    def _on_clock(self, msg: Clock) -> None:
        self._add("clock", to_seconds(msg.clock), ())

    def _add(self, stream: str, stamp: float, values: tuple[float, ...]) -> None:
        with self._lock:
            if stamp > self._since:
                samples = self._samples[stream]
                if stream == "clock" and samples:   # the latest only: nobody reads the clock's past
                    samples[0] = Sample(stamp, values)
                else:
                    samples.append(Sample(stamp, values))

    # ---------------------------------------------------------------- waiting
    def _wait_for(self, predicate: Callable[[], Any], what: str) -> Any:
        deadline = time.monotonic() + self.timeout
        while True:
            with self._lock:
                value = predicate()
            if value:
                return value
            if time.monotonic() > deadline:
                raise RuntimeError(f"{self.name}: no {what} within {self.timeout:g} s")
            self._spin(0.002)

    def status(self) -> SimStatus:
        """The latest ``~/status`` (waits for the first)."""
        return self._wait_for(lambda: self._status, "~/status")

    def _served(self, call: Callable[[], Any]) -> tuple[Any, SimStatus]:
        """``call()``'s answer and the status after it: the first with more requests served."""
        before = self.status().requests
        answer = call()
        return answer, self._wait_for(lambda: self._status if self._status.requests > before else None,
                                      "~/status after the request")

    def _call(self, key: str, request: Any) -> Any:
        return call_service(self._services[key], request, self.timeout, wait=self._spin)

    # ---------------------------------------------------------------- the Simulator interface
    def reset(self, seed: int | None = None) -> float:
        self.set_paused(True)
        if seed is not None:
            self.set_parameters({"seed": int(seed)})
        answer, status = self._served(lambda: self._call("reset", Trigger.Request()))
        if not answer.success:
            raise RuntimeError(f"{self.name}/reset failed: {answer.message}")
        with self._lock:
            for samples in self._samples.values():
                samples.clear()
            self._since = status.reset_time   # messages from before the reset may still be on their way
        return status.reset_time

    def set_paused(self, paused: bool) -> SimStatus:
        answer, status = self._served(lambda: self._call("pause", SetBool.Request(data=bool(paused))))
        if not answer.success:
            raise RuntimeError(f"{self.name}/set_paused({paused}) failed: {answer.message}")
        return status

    def set_parameters(self, values: Mapping[str, Any]) -> None:
        refused = refusals(values, self._call("set", set_parameters_request(values)))
        if refused:
            raise RuntimeError(f"{self.name} refused {dict(values)}: {refused}")

    def get_parameters(self, names: Sequence[str]) -> dict[str, Any]:
        result = self._call("get", GetParameters.Request(names=list(names)))
        if len(result.values) != len(names):
            raise RuntimeError(f"{self.name}: no parameters {list(names)!r}")
        return {n: parameter_value_to_python(v) for n, v in zip(names, result.values)}

    def _match(self) -> None:
        if not self._matched:   # once: the recorder and puma_sim get every command
            self._matched = True
            wait_for_subscribers(self.node, (self.cmd_vel, self.joint_trajectory))

    def send_twist(self, linear: Sequence[float], stamp: float, angular: Sequence[float] = (0.0, 0.0, 0.0)) -> None:
        self._match()
        msg = TwistStamped()
        msg.header.frame_id = "base_link"
        msg.header.stamp = to_time(max(float(stamp), 0.0))
        t = msg.twist
        t.linear.x, t.linear.y, t.linear.z = (float(x) for x in linear)
        t.angular.x, t.angular.y, t.angular.z = (float(x) for x in angular)
        self.cmd_vel.publish(msg)

    def send_joint_move(self, joint_names: Sequence[str], points: Sequence[tuple[Sequence[float], float]],
                        stamp: float) -> None:
        self._match()
        msg = JointTrajectory(joint_names=list(joint_names))
        msg.header.stamp = to_time(max(float(stamp), 0.0))
        msg.points = [JointTrajectoryPoint(positions=[float(x) for x in q], time_from_start=to_duration(t))
                      for q, t in points]
        self.joint_trajectory.publish(msg)

    def deliver(self, count: int) -> None:
        """Every subscriber acknowledged the commands, and the paused puma_sim holds ``count``
        (its callbacks queue them after the acknowledgement: its status says when)."""
        for pub in (self.cmd_vel, self.joint_trajectory):
            pub.wait_for_all_acked(timeout=Duration(seconds=self.timeout))
        self._wait_for(lambda: self._status is not None and self._status.queued >= count,
                       f"{count} commands queued")

    def samples(self, stream: str) -> Iterator[Sample]:
        seen = 0
        while True:
            batch = self._wait_for(lambda: self._samples[stream][seen:], f"{stream} message")
            seen += len(batch)
            yield from batch

    def latest(self, stream: str) -> Sample:
        """The latest sample of ``stream`` since the last reset (waits for the first)."""
        return self._wait_for(lambda: self._samples[stream][-1:], f"{stream} message")[0]

    def collected(self, stream: str) -> list[Sample]:
        with self._lock:
            return list(self._samples[stream])

    def advance_to(self, t: float) -> None:
        """Until ``clock`` passes ``t`` (RuntimeError when the clock stops for ``timeout``)."""
        deadline = None
        last = None
        while True:
            with self._lock:
                clock = self._samples["clock"]
                now = clock[-1].stamp if clock else None
            if now is not None and now >= t:
                return
            if now != last or deadline is None:
                last, deadline = now, time.monotonic() + self.timeout
            elif time.monotonic() > deadline:
                raise RuntimeError(f"{self.name}: simulation time stuck at {last} s, waiting for {t:.3f} s")
            self._spin(0.02)
