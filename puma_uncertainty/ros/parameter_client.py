"""The client side of another node's ``set_parameters`` service: the request and its refusals.

Every client of the project (the suite, the experiment clients) sets puma_sim's and the
planner's parameters this one way, so values get the types rclpy infers (an ``int`` stays an
integer, a list of floats a double array) and a refusal reads ``name: reason``.
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter

__all__ = ["refusals", "set_parameters_request"]


def set_parameters_request(values: Mapping[str, Any]) -> SetParameters.Request:
    """A SetParameters request for ``values`` (name -> Python value), in their order."""
    return SetParameters.Request(parameters=[Parameter(k, value=v).to_parameter_msg() for k, v in values.items()])


def refusals(values: Mapping[str, Any], response: SetParameters.Response) -> list[str]:
    """``name: reason`` of each value of ``values`` the answer ``response`` refused."""
    return [f"{name}: {result.reason}" for name, result in zip(values, response.results) if not result.successful]
