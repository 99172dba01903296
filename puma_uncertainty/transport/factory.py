"""The one way to a :class:`~puma_uncertainty.protocols.simulator.Simulator`: puma_sim in this
process (:class:`~puma_uncertainty.transport.in_process.InProcessSim`, ROS-free) or a puma_sim node
over ROS (:class:`~puma_uncertainty.transport.ros.PumaSimClient`), chosen by whether a ROS node to
reach it from is given.  The protocols run the same on either (test_experiments_transports.py)."""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from puma_uncertainty.protocols.simulator import STREAMS, Simulator
from puma_uncertainty.transport.in_process import InProcessSim

__all__ = ["open_simulator"]


def open_simulator(parameters: Mapping[str, Any] | None = None, *, node: Any = None, name: str = "/puma_sim",
                   streams: Sequence[str] = STREAMS, **ros: Any) -> Simulator:
    """puma_sim keeping ``streams``: without ``node``, in this process, puma_sim's defaults with
    ``parameters`` over them; with one, the node ``name`` reached from ``node`` (spun by the
    caller; ``ros``: :class:`~puma_uncertainty.transport.ros.PumaSimClient`'s ``topics``,
    ``timeout``, ``spin``), which has its own parameters: ``parameters`` are refused there (set
    them with ``set_parameters``), as ROS options are in process."""
    if node is None:
        if ros:
            raise ValueError(f"{sorted(ros)}: options of a simulator over ROS, not of one in process")
        return InProcessSim(parameters, streams)
    if parameters:
        raise ValueError("over ROS, puma_sim has the node's parameters: set them with set_parameters")
    from puma_uncertainty.transport.ros import PumaSimClient   # rclpy only when over ROS: the core runs without it

    return PumaSimClient(node, name, streams=streams, **ros)
