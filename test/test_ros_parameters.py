"""ParameterTable: declared ranges and on-set validation, arrays included."""
import math

import pytest
from rclpy.parameter import Parameter
from ros_helpers import RosSession

from puma_uncertainty.ros.parameters import Param, ParameterTable

pytestmark = pytest.mark.ros  # starts ROS 2 nodes


@pytest.fixture()
def node():
    with RosSession("parameter_table_test", spin=False) as session:  # parameters are set in-process
        yield session.node


def _table(node, changes):
    rows = [
        Param("gain", 1.0, "a gain [1]", 0.0, 10.0),
        Param("count", 3, "a count", 1, 5),
        Param("mode", "a", "a mode", choices=("a", "b")),
        Param("point", [0.0, 0.0], "a point [m]",
              check=lambda v: None if len(v) == 2 else f"point={v!r}: expected 2 values"),
    ]
    return ParameterTable(node, rows, on_change=lambda name, value: changes.append((name, value)))


def test_valid_changes_are_accepted_and_reported(node):
    changes = []
    table = _table(node, changes)
    results = node.set_parameters([Parameter("gain", value=2.5), Parameter("point", value=[1.0, 2.0]),
                                   Parameter("mode", value="b")])
    assert all(r.successful for r in results)
    assert table["gain"] == 2.5 and table["point"] == [1.0, 2.0] and table["mode"] == "b"
    assert isinstance(table["point"], list)
    assert ("point", [1.0, 2.0]) in changes


# Ranges and types are enforced by rclpy from the descriptor, choices and rules by the table.
@pytest.mark.parametrize("name, value, words", [
    ("gain", math.nan, "range"),
    ("gain", 11.0, "range"),
    ("gain", "fast", "type"),
    ("count", 0, "range"),
    ("mode", "c", "one of"),
    ("point", [1.0, 2.0, 3.0], "expected 2 values"),
])
def test_bad_values_are_refused_with_a_reason(node, name, value, words):
    table = _table(node, [])
    before = table[name]
    result = node.set_parameters([Parameter(name, value=value)])[0]
    assert not result.successful
    assert words in result.reason
    assert table[name] == before


def test_integer_for_a_float_is_accepted(node):
    table = _table(node, [])
    node.set_parameters([Parameter("gain", value=3.0)])
    assert table["gain"] == 3.0


def test_invalid_default_fails_at_start_up(node):
    with pytest.raises(ValueError, match="gain"):
        ParameterTable(node, [Param("gain", -1.0, "a gain", 0.0, 1.0)])
