"""The numbers the estimator takes, read from the messages a robot records (ROS-free).

Works on any message object with the standard field names: rclpy's generated classes (the live
node) and rosbags' decoded ones (the offline path) alike, so both read the same numbers.

Commands: ``geometry_msgs/TwistStamped`` (the stamp is when it takes effect; a zero stamp means
"now", the receive or record time) or ``geometry_msgs/Twist`` (no stamp: the receive or record time).
Measured tool positions: ``PoseWithCovarianceStamped``, ``PoseStamped``, ``nav_msgs/Odometry`` (the
header stamp, the position as it is), a parent -> child transform of ``tf2_msgs/TFMessage``
(:class:`TransformChain`: static transforms composed on either side), or ``sensor_msgs/JointState``
(:class:`JointForwardKinematics`: the tool link's position by the project's kinematics).
"""
from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import numpy as np

from puma_uncertainty.robot.arm_kinematics import ArmKinematics
from puma_uncertainty.robot.arms import resolve_arm

TWIST_STAMPED, TWIST = "geometry_msgs/msg/TwistStamped", "geometry_msgs/msg/Twist"
POSE_COV, POSE = "geometry_msgs/msg/PoseWithCovarianceStamped", "geometry_msgs/msg/PoseStamped"
ODOMETRY, TF, JOINT_STATE = "nav_msgs/msg/Odometry", "tf2_msgs/msg/TFMessage", "sensor_msgs/msg/JointState"
COMMAND_TYPES = (TWIST_STAMPED, TWIST)
POSE_TYPES = (POSE_COV, POSE, ODOMETRY)
"""Poses read directly, preferred to the derived kinds below when topics are found by type."""
DERIVED_POSE_TYPES = (TF, JOINT_STATE)
TF_STATIC_TOPIC = "/tf_static"


def stamp_to_seconds(stamp) -> float:
    """A message's ``builtin_interfaces/Time`` in seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


def command_numbers(msg, t_ns: int) -> tuple[float, tuple[float, float, float]]:
    """(t, linear velocity) of a TwistStamped or Twist; ``t_ns`` the receive/record time [ns]."""
    header = getattr(msg, "header", None)
    v = msg.twist.linear if header is not None else msg.linear
    t = stamp_to_seconds(header.stamp) if header is not None else 0.0
    return (t if t != 0.0 else t_ns * 1e-9), (v.x, v.y, v.z)


def pose_numbers(msg, t_ns: int) -> tuple[float, tuple[float, float, float]]:  # noqa: ARG001
    """(t, position) of a PoseWithCovarianceStamped, PoseStamped or Odometry.

    The stamp is the measurement time, taken as it is: zero is simulation time 0, not "now".
    """
    pose = msg.pose.pose if hasattr(msg.pose, "pose") else msg.pose
    p = pose.position
    return stamp_to_seconds(msg.header.stamp), (p.x, p.y, p.z)


def frame_of(msg) -> str:
    """The message's frame_id without a leading '/' ('' for a Twist, which has none)."""
    header = getattr(msg, "header", None)
    return header.frame_id.lstrip("/") if header is not None else ""


def _rotation(q) -> np.ndarray:
    x, y, z, w = q.x, q.y, q.z, q.w
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if not n > 0:
        raise ValueError(f"quaternion {(x, y, z, w)!r}: must be non-zero and finite")
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _matrix(transform) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = _rotation(transform.rotation)
    tr = transform.translation
    t[:3, 3] = (tr.x, tr.y, tr.z)
    return t


class TransformChain:
    """Positions of ``tool_frame`` in ``frame`` from /tf, with /tf_static composed in.

    One transform of /tf (parent -> child) is the moving one; static transforms may link ``frame``
    down to its parent and its child down to ``tool_frame``.  Feed the static messages with
    :meth:`add_static` (before the dynamic ones they compose with; a dynamic transform no chain
    reaches is skipped and counted in :attr:`n_unlinked`).
    """

    def __init__(self, frame: str, tool_frame: str) -> None:
        if not frame or not tool_frame:
            raise ValueError(f"frame={frame!r}, tool_frame={tool_frame!r}: both must be named for /tf")
        self.frame, self.tool_frame = frame.lstrip("/"), tool_frame.lstrip("/")
        self._static: dict[str, tuple[str, np.ndarray]] = {}   # child -> (parent, parent_T_child)
        self._links: dict[tuple[str, str], tuple[np.ndarray, np.ndarray] | None] = {}
        self.n_unlinked = 0

    def add_static(self, msg) -> None:
        for ts in msg.transforms:
            self._static[ts.child_frame_id.lstrip("/")] = (ts.header.frame_id.lstrip("/"), _matrix(ts.transform))
        self._links.clear()

    def _static_path(self, ancestor: str, descendant: str) -> np.ndarray | None:
        """ancestor_T_descendant through static transforms only (identity when they are the same)."""
        t, frame, seen = np.eye(4), descendant, set()
        while frame != ancestor:
            if frame not in self._static or frame in seen:
                return None
            seen.add(frame)
            parent, parent_t = self._static[frame]
            t, frame = parent_t @ t, parent
        return t

    def _link(self, parent: str, child: str) -> tuple[np.ndarray, np.ndarray] | None:
        key = (parent, child)
        if key not in self._links:
            above, below = self._static_path(self.frame, parent), self._static_path(child, self.tool_frame)
            self._links[key] = None if above is None or below is None else (above, below)
        return self._links[key]

    def positions(self, msg) -> list[tuple[float, tuple[float, float, float]]]:
        """(stamp, tool position in ``frame``) of each transform of ``msg`` on the chain."""
        out = []
        for ts in msg.transforms:
            link = self._link(ts.header.frame_id.lstrip("/"), ts.child_frame_id.lstrip("/"))
            if link is None:
                self.n_unlinked += 1
                continue
            above, below = link
            p = above @ (_matrix(ts.transform) @ below[:, 3])
            out.append((stamp_to_seconds(ts.header.stamp), (float(p[0]), float(p[1]), float(p[2]))))
        return out


class JointForwardKinematics:
    """Tool-link positions from ``sensor_msgs/JointState`` by the project's kinematics.

    ``urdf``: a URDF path or a known arm name (``robot.arms.resolve_arm``); ``tool_link``: the link
    whose origin is measured; the frame is the arm's base link.  A message without every joint of
    the chain is skipped and counted in :attr:`n_incomplete`.
    """

    def __init__(self, urdf: str, tool_link: str = "tool0", base_link: str | None = None) -> None:
        self.spec = resolve_arm(str(urdf), base_link=base_link or None, tool_link=tool_link)
        self._kinematics = ArmKinematics(self.spec)
        self._order: dict[tuple[str, ...], list[int] | None] = {}
        self.n_incomplete = 0

    @property
    def frame(self) -> str:
        return self.spec.base_link

    def _indices(self, names: Sequence[str]) -> list[int] | None:
        key = tuple(names)
        if key not in self._order:
            where = {n: i for i, n in enumerate(key)}
            self._order[key] = ([where[n] for n in self.spec.joint_names]
                                if all(n in where for n in self.spec.joint_names) else None)
        return self._order[key]

    def position(self, msg) -> tuple[float, tuple[float, float, float]] | None:
        index = self._indices(list(msg.name))
        if index is None or len(msg.position) < len(msg.name):
            self.n_incomplete += 1
            return None
        q = [float(msg.position[i]) for i in index]
        p = self._kinematics.fk(q)[:3, 3]
        return stamp_to_seconds(msg.header.stamp), (float(p[0]), float(p[1]), float(p[2]))

    def close(self) -> None:
        self._kinematics.close()


class PoseReader:
    """Measured tool positions from messages of one ``pose_type`` (module docstring), for a bag or a node.

    ``frame``: the root of the /tf chain (default base_link), the arm's base for JointState (default
    the URDF's); ``tool_frame``: the tool frame or link; ``urdf``: for JointState.
    """

    def __init__(self, pose_type: str, frame: str = "", tool_frame: str = "tool0", urdf: str = "") -> None:
        if pose_type not in POSE_TYPES + DERIVED_POSE_TYPES:
            raise ValueError(f"pose type {pose_type!r}: expected one of {', '.join(POSE_TYPES + DERIVED_POSE_TYPES)}")
        self.pose_type = pose_type
        self.chain = TransformChain(frame or "base_link", tool_frame) if pose_type == TF else None
        if pose_type == JOINT_STATE and not urdf:
            raise ValueError("poses of type sensor_msgs/msg/JointState need a urdf (and the tool link)")
        self.joints = JointForwardKinematics(urdf, tool_frame, frame or None) if pose_type == JOINT_STATE else None
        self.frame = (self.chain.frame if self.chain else self.joints.frame if self.joints else frame.lstrip("/"))

    @property
    def derived(self) -> bool:
        """The frame is the chain's root, not the messages' frame_id."""
        return self.pose_type in DERIVED_POSE_TYPES

    def add_static(self, msg) -> None:
        if self.chain is not None:
            self.chain.add_static(msg)

    def rows(self, msg, t_ns: int) -> list[tuple[float, tuple[float, float, float]]]:
        if self.chain is not None:
            return self.chain.positions(msg)
        if self.joints is not None:
            row = self.joints.position(msg)
            return [] if row is None else [row]
        return [pose_numbers(msg, t_ns)]

    def skipped(self) -> dict[str, int]:
        """Messages (transforms) left out, by reason."""
        if self.chain is not None and self.chain.n_unlinked:
            return {f"/tf transforms off the chain {self.chain.frame} -> {self.chain.tool_frame}": self.chain.n_unlinked}
        if self.joints is not None and self.joints.n_incomplete:
            return {"joint states without every joint of the chain": self.joints.n_incomplete}
        return {}

    def close(self) -> None:
        if self.joints is not None:
            self.joints.close()


def choose_topic(role: str, table: dict[str, tuple[str, int]], tiers: Iterable[Sequence[str]],
                 where: str) -> str:
    """The one topic of ``table`` ({topic: (type, count)}) with messages of the first tier of types present.

    No candidate, or several in that tier: ``ValueError`` naming the types looked for and what
    the bag has (one line).
    """
    tiers = [tuple(t) for t in tiers]
    for types in tiers:
        found = sorted(t for t, (kind, n) in table.items() if kind in types and n > 0 and t != TF_STATIC_TOPIC)
        if len(found) == 1:
            return found[0]
        if len(found) > 1:
            listed = ", ".join(f"{t} ({table[t][0]})" for t in found)
            raise ValueError(f"{role}: several candidates in {where}: {listed}; name one")
    looked = ", ".join(t for types in tiers for t in types)
    have = ", ".join(f"{t} ({kind}{'' if n else ', no messages'})" for t, (kind, n) in sorted(table.items()))
    raise ValueError(f"{role}: no topic with messages of type {looked} in {where} (it has: {have or 'no topics'})")
