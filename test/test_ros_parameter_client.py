"""ros.parameter_client: the SetParameters request keeps rclpy's types; refusals name the parameter."""
import pytest

pytest.importorskip("rclpy")
from rcl_interfaces.msg import ParameterType, SetParametersResult  # noqa: E402
from rcl_interfaces.srv import SetParameters  # noqa: E402

from puma_uncertainty.ros.parameter_client import refusals, set_parameters_request  # noqa: E402


def test_request_types_follow_the_python_values_in_order():
    request = set_parameters_request({"seed": 7, "guard_force": 0.5, "guard_velocity": [0.0, 0.0, -0.005],
                                      "guard_enabled": True, "method": "dp"})
    got = [(p.name, p.value.type) for p in request.parameters]
    assert got == [("seed", ParameterType.PARAMETER_INTEGER), ("guard_force", ParameterType.PARAMETER_DOUBLE),
                   ("guard_velocity", ParameterType.PARAMETER_DOUBLE_ARRAY),
                   ("guard_enabled", ParameterType.PARAMETER_BOOL), ("method", ParameterType.PARAMETER_STRING)]
    assert request.parameters[0].value.integer_value == 7
    assert list(request.parameters[2].value.double_array_value) == [0.0, 0.0, -0.005]


def test_refusals_name_each_refused_value():
    response = SetParameters.Response(results=[SetParametersResult(successful=True),
                                               SetParametersResult(successful=False, reason="must be >= 0")])
    assert refusals({"a": 1, "b": -1}, response) == ["b: must be >= 0"]
    assert refusals({"a": 1}, SetParameters.Response(results=[SetParametersResult(successful=True)])) == []
