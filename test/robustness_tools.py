"""Helpers of the robustness tests (issue 9): a message fuzzer, what the nodes must reject, their
normal requests.  Sessions, node processes and waits are ros_helpers'.

* :class:`Fuzzer` builds, for any message or service-request class, a seeded mix of valid and
  invalid content from rosidl introspection (``get_fields_and_field_types()`` / ``SLOT_TYPES``):
  NaN and infinities, huge values, empty and mismatched arrays, unknown joint names, wrong or empty
  frame_ids, stamps in the past and the future.  Each mutation is labelled with its kind.
* :func:`non_finite_leaves` walks any message and lists the numeric fields that are not finite.
* :func:`probes` are the bad inputs each node must reject with a logged reason, and
  :func:`normal_request` asserts that a node still does its job.

ROS is imported lazily so that ``import robustness_tools`` works without a ROS environment.
"""
from __future__ import annotations

import importlib
import itertools
import math
import random
import re
import struct
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

from ros_helpers import Collector, RosSession, message_class, publish_paced, wait_until

JOINT_NAMES = tuple(f"joint_{i}" for i in range(1, 7))
UNKNOWN_JOINTS = ("joint_7", "joint_0", "JOINT_1", "", "joint_1 ", "élbow")
WRONG_FRAMES = ("world", "map", "tool0", "base_link ", "BASE_LINK", "/base_link", "x" * 300)
# The kinds of invalid content a mutation can put in (labels of Fuzzer.mutate).
KINDS = ("nan", "inf", "huge", "extreme_int", "empty_array", "mismatched_array", "unknown_joint_name",
         "wrong_frame_id", "empty_frame_id", "stamp_past", "stamp_future", "bad_nanosec", "long_string")
INT_RANGES = {
    "int8": (-2**7, 2**7 - 1), "uint8": (0, 2**8 - 1), "int16": (-2**15, 2**15 - 1), "uint16": (0, 2**16 - 1),
    "int32": (-2**31, 2**31 - 1), "uint32": (0, 2**32 - 1), "int64": (-2**63, 2**63 - 1), "uint64": (0, 2**64 - 1),
    "octet": (0, 255), "char": (0, 255),
}
FLOAT32_MAX = 3.4028234e38


# -- introspection ---------------------------------------------------------------------------------
def _slot_class(slot: Any) -> type:
    return getattr(importlib.import_module(".".join(slot.namespaces)), slot.name)


_FIELDS: dict[type, list[tuple[str, Any]]] = {}
_KINDS: dict[int, str] = {}


def fields(cls_or_msg: Any) -> list[tuple[str, Any]]:
    """(field name, rosidl_parser.definition slot type) of a message class or instance."""
    cls = cls_or_msg if isinstance(cls_or_msg, type) else type(cls_or_msg)
    out = _FIELDS.get(cls)
    if out is None:
        out = _FIELDS[cls] = list(zip(cls.get_fields_and_field_types().keys(), cls.SLOT_TYPES))
    return out


def _kind(slot: Any) -> str:
    """'message', 'sequence', 'array', 'string', 'float', 'int', 'bool', 'octet' of a slot type."""
    kind = _KINDS.get(id(slot))
    if kind is None:
        kind = _KINDS[id(slot)] = _kind_of(slot)
    return kind


def _kind_of(slot: Any) -> str:
    from rosidl_parser import definition as d

    if isinstance(slot, d.NamespacedType):
        return "message"
    if isinstance(slot, d.AbstractSequence):
        return "sequence"
    if isinstance(slot, d.Array):
        return "array"
    if isinstance(slot, d.AbstractGenericString):
        return "string"
    name = slot.typename
    if name in ("float", "double", "long double"):
        return "float"
    if name == "boolean":
        return "bool"
    if name in ("octet", "byte"):
        return "octet"
    return "int"


@dataclass
class Leaf:
    """A place in a message that a mutation can change: ``owner.<name>`` (or item ``index``)."""

    path: str
    owner: Any
    name: str
    slot: Any
    index: int | None = None
    siblings: tuple[str, ...] = ()  # other sequences of the same owner (for mismatched lengths)

    def get(self) -> Any:
        value = getattr(self.owner, self.name)
        return value if self.index is None else value[self.index]

    def set(self, value: Any) -> None:
        if self.index is None:
            setattr(self.owner, self.name, value)
        else:
            seq = list(getattr(self.owner, self.name))
            seq[self.index] = value
            setattr(self.owner, self.name, seq)


def leaves(msg: Any, prefix: str = "", max_items: int = 8) -> list[Leaf]:
    """Every field of ``msg`` a mutation can touch, nested messages and sequence items included."""
    out: list[Leaf] = []
    flds = fields(msg)
    seqs = tuple(n for n, s in flds if _kind(s) == "sequence")
    for name, slot in flds:
        path = f"{prefix}{name}"
        kind = _kind(slot)
        if kind == "message":
            out += leaves(getattr(msg, name), path + ".", max_items)
            continue
        out.append(Leaf(path, msg, name, slot, siblings=tuple(s for s in seqs if s != name)))
        if kind in ("sequence", "array"):
            value = getattr(msg, name)
            vkind = _kind(slot.value_type)
            for i in range(min(len(value), max_items)):
                if vkind == "message":
                    out += leaves(value[i], f"{path}[{i}].", max_items)
                else:
                    out.append(Leaf(f"{path}[{i}]", msg, name, slot.value_type, index=i))
    return out


def _is_stamp(leaf: Leaf) -> bool:
    return type(leaf.owner).__name__ in ("Time", "Duration")


def _element_class_name(leaf: Leaf) -> str:
    return type(leaf.owner).__name__


# -- the fuzzer ------------------------------------------------------------------------------------
class Fuzzer:
    """Seeded generator of valid and invalid messages (module docstring).

    ``message(cls, valid)`` returns ``(msg, kinds)``: ``valid(rng)`` (optional) gives a valid
    message to start from; with probability ``p_valid`` it is returned as it is (kinds empty),
    otherwise 1-3 mutations are applied (or, 1 time in 10, every leaf is randomised), and
    ``kinds`` names what was done.
    """

    def __init__(self, seed: int, p_valid: float = 0.3, frames: Sequence[str] = ("base_link",),
                 joint_names: Sequence[str] = JOINT_NAMES) -> None:
        self.rng = random.Random(seed)
        self.p_valid = p_valid
        self.frames = tuple(frames)
        self.joint_names = tuple(joint_names)

    # values of one category --------------------------------------------------------------------
    def bad_float(self, float32: bool = False) -> tuple[float, str]:
        r = self.rng.random()
        big = FLOAT32_MAX if float32 else 1e308
        if r < 0.3:
            return math.nan, "nan"
        if r < 0.55:
            return self.rng.choice((math.inf, -math.inf)), "inf"
        return self.rng.choice((big, -big, 1e12, -1e12, 1e30 if not float32 else 1e30, 5e-324, -0.0)), "huge"

    def valid_float(self) -> float:
        return self.rng.choice((0.0, self.rng.uniform(-1.0, 1.0), self.rng.uniform(-1e-3, 1e-3)))

    def bad_int(self, typename: str) -> tuple[int, str]:
        lo, hi = INT_RANGES.get(typename, (-2**31, 2**31 - 1))
        return self.rng.choice((lo, hi, 0, hi // 2 + 1, lo + 1 if lo < 0 else 1)), "extreme_int"

    def bad_string(self, leaf: Leaf) -> tuple[str, str]:
        if leaf.name == "frame_id" or "frame" in leaf.name:
            if self.rng.random() < 0.35:
                return "", "empty_frame_id"
            return self.rng.choice(WRONG_FRAMES), "wrong_frame_id"
        if "joint" in leaf.path or leaf.name in ("name", "joint_names"):
            return self.rng.choice(UNKNOWN_JOINTS), "unknown_joint_name"
        return self.rng.choice(("", "nan", "inf", "x" * 5000, "\u00e9\u00e8\u4e2d", "1e309", "-1", "true")), \
            "long_string"

    def bad_stamp(self, leaf: Leaf) -> tuple[int, str]:
        """A bad ``sec`` or ``nanosec`` for a Time / Duration."""
        if leaf.name == "nanosec":
            return self.rng.choice((10**9, 2**32 - 1, 999_999_999)), "bad_nanosec"
        lo, hi = INT_RANGES["int32"]
        if self.rng.random() < 0.5:
            return self.rng.choice((1, 0, lo, -1, -100)), "stamp_past"
        return self.rng.choice((hi, hi - 1, 10**9, 3600 * 24 * 365, self.rng.randint(1, 120))), "stamp_future"

    def sequence_value(self, leaf: Leaf, n: int) -> list:
        vt = leaf.slot.value_type
        k = _kind(vt)
        if k == "float":
            return [self.valid_float() for _ in range(n)]
        if k == "int":
            lo, hi = INT_RANGES.get(vt.typename, (-2**31, 2**31 - 1))
            return [self.rng.randint(max(lo, -5), min(hi, 5)) for _ in range(n)]
        if k == "bool":
            return [self.rng.random() < 0.5 for _ in range(n)]
        if k == "octet":
            return bytes(self.rng.randrange(256) for _ in range(n))
        if k == "string":
            pool = self.joint_names + UNKNOWN_JOINTS if "joint" in leaf.path or leaf.name == "name" \
                else ("a", "", "sigma_c", "nan")
            return [self.rng.choice(pool) for _ in range(n)]
        cls = _slot_class(vt)
        items = []
        for _ in range(n):
            item = cls()
            for sub in leaves(item):
                if _kind(sub.slot) in ("float", "int", "string", "bool"):
                    self.mutate_leaf(sub, valid=self.rng.random() < 0.5)
            items.append(item)
        return items

    def mutate_leaf(self, leaf: Leaf, valid: bool = False) -> str | None:
        """Give ``leaf`` a value (bad unless ``valid``); the kind of the change, or None."""
        k = _kind(leaf.slot)
        try:
            if _is_stamp(leaf) and k == "int":
                value, kind = self.bad_stamp(leaf)
                if valid:
                    value, kind = 0, None
                leaf.set(value)
                return kind
            if k == "float":
                f32 = leaf.slot.typename == "float"
                value, kind = (self.valid_float(), None) if valid else self.bad_float(f32)
                leaf.set(value)
                return kind
            if k == "int":
                lo, hi = INT_RANGES.get(leaf.slot.typename, (-2**31, 2**31 - 1))
                value, kind = (self.rng.randint(max(lo, 0), min(hi, 3)), None) if valid \
                    else self.bad_int(leaf.slot.typename)
                leaf.set(value)
                return kind
            if k == "bool":
                leaf.set(self.rng.random() < 0.5)
                return None
            if k == "octet":
                leaf.set(bytes([self.rng.randrange(256)]))
                return None
            if k == "string":
                if valid:
                    leaf.set(self.rng.choice(self.frames) if "frame" in leaf.name else leaf.get())
                    return None
                value, kind = self.bad_string(leaf)
                leaf.set(value)
                return kind
            if k == "sequence":
                current = len(leaf.get())
                r = self.rng.random()
                if valid or r < 0.35:
                    n = 0 if not valid else current
                    kind = "empty_array" if not valid else None
                else:
                    n = self.rng.choice([m for m in (1, 2, 5, 7, 13, 100) if m != current] or [current + 1])
                    kind = "mismatched_array"
                leaf.set(self.sequence_value(leaf, n))
                return kind
            if k == "array":
                vt = leaf.slot.value_type
                if _kind(vt) == "float":
                    values = list(leaf.get())
                    i = self.rng.randrange(len(values))
                    values[i], kind = self.bad_float(vt.typename == "float")
                    leaf.set(values)
                    return kind
                return None
        except (AssertionError, TypeError, ValueError, OverflowError, IndexError):
            return None  # the generated class refused the value: nothing was changed
        return None

    def mutate(self, msg: Any, count: int | None = None) -> list[str]:
        """Apply ``count`` (1-3) random bad mutations to ``msg``; their kinds."""
        kinds = []
        for _ in range(count or self.rng.randint(1, 3)):
            candidates = leaves(msg)
            if not candidates:
                break
            kind = self.mutate_leaf(self.rng.choice(candidates))
            if kind:
                kinds.append(kind)
        return kinds

    def randomise(self, msg: Any) -> list[str]:
        kinds = []
        for leaf in leaves(msg):
            kind = self.mutate_leaf(leaf, valid=self.rng.random() < 0.5)
            if kind:
                kinds.append(kind)
        return kinds

    def message(self, cls: type, valid: Callable[[random.Random], Any] | None = None) -> tuple[Any, list[str]]:
        msg = valid(self.rng) if valid is not None else cls()
        r = self.rng.random()
        if r < self.p_valid:
            return msg, []
        if r < self.p_valid + 0.1:
            return msg, self.randomise(msg)
        return msg, self.mutate(msg)

    def every_field_bad(self, cls: type, valid: Callable[[random.Random], Any] | None = None,
                        per_field: int = 3) -> Iterator[tuple[str, Any, str]]:
        """For each leaf of a valid request in turn, ``per_field`` requests with only that leaf bad:
        ``(path, request, kind)``."""
        template = valid(self.rng) if valid is not None else cls()
        paths = [leaf.path for leaf in leaves(template)]
        for path in paths:
            for _ in range(per_field):
                req = valid(self.rng) if valid is not None else cls()
                target = [leaf for leaf in leaves(req) if leaf.path == path]
                if not target:
                    continue
                kind = self.mutate_leaf(target[0])
                if kind is not None:
                    yield path, req, kind


# -- checking what a node publishes -------------------------------------------------------------------
NUMBER = re.compile(r"^[+-]?(nan|inf|infinity|\d+\.?\d*(e[+-]?\d+)?|\.\d+(e[+-]?\d+)?)$", re.IGNORECASE)


def non_finite_leaves(msg: Any, prefix: str = "") -> list[str]:
    """Paths of the numeric fields of ``msg`` that are NaN or infinite (numeric strings and
    32FC1 / 64FC1 image data included)."""
    bad: list[str] = []
    for name, slot in fields(msg):
        value = getattr(msg, name)
        path = f"{prefix}{name}"
        kind = _kind(slot)
        if kind == "message":
            bad += non_finite_leaves(value, path + ".")
        elif kind == "float":
            if not math.isfinite(value):
                bad.append(f"{path}={value!r}")
        elif kind == "string":
            if NUMBER.match(value.strip()) and not math.isfinite(float(value)):
                bad.append(f"{path}={value!r}")
        elif kind in ("sequence", "array"):
            vk = _kind(slot.value_type)
            if vk == "message":
                for i, item in enumerate(value):
                    bad += non_finite_leaves(item, f"{path}[{i}].")
            elif vk == "float":
                bad += [f"{path}[{i}]={v!r}" for i, v in enumerate(value) if not math.isfinite(v)]
            elif vk == "string":
                bad += [f"{path}[{i}]={v!r}" for i, v in enumerate(value)
                        if NUMBER.match(v.strip()) and not math.isfinite(float(v))]
    if type(msg).__name__ == "Image" and getattr(msg, "encoding", "") in ("32FC1", "64FC1"):
        size = 4 if msg.encoding == "32FC1" else 8
        data = bytes(msg.data)
        fmt = ("<" if not msg.is_bigendian else ">") + ("f" if size == 4 else "d") * (len(data) // size)
        values = struct.unpack(fmt, data[: size * (len(data) // size)])
        n = sum(1 for v in values if not math.isfinite(v))
        if n:
            bad.append(f"{prefix}data: {n} non-finite pixels")
    if type(msg).__name__ == "DiagnosticArray":  # KeyValue strings: numbers must be finite
        for s in msg.status:
            bad += [f"{prefix}status[{s.name}].{kv.key}={kv.value!r}" for kv in s.values
                    if NUMBER.match(kv.value.strip()) and not math.isfinite(float(kv.value))]
    return bad



def same_value(a: Any, b: Any) -> bool:
    """Equality with NaN == NaN (a parameter that stayed NaN stayed what it was)."""
    if isinstance(a, float) and isinstance(b, float):
        return a == b or (math.isnan(a) and math.isnan(b))
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(same_value(x, y) for x, y in zip(a, b))
    return a == b



# -- the project's nodes: valid messages, probes of rejected input, normal requests -----------------
HOME = (0.0, 0.7853981633974483, -3.141592653589793, 0.0, -0.7853981633974483, 0.0)
PEG_START = (-1.2, 1.5)          # peg_in_hole_server's default geometry (notch): a free start ...
PEG_GOAL = (0.0, -1.0)           # ... and a point on its goal edge
# Small planner sizes so that thousands of fuzzed requests stay within CI time.
FAST_PLANNER = {"peg_in_hole.n_samples": 200, "peg_in_hole.n_grid": 16, "peg_in_hole.max_steps": 3,
                "peg_in_hole.executed_samples": 200,
                "velocity_profile.resolution": 0.005, "velocity_profile.map_columns": 20,
                "velocity_profile.map_rows": 10}


def valid_message(topic: str, type_name: str) -> Callable[[random.Random], Any] | None:
    """A factory of valid messages for a topic of the project (None: the type's default message)."""
    cls = message_class(type_name)
    short = type_name.rsplit("/", 1)[-1]

    def twist(rng: random.Random) -> Any:
        msg = cls()
        msg.header.frame_id = "base_link"
        msg.twist.linear.x, msg.twist.linear.y, msg.twist.linear.z = (rng.uniform(-0.05, 0.05) for _ in range(3))
        return msg

    def trajectory(rng: random.Random) -> Any:
        from trajectory_msgs.msg import JointTrajectoryPoint

        msg = cls()
        msg.joint_names = list(JOINT_NAMES)
        for k in range(rng.randint(1, 3)):
            pt = JointTrajectoryPoint()
            pt.positions = [q + rng.uniform(-0.05, 0.05) for q in HOME]
            pt.time_from_start.sec = k + 1
            msg.points.append(pt)
        return msg

    def pose_cov(rng: random.Random) -> Any:
        msg = cls()
        msg.header.frame_id = "base_link" if "belief" not in topic else "map"
        p = msg.pose.pose.position
        if "belief" in topic:
            p.x, p.y = PEG_START[0] + rng.uniform(-0.1, 0.1), PEG_START[1] + rng.uniform(-0.1, 0.1)
            cov = [0.0] * 36
            cov[0] = cov[7] = 0.01
            msg.pose.covariance = cov
        else:
            p.x, p.y, p.z = 0.6 + rng.uniform(-0.01, 0.01), -0.15, 0.5
        msg.pose.pose.orientation.w = 1.0
        return msg

    def estimate(rng: random.Random) -> Any:
        return _estimate(repr(rng.uniform(1e-4, 1e-3)), repr(rng.uniform(1e-4, 3e-3)))

    def joint_state(rng: random.Random) -> Any:
        msg = cls()
        msg.name = list(JOINT_NAMES)
        msg.position = list(HOME)
        return msg

    table = {"TwistStamped": twist, "JointTrajectory": trajectory, "PoseWithCovarianceStamped": pose_cov,
             "DiagnosticArray": estimate, "JointState": joint_state}
    return table.get(short)


@dataclass
class Probe:
    """One kind of bad input that the node must reject with a logged reason (regex)."""

    kind: str
    topic: str
    build: Callable[[], Any]
    reason: str


def _twist(**values: Any) -> Any:
    from geometry_msgs.msg import TwistStamped

    msg = TwistStamped()
    msg.header.frame_id = values.pop("frame", "base_link")
    for key, value in values.items():
        part, axis = key.split("_")
        setattr(getattr(msg.twist, part), axis, value)
    return msg


def _traj(names: Sequence[str] = JOINT_NAMES, points: Sequence[Sequence[float]] | None = None,
          velocities: Sequence[float] = ()) -> Any:
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    msg = JointTrajectory()
    msg.joint_names = list(names)
    for k, positions in enumerate([list(HOME)] if points is None else points):
        pt = JointTrajectoryPoint(positions=list(positions), velocities=list(velocities))
        pt.time_from_start.sec = k + 1
        msg.points.append(pt)
    return msg


def _pose(x: float, frame: str = "base_link") -> Any:
    from geometry_msgs.msg import PoseWithCovarianceStamped

    msg = PoseWithCovarianceStamped()
    msg.header.frame_id = frame
    msg.pose.pose.position.x = x
    msg.pose.pose.orientation.w = 1.0
    return msg


def _estimate(sigma_c: str | None, sigma_m: str | None) -> Any:
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

    values = [KeyValue(key=k, value=v) for k, v in (("sigma_c", sigma_c), ("sigma_m", sigma_m)) if v is not None]
    values.append(KeyValue(key="method", value="ml"))
    return DiagnosticArray(status=[DiagnosticStatus(name="uncertainty_estimator: control uncertainty",
                                                    values=values)])


def probes(node: str) -> list[Probe]:
    """The kinds of bad input each node must reject with a reason in its log."""
    nan, inf = math.nan, math.inf
    if node == "puma_sim":
        return [
            Probe("nan", "/cmd_vel", lambda: _twist(linear_x=nan), r"rejected cmd_vel.*non-finite"),
            Probe("inf", "/cmd_vel", lambda: _twist(angular_z=-inf), r"rejected cmd_vel.*non-finite"),
            Probe("wrong_frame_id", "/cmd_vel", lambda: _twist(linear_x=0.01, frame="world"),
                  r"rejected cmd_vel.*frame_id"),
            Probe("huge", "/cmd_vel", lambda: _twist(linear_x=1e12), r"clamped"),
            Probe("unknown_joint_name", "/joint_trajectory", lambda: _traj(names=("joint_7",) + JOINT_NAMES[1:]),
                  r"rejected joint_trajectory.*unknown joint"),
            Probe("empty_array", "/joint_trajectory", lambda: _traj(names=()), r"rejected joint_trajectory.*no joint"),
            Probe("empty_points", "/joint_trajectory", lambda: _traj(points=[]), r"rejected joint_trajectory.*no points"),
            Probe("mismatched_array", "/joint_trajectory", lambda: _traj(points=[HOME[:4]]),
                  r"rejected joint_trajectory.*positions for"),
            Probe("mismatched_velocities", "/joint_trajectory", lambda: _traj(velocities=(0.0, 0.0)),
                  r"rejected joint_trajectory.*velocities for"),
            Probe("nan_position", "/joint_trajectory", lambda: _traj(points=[(nan,) + HOME[1:]]),
                  r"rejected joint_trajectory.*finite"),
            Probe("huge_position", "/joint_trajectory", lambda: _traj(points=[(1e9,) + HOME[1:]]),
                  r"rejected joint_trajectory.*limits"),
        ]
    if node == "uncertainty_estimator":
        return [
            Probe("nan", "/tool_pose", lambda: _pose(nan), r"ignored a pose"),
            Probe("inf", "/cmd_vel", lambda: _twist(linear_x=inf), r"ignored a command"),
            Probe("wrong_frame_id", "/tool_pose", lambda: _pose(0.6, frame="world"), r"ignored a pose.*frame"),
            Probe("wrong_frame_id", "/cmd_vel", lambda: _twist(linear_x=0.01, frame="world"),
                  r"ignored a command.*frame"),
        ]
    if node == "planner":
        return [
            Probe("missing_keys", "/uncertainty/estimate", lambda: _estimate(None, "0.001"), r"without finite"),
            Probe("nan", "/uncertainty/estimate", lambda: _estimate("nan", "0.001"), r"without finite"),
            Probe("not_a_number", "/uncertainty/estimate", lambda: _estimate("abc", "0.001"), r"without finite"),
            Probe("negative", "/uncertainty/estimate", lambda: _estimate("-1.0", "0.001"), r"update_sigmas"),
            Probe("nan", "/peg_in_hole/belief", lambda: _pose(nan, frame="map"), r"belief ignored"),
        ]
    return []


def joint_limits() -> tuple[list[float], list[float]]:
    from puma_uncertainty.robot import puma560

    return puma560.Q_LOWER.tolist(), puma560.Q_UPPER.tolist()


def joints_within_limits(msgs: Iterable[Any], tol: float = 1e-3) -> list[str]:
    """Problems of JointState messages: non-finite or outside the PUMA-560 limits."""
    lower, upper = joint_limits()
    bad = []
    for msg in msgs:
        for name, q in zip(msg.name, msg.position):
            i = JOINT_NAMES.index(name) if name in JOINT_NAMES else -1
            if not math.isfinite(q) or (i >= 0 and not lower[i] - tol <= q <= upper[i] + tol):
                bad.append(f"{name}={q!r}")
        if len(bad) > 10:
            break
    return bad


def peg_request() -> Any:
    from nav_msgs.srv import GetPlan

    req = GetPlan.Request()
    req.start.header.frame_id = "map"
    req.start.pose.position.x, req.start.pose.position.y = PEG_START
    req.start.pose.orientation.w = 1.0
    req.goal.header.frame_id = "map"
    req.goal.pose.position.x, req.goal.pose.position.y = PEG_GOAL
    req.goal.pose.orientation.w = 1.0
    return req


def velocity_request() -> Any:
    from nav_msgs.srv import GetPlan

    req = GetPlan.Request()
    for pose, z in ((req.start, 0.6), (req.goal, 0.45)):
        pose.header.frame_id = "base_link"
        pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = 0.6, -0.15, z
        pose.pose.orientation.y = 1.0
    return req


def valid_request(service_type: str, service: str) -> Callable[[random.Random], Any] | None:
    if service.endswith("plan_peg_in_hole"):
        return lambda rng: peg_request()
    if service.endswith("plan_velocity_profile"):
        return lambda rng: velocity_request()
    return None


def estimator_streams(seed: int = 7, t0: float = 0.0) -> tuple:
    """Valid commands and poses (the control experiment at core level, 16 lines) for a real fit."""
    import numpy as np

    from puma_uncertainty.protocols.control import ControlUncertaintyProtocol, simulate

    feed = ControlUncertaintyProtocol(n_runs=1, places=(("middle", (0.60, -0.15005, 0.50)),))
    ex = simulate(feed, 2.54e-4, 1.4e-3, np.random.default_rng(seed), rate=25.0, lines=feed.lines(with_ik=False))
    return ex.command_times + t0, ex.command_velocities, ex.pose_times + t0, ex.pose_positions


def estimator_counts(h: RosSession, node: str = "uncertainty_estimator", timeout: float = 10.0) -> dict[str, int]:
    """The sample counts on the estimator's latched ~/status (zeros before it has published any)."""
    from puma_uncertainty.ros.status import status_counts

    return {"n_commands": 0, "n_poses": 0, "n_invalid": 0,
            **status_counts(h.latest(f"/{node}/status", "diagnostic_msgs/msg/DiagnosticArray", timeout))}


def feed_estimator(h: RosSession, streams: tuple, node: str = "uncertainty_estimator") -> None:
    """Publish valid commands then poses (paced by the acknowledgements) to the estimator, and wait
    until its ~/status counts them all."""
    from geometry_msgs.msg import PoseWithCovarianceStamped, TwistStamped

    from puma_uncertainty.ros.conversions import array_to_point, array_to_vector3, to_time
    from puma_uncertainty.ros.status import status_counts

    ct, cv, pt, pp = streams
    before = estimator_counts(h, node, timeout=1.0)
    cmd = h.publisher_for("/cmd_vel", "geometry_msgs/msg/TwistStamped", node)
    pose = h.publisher_for("/tool_pose", "geometry_msgs/msg/PoseWithCovarianceStamped", node)
    status = Collector(h, {f"/{node}/status": "diagnostic_msgs/msg/DiagnosticArray"})
    try:
        RosSession.wait_matched(cmd)
        RosSession.wait_matched(pose)

        def commands() -> Iterator[Any]:
            for t, v in zip(ct, cv):
                msg = TwistStamped()
                msg.header.stamp = to_time(float(t))
                msg.header.frame_id = "base_link"
                msg.twist.linear = array_to_vector3(v)
                yield msg

        def poses() -> Iterator[Any]:
            for t, p in zip(pt, pp):
                msg = PoseWithCovarianceStamped()
                msg.header.stamp = to_time(float(t))
                msg.header.frame_id = "base_link"
                msg.pose.pose.position = array_to_point(p)
                msg.pose.pose.orientation.w = 1.0
                yield msg

        publish_paced(cmd, commands())
        publish_paced(pose, poses())

        def taken() -> bool:
            seen = status.since(f"/{node}/status")
            counts = status_counts(seen[-1]) if seen else {}
            return (counts.get("n_commands", 0) >= before["n_commands"] + len(ct)
                    and counts.get("n_poses", 0) + counts.get("n_invalid", 0)
                    >= before["n_poses"] + before["n_invalid"] + len(pt))
        wait_until(taken, 60.0, f"{node}'s ~/status counting the {len(ct)} commands and {len(pt)} poses fed")
    finally:
        status.close()
        h.node.destroy_publisher(cmd)
        h.node.destroy_publisher(pose)


def sim_moves(h: RosSession, timeout: float = 30.0) -> None:
    """Assert that a valid cmd_vel (0.05 m/s along x, held for puma_sim's cmd_vel_timeout, 0.5 s of
    sim time by default) moves puma_sim's tool along x, with the joint_states finite and within the
    limits."""
    got = Collector(h, {"/ground_truth/tool_pose": "geometry_msgs/msg/PoseStamped",
                        "/joint_states": "sensor_msgs/msg/JointState"})
    pub = h.node.create_publisher(message_class("geometry_msgs/msg/TwistStamped"), "/cmd_vel", 10)
    try:
        wait_until(lambda: got.count("/ground_truth/tool_pose"), timeout, "ground_truth/tool_pose")
        RosSession.wait_matched(pub)
        x0 = got.since("/ground_truth/tool_pose")[-1].pose.position

        def moved() -> float:
            return got.since("/ground_truth/tool_pose")[-1].pose.position.x - x0.x
        pub.publish(_twist(linear_x=0.05))
        try:
            wait_until(lambda: moved() > 0.01, timeout, "the tool moving")
        except AssertionError:
            raise AssertionError(f"a valid cmd_vel of 0.05 m/s along x moved the tool by {moved()!r} m only") from None
        pub.publish(_twist())
        x1 = got.since("/ground_truth/tool_pose")[-1].pose.position
        assert abs(x1.y - x0.y) < 0.5 * moved() and abs(x1.z - x0.z) < 0.5 * moved(), "moved in the wrong direction"
        js = got.since("/joint_states")
        assert js, "no joint_states"
        problems = joints_within_limits(js)
        assert not problems, f"joint_states outside the limits or not finite: {problems}"
    finally:
        got.close()
        h.node.destroy_publisher(pub)


def normal_request(h: RosSession, node: str) -> None:
    """Assert that ``node`` answers its normal request correctly (issue 9's list); the recorder's:
    a new topic recorded (its ~/status counts what is in the bag)."""
    from std_srvs.srv import Trigger

    if node == "puma_sim":
        res = h.call(Trigger, "/puma_sim/reset", timeout=30.0)
        assert res is not None and res.success, f"~/reset: {res}"
        sim_moves(h)
    elif node == "uncertainty_estimator":
        res = h.call(Trigger, "/uncertainty_estimator/fit", timeout=60.0)
        assert res is not None, "~/fit did not answer"
        res = h.call(Trigger, "/uncertainty_estimator/reset", timeout=30.0)
        assert res is not None and res.success, f"~/reset: {res}"
        # emptied (its ~/status follows within a status period): then the counts are the feed's
        wait_until(lambda: not any(estimator_counts(h, timeout=1.0).values()), 30.0, "the estimator's reset counts")
        feed_estimator(h, estimator_streams())
        res = h.call(Trigger, "/uncertainty_estimator/fit", timeout=60.0)
        assert res is not None and res.success, f"~/fit on valid data: {res}"
        msg = h.latest("/uncertainty/estimate", "diagnostic_msgs/msg/DiagnosticArray")
        assert msg is not None, "no uncertainty/estimate after a successful fit"
        bad = non_finite_leaves(msg)
        assert not bad, f"NaN in uncertainty/estimate: {bad[:10]}"
    elif node == "planner":
        from nav_msgs.srv import GetPlan

        res = h.call(GetPlan, "/planner/plan_velocity_profile", velocity_request(), timeout=60.0)
        assert res is not None and len(res.plan.poses) > 0, "plan_velocity_profile: no plan for a valid request"
        assert not [p for p in res.plan.poses if non_finite_leaves(p)], "non-finite velocity profile"
        res = h.call(GetPlan, "/planner/plan_peg_in_hole", peg_request(), timeout=60.0)
        assert res is not None and len(res.plan.poses) > 0, "plan_peg_in_hole: no plan for a valid request"
        assert not [p for p in res.plan.poses if non_finite_leaves(p)], "non-finite peg-in-hole plan"
    elif node == "recorder":
        recorded_heartbeats(h)


_HEARTBEATS = itertools.count()


def recorded_heartbeats(h: RosSession, n: int = 20) -> None:
    """Assert that the recorder (all-topics mode) takes up a new topic (one of its own per call) and
    records ``n`` messages of it: its ~/status counts what is in the bag."""
    from puma_uncertainty.ros.status import status_counts

    topic = f"/robustness/heartbeat_{next(_HEARTBEATS)}"
    string = message_class("std_msgs/msg/String")
    pub = h.node.create_publisher(string, topic, 10)
    status = Collector(h, {"/recorder/status": "diagnostic_msgs/msg/DiagnosticArray"})
    try:
        def recorded() -> int:
            seen = status.since("/recorder/status")
            return status_counts(seen[-1]).get(topic, 0) if seen else 0
        wait_until(lambda: pub.get_subscription_count(), 30.0, f"the recorder subscribing to {topic}")
        for i in range(n):
            pub.publish(string(data=f"beat {i}"))
        try:
            wait_until(lambda: recorded() >= n, 30.0, f"{n} {topic} in the recorder's ~/status")
        except AssertionError:
            raise AssertionError(f"the recorder recorded {recorded()} of {n} messages on {topic}") from None
    finally:
        status.close()
        h.node.destroy_publisher(pub)


def non_finite_published(collector: Collector) -> dict[str, list[str]]:
    """topic -> the non-finite fields of what ``collector`` received there (the first 20)."""
    out: dict[str, list[str]] = {}
    for topic in collector.messages:
        bad: list[str] = []
        for msg in collector.since(topic):
            bad += non_finite_leaves(msg)
            if len(bad) > 20:
                break
        if bad:
            out[topic] = bad[:20]
    return out
