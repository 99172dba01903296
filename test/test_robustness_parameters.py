"""Parameters (issue 9): for every parameter of every node, wrong types and out-of-range values.

The parameters are read from the node at run time (ListParameters, DescribeParameters: types,
ranges, read-only flags; the choices from the description's ``(one of: ...)``).  Each gets every
other type, values below and above its range, NaN and infinities (numbers and number arrays),
an unknown choice (strings with choices), wrong array lengths, and any value when read-only;
an undeclared name is tried too.  Every refusal must carry a reason and leave the old value; a
value the node accepts is set back.  Afterwards the node is alive, answers its normal request,
no parameter event of it carried a NaN, and the refusals its own checks made were logged.
"""
from __future__ import annotations

import math
import re
import signal

import pytest

pytest.importorskip("rclpy")

import robustness_tools as rt  # noqa: E402
from ros_helpers import Collector, RosSession, make_parameter_value, tracebacks  # noqa: E402

pytestmark = pytest.mark.ros  # starts ROS 2 nodes

T_BOOL, T_INT, T_DOUBLE, T_STRING, T_BYTES, T_BOOLS, T_INTS, T_DOUBLES, T_STRINGS = range(1, 10)
SAMPLE = {T_BOOL: True, T_INT: 7, T_DOUBLE: 0.5, T_STRING: "robustness", T_BYTES: b"\x01\x02",
          T_BOOLS: [True, False], T_INTS: [1, 2, 3], T_DOUBLES: [0.1, 0.2], T_STRINGS: ["a", "b"]}
INT64 = (-2**63, 2**63 - 1)
MINIMUM = {
    "puma_sim": {"physics_rate", "sigma_c", "sigma_m", "seed", "home", "noise_model", "base_frame"},
    "uncertainty_estimator": {"circle_spacing", "min_samples", "confidence", "state_file", "ml_interval"},
    "planner": {"velocity_profile.tau_max", "velocity_profile.f_max", "peg_in_hole.mu", "peg_in_hole.geometry"},
    "recorder": {"output", "storage", "topics", "discovery_period"},
}


@pytest.fixture(scope="module")
def harness():
    with RosSession("robustness_parameters", rosout=True) as h:
        yield h


def choices_of(description: str) -> list[str]:
    match = re.search(r"\(one of: ([^)]*)\)", description)
    return [c.strip() for c in match.group(1).split(",")] if match else []


def bad_values(d, current):
    """(label, type, value, must_refuse) for one parameter descriptor ``d``."""
    out = []
    ptype = d.type
    for other, value in SAMPLE.items():
        if other == ptype:
            continue
        lenient = ptype == T_DOUBLE and other == T_INT  # an integer for a float may be taken as one
        out.append((f"type {other}", other, value, not lenient and not d.dynamic_typing))
    if ptype == T_DOUBLE:
        for label, v in (("nan", math.nan), ("inf", math.inf), ("-inf", -math.inf)):
            out.append((label, T_DOUBLE, v, True))
        for r in d.floating_point_range:
            span = max(1.0, r.to_value - r.from_value)
            out += [("below range", T_DOUBLE, r.from_value - 0.5 * span, True),
                    ("above range", T_DOUBLE, r.to_value + 0.5 * span, True),
                    ("huge", T_DOUBLE, 1e308, r.to_value < 1e308)]
    if ptype == T_INT:
        for r in d.integer_range:
            if r.from_value > INT64[0]:
                out.append(("below range", T_INT, r.from_value - 1, True))
            if r.to_value < INT64[1]:
                out.append(("above range", T_INT, r.to_value + 1, True))
        out.append(("int64 max", T_INT, INT64[1], any(r.to_value < INT64[1] for r in d.integer_range)))
    if ptype == T_STRING:
        choices = choices_of(d.description)
        if choices:
            out.append(("unknown choice", T_STRING, "no_such_choice", True))
            out.append(("empty choice", T_STRING, "", "" not in choices))
        out.append(("long string", T_STRING, "x" * 10000, bool(choices)))
    if ptype == T_DOUBLES:
        n = len(current) if isinstance(current, list) else 0
        out += [("nan in array", T_DOUBLES, [math.nan] * max(n, 1), True),
                ("inf in array", T_DOUBLES, [math.inf] * max(n, 1), True),
                ("empty array", T_DOUBLES, [], False),
                ("longer array", T_DOUBLES, [0.0] * (n + 1), False),
                ("huge in array", T_DOUBLES, [1e308] * max(n, 1), False)]
    if ptype == T_STRINGS:
        out += [("empty strings", T_STRINGS, ["", ""], False)]
    if d.read_only:
        out.append(("read-only, same type", ptype, SAMPLE.get(ptype, 0), True))
        out = [(label, t, v, True) for label, t, v, _ in out]
    return out


@pytest.mark.parametrize("node", ["puma_sim", "uncertainty_estimator", "planner", "recorder"])
def test_wrong_types_and_out_of_range(node, harness, node_processes, tmp_path):
    h = harness
    problems: list[str] = []
    params = {"planner": rt.FAST_PLANNER, "recorder": {"output": str(tmp_path / "bag")}}.get(node, {})
    ready = {"puma_sim": {"/puma_sim/reset"}, "uncertainty_estimator": {"/uncertainty_estimator/fit"},
             "planner": {"/planner/plan_peg_in_hole"}, "recorder": set()}[node]
    proc = node_processes.start(node, params)
    h.wait_for_node(node, 90.0, proc, ready | {f"/{node}/set_parameters"})
    events = Collector(h, {"/parameter_events": "rcl_interfaces/msg/ParameterEvent"})
    names = h.list_parameters(node)
    assert MINIMUM[node] <= set(names), f"{node} parameters {sorted(names)} lack {MINIMUM[node] - set(names)}"
    descriptors = h.describe_parameters(node, names)
    before = h.get_parameters(node, names)
    tried = refused = accepted = 0
    own_refusals = 0
    for name in names:
        d = descriptors[name]
        for label, ptype, value, must_refuse in bad_values(d, before[name]):
            tried += 1
            result = h.set_parameter(node, name, make_parameter_value(ptype, value))
            if result is None:
                problems.append(f"{name} = {label}: no answer" + ("" if proc.alive() else " (node died)"))
                if not proc.alive():
                    break
                continue
            if result.successful:
                accepted += 1
                print(f"  accepted: {name} = {label} ({_short(value)})")
                if must_refuse:
                    problems.append(f"{name} = {label} ({_short(value)}): accepted, expected a refusal")
                back = h.set_parameter(node, name, make_parameter_value(d.type, before[name])) \
                    if before[name] is not None else None
                if before[name] is not None and (back is None or not back.successful):
                    problems.append(f"{name}: cannot set back {_short(before[name])} after {label}: {back}")
            else:
                refused += 1
                if not result.reason.strip():
                    problems.append(f"{name} = {label}: refused without a reason")
                if result.reason.startswith(name) or "refused" in result.reason or "must be" in result.reason:
                    own_refusals += 1
        if not proc.alive():
            problems.append(f"{node} died:\n{proc.stderr()[-3000:]}")
            break
    undeclared = h.set_parameter(node, "no_such_parameter", make_parameter_value(T_DOUBLE, 1.0))
    if undeclared is None or undeclared.successful:
        problems.append(f"an undeclared parameter was accepted: {undeclared}")
    if proc.alive():
        after = h.get_parameters(node, names)
        changed = [n for n in names if not rt.same_value(before[n], after[n])]
        if changed:
            problems.append(f"values changed by refused or restored sets: "
                            f"{[(n, _short(before[n]), _short(after[n])) for n in changed]}")
        try:
            rt.normal_request(h, node)
        except AssertionError as error:
            problems.append(f"normal request after the parameter fuzz: {error}")
        mine = [m for m in events.since("/parameter_events") if m.node == f"/{node}"]
        bad = [b for m in mine for b in rt.non_finite_leaves(m)]
        if bad:
            problems.append(f"parameter events with non-finite values: {bad[:5]}")
        if own_refusals and not h.rosout.select(node, 30, r"refused parameter"):
            problems.append("the node's own refusals were not logged ('refused parameter ...')")
        events.close()
        code = proc.stop(signal.SIGINT)
        if code != 0 or tracebacks(proc.stderr()):
            problems.append(f"SIGINT after the parameter fuzz: exit {code}\n{proc.stderr()[-2000:]}")
    print(f"\n{node}: {len(names)} parameters, {tried} bad sets: {refused} refused, {accepted} accepted "
          f"(and set back)")
    assert not problems, f"{node}: {len(problems)} problem(s):\n- " + "\n- ".join(problems)


def _short(value) -> str:
    text = repr(value)
    return text if len(text) < 60 else text[:57] + "..."
