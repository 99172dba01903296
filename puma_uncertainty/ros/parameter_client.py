"""The client side of another node's ``set_parameters`` service: the request and its refusals.

Every client of the project (the suite, the experiment clients) sets puma_sim's and the
planner's parameters this one way, so values get the types rclpy infers (an ``int`` stays an
integer, a list of floats a double array) and a refusal reads ``name: reason``.
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from rcl_interfaces.srv import SetParameters
from rclpy.node import Node
from rclpy.parameter import Parameter

from puma_uncertainty.ros.service_call import call_service

__all__ = ["refusals", "set_parameters_request", "set_remote_parameters"]


def set_parameters_request(values: Mapping[str, Any]) -> SetParameters.Request:
    """A SetParameters request for ``values`` (name -> Python value), in their order."""
    return SetParameters.Request(parameters=[Parameter(k, value=v).to_parameter_msg() for k, v in values.items()])


def refusals(values: Mapping[str, Any], response: SetParameters.Response) -> list[str]:
    """``name: reason`` of each value of ``values`` the answer ``response`` refused."""
    return [f"{name}: {result.reason}" for name, result in zip(values, response.results) if not result.successful]


def set_remote_parameters(node: Node, target: str, values: Mapping[str, Any], timeout: float = 30.0) -> None:
    """Set parameters of node ``target`` (e.g. ``/planner``) from ``node`` (spun by another thread),
    through a client of its own; RuntimeError naming what was refused."""
    client = node.create_client(SetParameters, f"{target}/set_parameters")
    try:
        refused = refusals(values, call_service(client, set_parameters_request(values), timeout))
    finally:
        node.destroy_client(client)
    if refused:
        raise RuntimeError(f"{target} refused parameters {dict(values)}: {refused}")
