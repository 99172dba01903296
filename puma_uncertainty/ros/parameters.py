"""Parameters declared from one table, with descriptors, ranges and an on-set validation callback.

A node lists its parameters as :class:`~puma_uncertainty.params.Param` rows (ROS-free);
:class:`ParameterTable` declares them all with
descriptions and ranges (which rclpy enforces for ``ros2 param set`` too), and installs a
callback that runs each row's ``check`` (finite numbers, choices, custom rules) before a
change is accepted, so a bad value is refused with its reason and the old one stays.
"""
from __future__ import annotations

import array
from collections.abc import Callable, Sequence
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter

from puma_uncertainty.params import Param

__all__ = ["Param", "ParameterTable", "descriptor", "plain"]  # nodes write their rows with Param


def plain(value: Any) -> Any:
    """rclpy hands double and integer arrays over as ``array.array``: make them lists."""
    return list(value) if isinstance(value, array.array) else value


def descriptor(param: Param) -> ParameterDescriptor:
    """The ROS descriptor of a row: its description (with the choices), read-only flag and range."""
    text = param.description
    if param.choices:
        text += f" (one of: {', '.join(param.choices)})"
    desc = ParameterDescriptor(description=text, read_only=param.read_only, dynamic_typing=param.dynamic_typing)
    if param.low is not None and param.high is not None:
        if isinstance(param.default, bool):
            pass
        elif isinstance(param.default, int):
            desc.integer_range = [IntegerRange(from_value=int(param.low), to_value=int(param.high), step=0)]
        elif isinstance(param.default, float):
            desc.floating_point_range = [FloatingPointRange(from_value=float(param.low),
                                                            to_value=float(param.high), step=0.0)]
    return desc


class ParameterTable:
    """Declares a node's parameters and keeps their validated values in ``values``.

    ``on_change(name, value)`` (optional) is called after a change has been accepted.
    """

    def __init__(self, node: Node, params: Sequence[Param],
                 on_change: Callable[[str, Any], None] | None = None) -> None:
        self._node = node
        self._params = {p.name: p for p in params}
        self._on_change = on_change
        self.values: dict[str, Any] = {}
        for p in params:
            try:
                value = plain(node.declare_parameter(p.name, p.default, descriptor(p)).value)
            except ParameterException as error:  # an override of the wrong type or out of range
                raise ValueError(f"invalid parameter {p.name}: {error}") from None
            reason = p.validate(value)
            if reason is not None:
                raise ValueError(f"invalid parameter {reason}")
            self.values[p.name] = value
        node.add_on_set_parameters_callback(self._validate)
        node.add_post_set_parameters_callback(self._accepted)

    def __getitem__(self, name: str) -> Any:
        return self.values[name]

    def _validate(self, changes: list[Parameter]) -> SetParametersResult:
        for change in changes:
            spec = self._params.get(change.name)
            if spec is None:
                continue
            expected = type(spec.default)
            value = plain(change.value)
            if not spec.dynamic_typing and expected is float and isinstance(value, int) \
                    and not isinstance(value, bool):
                value = float(value)
            if not spec.dynamic_typing and not isinstance(value, expected):
                reason = f"{change.name}={value!r}: expected {expected.__name__}"
            else:
                reason = spec.validate(value)
            if reason is not None:
                self._node.get_logger().warning(f"refused parameter {reason}")
                return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    def _accepted(self, changes: list[Parameter]) -> None:
        for change in changes:
            if change.name in self._params:
                value = plain(change.value)
                self.values[change.name] = value
                if self._on_change is not None:
                    self._on_change(change.name, value)
