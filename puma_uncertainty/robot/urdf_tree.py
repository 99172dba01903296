"""The joint transforms of a URDF, vectorised over batches of joint positions (ROS-free).

What robot_state_publisher computes from a URDF and joint states: for every joint, the pose of its
child link in its parent link's frame.  A fixed joint's is its ``<origin>``; a moving joint's is
the origin followed by the motion along its axis::

    revolute / continuous:  t = xyz,                 q = q_origin * (axis sin(theta/2), cos(theta/2))
    prismatic:              t = xyz + R_origin axis theta,   q = q_origin

The rotation is linear in (sin(theta/2), cos(theta/2)), so a batch of N states costs two
trigonometric calls and a few multiply-adds over an (N, joints) array.  A ``<mimic>`` joint follows
``multiplier * theta_master + offset``.  Composed from the root, these give every link's pose
(the URDF's forward kinematics).

Quaternions are (x, y, z, w), lengths in metres, angles in radians.  A URDF ``rpy`` is roll, pitch,
yaw about the fixed x, y, z axes: R = Rz(yaw) Ry(pitch) Rx(roll).  Joint types other than fixed,
revolute, continuous and prismatic (floating, planar) are refused, as is anything that is not one
tree of links; the ``ValueError`` names what is wrong.
"""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["MOVING_TYPES", "UrdfJoint", "UrdfTree", "quaternion_multiply"]

Array = NDArray[np.float64]

MOVING_TYPES = ("revolute", "continuous", "prismatic")
_TYPES = ("fixed",) + MOVING_TYPES


def quaternion_multiply(p: ArrayLike, q: ArrayLike) -> Array:
    """The Hamilton product p q of (x, y, z, w) quaternions (broadcast over leading axes)."""
    p, q = np.asarray(p, dtype=float), np.asarray(q, dtype=float)
    pv, pw, qv, qw = p[..., :3], p[..., 3:], q[..., :3], q[..., 3:]
    return np.concatenate([pw * qv + qw * pv + np.cross(pv, qv),
                           pw * qw - np.sum(pv * qv, axis=-1, keepdims=True)], axis=-1)


def _rpy_quaternion(roll: float, pitch: float, yaw: float) -> Array:
    """(x, y, z, w) of Rz(yaw) Ry(pitch) Rx(roll)."""
    def about(axis: int, angle: float) -> Array:
        q = np.zeros(4)
        q[axis], q[3] = math.sin(angle / 2), math.cos(angle / 2)
        return q

    return quaternion_multiply(quaternion_multiply(about(2, yaw), about(1, pitch)), about(0, roll))


def _rotation_matrix(q: Array) -> Array:
    """3x3 rotation of a unit quaternion (x, y, z, w), over leading axes."""
    x, y, z, w = (q[..., i] for i in range(4))
    out = np.empty(q.shape[:-1] + (3, 3))
    out[..., 0, 0], out[..., 0, 1], out[..., 0, 2] = 1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)
    out[..., 1, 0], out[..., 1, 1], out[..., 1, 2] = 2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)
    out[..., 2, 0], out[..., 2, 1], out[..., 2, 2] = 2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)
    return out


@dataclass(frozen=True)
class UrdfJoint:
    """One joint: its child's pose in its parent's frame is ``origin`` then the motion along ``axis``."""

    name: str
    kind: str
    """fixed, revolute, continuous or prismatic"""
    parent: str
    child: str
    xyz: tuple[float, float, float]
    quaternion: tuple[float, float, float, float]
    """of the origin's rpy, (x, y, z, w)"""
    axis: tuple[float, float, float]
    """unit vector in the joint frame"""
    mimic: tuple[str, float, float] | None = None
    """(master joint, multiplier, offset) of a ``<mimic>`` joint"""


def _numbers(element: ET.Element | None, attribute: str, default: str, where: str) -> tuple[float, ...]:
    text = default if element is None else element.get(attribute, default)
    try:
        values = tuple(float(v) for v in text.split())
    except ValueError:
        raise ValueError(f"{where}: {attribute}={text!r} is not 3 numbers") from None
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise ValueError(f"{where}: {attribute}={text!r} is not 3 finite numbers")
    return values


def _joint(element: ET.Element, links: set[str]) -> UrdfJoint:
    name = element.get("name") or ""
    where = f"joint {name!r}"
    kind = element.get("type", "")
    if kind not in _TYPES:
        raise ValueError(f"{where}: type {kind!r} is not supported ({', '.join(_TYPES)})")
    ends = []
    for tag in ("parent", "child"):
        node = element.find(tag)
        link = None if node is None else node.get("link")
        if link not in links:
            raise ValueError(f"{where}: {tag} link {link!r} is not a link of the URDF")
        ends.append(link)
    origin = element.find("origin")
    xyz = _numbers(origin, "xyz", "0 0 0", where)
    rpy = _numbers(origin, "rpy", "0 0 0", where)
    axis = np.array(_numbers(element.find("axis"), "xyz", "1 0 0", where))
    norm = float(np.linalg.norm(axis))
    if kind != "fixed" and not norm > 0:
        raise ValueError(f"{where}: axis of zero length")
    mimic = None
    node = element.find("mimic")
    if node is not None and kind != "fixed":
        try:
            mimic = (node.get("joint") or "", float(node.get("multiplier", "1")), float(node.get("offset", "0")))
        except ValueError:
            mimic = None
        if mimic is None or not all(math.isfinite(v) for v in mimic[1:]):
            raise ValueError(f"{where}: mimic multiplier or offset is not a finite number")
    return UrdfJoint(name, kind, ends[0], ends[1], xyz, tuple(_rpy_quaternion(*rpy)),  # type: ignore[arg-type]
                     tuple(axis / norm) if norm > 0 else (1.0, 0.0, 0.0), mimic)  # type: ignore[arg-type]


class UrdfTree:
    """The links and joints of one URDF (``from_text``) and their transforms for joint positions.

    ``actuated`` names the joints whose positions a joint state must give (the moving joints that
    do not mimic another), in the order :meth:`moving_transforms` takes them; ``moving`` and
    ``fixed`` list the joints whose transforms :meth:`moving_transforms` and
    :meth:`static_transforms` return, in document order.
    """

    def __init__(self, links: tuple[str, ...], joints: tuple[UrdfJoint, ...]) -> None:
        self.links = links
        self.joints = joints
        parents: dict[str, UrdfJoint] = {}
        for joint in joints:
            if joint.child in parents:
                raise ValueError(f"link {joint.child!r} has two parent joints: {parents[joint.child].name!r}, "
                                 f"{joint.name!r}")
            parents[joint.child] = joint
        roots = [link for link in links if link not in parents]
        if len(roots) != 1:
            raise ValueError(f"the URDF's links form {len(roots)} trees (roots: {', '.join(roots) or 'none'}), not one")
        self.root = roots[0]
        for link in links:  # a cycle of joints leaves its links unreachable from the root
            for _ in joints:
                if link == self.root:
                    break
                link = parents[link].parent
            if link != self.root:
                raise ValueError(f"the URDF's joints form a cycle through link {link!r}")
        self.fixed = tuple(j for j in joints if j.kind == "fixed")
        self.moving = tuple(j for j in joints if j.kind != "fixed")
        self.actuated = tuple(j.name for j in self.moving if j.mimic is None)
        self._init_coefficients()

    @classmethod
    def from_text(cls, text: str) -> UrdfTree:
        """Parse URDF XML text (``ValueError`` naming what is wrong)."""
        try:
            root = ET.fromstring(text)
        except ET.ParseError as error:
            raise ValueError(f"the URDF is not XML: {error}") from None
        if root.tag != "robot":
            raise ValueError(f"the URDF's root element is <{root.tag}>, not <robot>")
        names = [e.get("name") or "" for e in root.findall("link")]
        twice = sorted({n for n in names if names.count(n) > 1})
        if twice or "" in names:
            raise ValueError(f"the URDF's link names are not unique and non-empty: {twice or ['']}")
        joints = tuple(_joint(e, set(names)) for e in root.findall("joint"))
        joint_names = [j.name for j in joints]
        twice = sorted({n for n in joint_names if joint_names.count(n) > 1})
        if twice or "" in joint_names:
            raise ValueError(f"the URDF's joint names are not unique and non-empty: {twice or ['']}")
        return cls(tuple(names), joints)

    # -- coefficients: each moving joint's transform is affine in (sin, cos) or theta ----------
    def _init_coefficients(self) -> None:
        by_name = {j.name: j for j in self.moving}
        column = {name: i for i, name in enumerate(self.actuated)}
        source, scale, offset = [], [], []
        for joint in self.moving:
            name, multiplier, shift, seen = joint.name, 1.0, 0.0, set()
            while by_name[name].mimic is not None:
                master, m, o = by_name[name].mimic  # type: ignore[misc]
                if master not in by_name or master in seen:
                    raise ValueError(f"joint {joint.name!r} mimics {master!r}, which is not a moving joint "
                                     f"of the URDF (or mimics in a cycle)")
                seen.add(name)
                multiplier, shift, name = multiplier * m, shift * m + o, master
            source.append(column[name])
            scale.append(multiplier)
            offset.append(shift)
        self._source = np.array(source, dtype=np.intp)
        self._scale = np.array(scale)
        self._offset = np.array(offset)
        self._plain = len(self.moving) == len(self.actuated)  # no mimic joint: theta is q itself
        origin_q = np.array([j.quaternion for j in self.moving]).reshape(-1, 4)
        axes = np.array([j.axis for j in self.moving]).reshape(-1, 3)
        pure = np.concatenate([axes, np.zeros((len(axes), 1))], axis=1)
        prismatic = np.array([j.kind == "prismatic" for j in self.moving], dtype=bool)
        self._xyz = np.array([j.xyz for j in self.moving]).reshape(-1, 3)
        # rotation = A sin(theta/2) + B cos(theta/2); a prismatic joint's angle is 0: it keeps B
        self._angular = np.where(prismatic, 0.0, 0.5)
        self._sliding = bool(prismatic.any())
        self._a = quaternion_multiply(origin_q, pure)
        self._b = origin_q
        # translation = xyz + D theta; D = R_origin axis for a prismatic joint, else 0
        self._d = np.where(prismatic[:, None], np.einsum("jab,jb->ja", _rotation_matrix(origin_q), axes), 0.0)

    def moving_transforms(self, positions: ArrayLike) -> tuple[Array, Array]:
        """Translations (N, m, 3) and quaternions (N, m, 4) of the :attr:`moving` joints for joint
        positions (N, len(actuated)) in :attr:`actuated` order [rad or m]."""
        q = np.asarray(positions, dtype=float)
        if q.ndim != 2 or q.shape[1] != len(self.actuated):
            raise ValueError(f"positions of shape {q.shape}: expected (N, {len(self.actuated)}) for {self.actuated}")
        theta = q if self._plain else q[:, self._source] * self._scale + self._offset
        half = (theta * self._angular)[:, :, None]
        quaternions = np.sin(half) * self._a + np.cos(half) * self._b
        if not self._sliding:  # revolute joints only: the translations are the origins
            return np.broadcast_to(self._xyz, quaternions.shape[:2] + (3,)), quaternions
        return self._xyz + theta[:, :, None] * self._d, quaternions

    def static_transforms(self) -> tuple[Array, Array]:
        """Translations (k, 3) and quaternions (k, 4) of the :attr:`fixed` joints."""
        return (np.array([j.xyz for j in self.fixed]).reshape(-1, 3),
                np.array([j.quaternion for j in self.fixed]).reshape(-1, 4))
