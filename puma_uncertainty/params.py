"""A parameter as a row: name, default, description (units), range or choices (ROS-free).

The rows are the one source of every node parameter: ``ros.parameters`` declares them with
descriptors, ``sim.config.SimConfig`` takes its defaults from puma_sim's rows, and
``nodes.parameter_files`` writes config/*.yaml and the README's tables from them.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any


@dataclass(frozen=True)
class Param:
    """One parameter: name, default, description (with units), optional range or choices."""

    name: str
    default: Any
    description: str
    low: float | int | None = None
    high: float | int | None = None
    choices: Sequence[str] = ()
    read_only: bool = False
    # Extra rule: returns an error message for a bad value, or None.
    check: Callable[[Any], str | None] | None = None
    dynamic_typing: bool = field(default=False)

    def validate(self, value: Any) -> str | None:
        """The reason ``value`` is refused, or None when it is acceptable."""
        values = value if isinstance(value, (list, tuple)) else [value]
        for item in values:
            if isinstance(item, float) and not math.isfinite(item):
                return f"{self.name}={value!r}: must be finite"
            if isinstance(item, (int, float)) and not isinstance(item, bool):
                if self.low is not None and item < self.low:
                    return f"{self.name}={value!r}: below the minimum {self.low}"
                if self.high is not None and item > self.high:
                    return f"{self.name}={value!r}: above the maximum {self.high}"
        if self.choices and value not in self.choices:
            return f"{self.name}={value!r}: expected one of {', '.join(self.choices)}"
        if self.check is not None:
            return self.check(value)
        return None
