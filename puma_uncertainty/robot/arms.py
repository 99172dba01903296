"""Which arm the simulation drives: the PUMA-560, an example-robot-data arm, or any URDF (ROS-free).

:func:`resolve_arm` turns the ``robot`` parameter into an :class:`ArmSpec`: a URDF that pybullet
loads as it is, plus the names and numbers everything downstream needs.  Every arm ends up with
the same four frames:

* the base link (the URDF root, mounted at the world origin; REP 103: z up);
* the flange (the arm's tool mounting face, z out of it);
* ``ft_sensor``: the wrist force/torque sensor's measuring frame, child of the fixed joint
  ``ft_sensor_joint`` on which pybullet's joint force/torque sensor is enabled: it measures
  what lies beyond it (the tool);
* ``tool0``: the tool tip, the point whose pose is ``tool_pose``.

The PUMA-560 (``urdf/puma560.urdf``) has them by construction.  For the example-robot-data arms
(``ur5``, ``ur10``, ``panda``) a processed copy of the package's URDF is written to a
cache directory: ``package://`` mesh URIs become absolute paths in the installed share directory,
whatever was mounted on the flange (the panda's hand and fingers) is removed, and the PUMA's
sensor and tool (:data:`puma560.FT_SENSOR`, :data:`puma560.TOOL`: an ATI-Gamma-sized disc, a
0.25 kg steel peg) are appended to the flange::

    flange --ft_sensor_mount_joint--> ft_sensor_body (sensor mass) --ft_sensor_joint-->
    ft_sensor (tool mass) --tool0_joint--> tool0

Frames chosen per arm (the flange's z axis points out of the mounting face):

* ``ur5``/``ur10``: ``*_joint_limited_robot.urdf`` (+-pi joint ranges, so IK restarts are
  meaningful); base ``base_link`` (the ``world`` root above it is dropped); the flange is UR's
  ROS-Industrial ``tool0`` (z out of the flange), renamed ``flange`` so that ``tool0`` names the
  tool tip as on every arm here.
* ``panda``: ``panda.urdf``; base ``panda_link0``; flange ``panda_link8`` (0.107 m beyond
  joint 7's frame, z out); ``panda_hand`` and its prismatic fingers are replaced by the tool.

The UR3 is left out on purpose: at any height its tool-down reach is too narrow (~0.34 m of
radius) for three distinct start positions with room for 0.14 m lines in 16 directions.

Pybullet loads the packages' collision meshes (``.stl``) fully; their visual ``.dae`` files only
matter for a GUI.

A filesystem path to a URDF works too: base, flange, tool link and sensor joint are taken from
the arguments, else discovered (the root link; links ``flange``/``tool0`` and joint
``ft_sensor_joint`` if present); without a sensor joint the standard sensor and tool are appended
to the flange as above.  Bad input raises ``ValueError``/``FileNotFoundError`` naming the problem.
"""
from __future__ import annotations

import hashlib
import importlib.metadata
import math
import os
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from puma_uncertainty.paths import urdf_file
from puma_uncertainty.robot.arm_kinematics import complete_spec
from puma_uncertainty.robot.arm_spec import ArmSpec
from puma_uncertainty.robot import puma560 as P

SENSOR_JOINT = "ft_sensor_joint"
SENSOR_LINK = "ft_sensor"
TOOL_LINK = "tool0"
SENSOR_BODY_LINK = "ft_sensor_body"
SENSOR_MOUNT_JOINT = "ft_sensor_mount_joint"
TOOL_JOINT = "tool0_joint"

MOVABLE = ("revolute", "continuous")
ERD_PACKAGE = "example-robot-data"


# --- The catalogue of named arms -----------------------------------------------------------------

@dataclass(frozen=True)
class _Known:
    urdf: str  # example-robot-data robots/ relative path ("" for the PUMA)
    base_link: str
    flange_link: str  # name in the processed URDF
    home: tuple[float, ...]
    starts: tuple[tuple[float, float, float], ...]
    tool_down: tuple[tuple[float, float, float], ...]  # tool0 rotation at home
    rename: tuple[tuple[str, str], ...] = ()  # original link name -> processed name


_H = math.pi / 2
_Q = math.pi / 4
_UR_HOME = (0.0, -_H, _H, -_H, -_H, 0.0)  # upper arm up, forearm forward, tool down
_C = math.sqrt(0.5)
_UR_DOWN = ((0.0, -1.0, 0.0), (-1.0, 0.0, 0.0), (0.0, 0.0, -1.0))
_PANDA_DOWN = ((_C, -_C, 0.0), (-_C, -_C, 0.0), (0.0, 0.0, -1.0))
# Start positions: computed by arm_kinematics.find_start_positions(kin) (plane of the home tool
# tip, along the home tip's azimuth, 0.14 m lines in 16 directions, 2 cm margin), rounded to mm;
# test_robot_arms.py verifies every one of them with IK.
KNOWN_ARMS: dict[str, _Known] = {
    "puma560": _Known(
        "", "base_link", "flange",
        P.HOME,  # qn with the wrist bent the other way: tool down
        ((0.499, -0.126, 0.468), (0.596, -0.150, 0.468), (0.693, -0.174, 0.468)), P.TOOL_DOWN,
    ),
    "ur5": _Known(
        "ur_description/urdf/ur5_joint_limited_robot.urdf", "base_link", "flange", _UR_HOME,
        ((0.272, 0.061, 0.299), (0.443, 0.099, 0.299), (0.614, 0.138, 0.299)), _UR_DOWN, rename=(("tool0", "flange"),),
    ),
    "ur10": _Known(
        "ur_description/urdf/ur10_joint_limited_robot.urdf", "base_link", "flange", _UR_HOME,
        ((0.318, 0.076, 0.514), (0.634, 0.151, 0.514), (0.951, 0.227, 0.514)), _UR_DOWN, rename=(("tool0", "flange"),),
    ),
    "panda": _Known(
        "panda_description/urdf/panda.urdf", "panda_link0", "panda_link8",
        (0.0, -_Q, 0.0, -3 * _Q, 0.0, _H, _Q),  # franka's "ready" pose: link8 z down
        ((0.167, 0.0, 0.457), (0.352, 0.0, 0.457), (0.537, 0.0, 0.457)), _PANDA_DOWN,
    ),
}


def known_robots() -> tuple[str, ...]:
    return tuple(KNOWN_ARMS)


# --- example-robot-data --------------------------------------------------------------------------

def example_robot_data_dir() -> Path:
    """share/example-robot-data of the installed cmeel package (holds ``robots/``).

    Found from the distribution's own file list (``importlib.metadata``), so it works for any
    site-packages layout; ``EXAMPLE_ROBOT_DATA_SHARE`` overrides it, ``AMENT_PREFIX_PATH`` is the
    fallback (a ROS install of the package).
    """
    override = os.environ.get("EXAMPLE_ROBOT_DATA_SHARE")
    candidates: list[Path] = [Path(override)] if override else []
    try:
        dist = importlib.metadata.distribution(ERD_PACKAGE)
        for f in dist.files or ():
            if f.name == "package.xml" and ERD_PACKAGE in f.parts:
                candidates.append(Path(str(dist.locate_file(f))).parent)
    except importlib.metadata.PackageNotFoundError:
        pass
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            candidates.append(Path(prefix) / "share" / ERD_PACKAGE)
    for c in candidates:
        if (c / "robots").is_dir():
            return c
    raise FileNotFoundError(
        f"the {ERD_PACKAGE} package is not installed (looked in {[str(c) for c in candidates]}); "
        f"pip install {ERD_PACKAGE} or set EXAMPLE_ROBOT_DATA_SHARE")


def _package_dir(pkg: str) -> Path:
    """Share directory of ROS package ``pkg`` for a ``package://`` URI."""
    if pkg == ERD_PACKAGE:
        return example_robot_data_dir()
    try:  # example-robot-data ships ur_description etc. under robots/
        sub = example_robot_data_dir() / "robots" / pkg
        if sub.is_dir():
            return sub
    except FileNotFoundError:
        pass
    try:  # the ament index (optional: robot/ is ROS-free)
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory(pkg))
    except Exception as exc:  # ImportError or PackageNotFoundError
        raise FileNotFoundError(f"cannot resolve package://{pkg}/: package {pkg!r} not found") from exc


def _resolve_uri(uri: str, urdf_dir: Path) -> str:
    if uri.startswith("package://"):
        pkg, _, rest = uri[len("package://"):].partition("/")
        path = _package_dir(pkg) / rest
    elif uri.startswith("file://"):
        path = Path(uri[len("file://"):])
    else:
        path = Path(uri) if os.path.isabs(uri) else urdf_dir / uri
    if not path.is_file():
        raise FileNotFoundError(f"mesh {uri!r} of the URDF not found (resolved to {path})")
    return str(path.resolve())


# --- URDF tree -----------------------------------------------------------------------------------

class _Tree:
    """The link/joint tree of a URDF document (an ElementTree root)."""

    def __init__(self, root: ET.Element, where: str):
        self.root, self.where = root, where
        self.links = {e.get("name"): e for e in root.findall("link")}
        self.joints = {e.get("name"): e for e in root.findall("joint")}
        self.parent_joint: dict[str, str] = {}
        for name, j in self.joints.items():
            child = j.find("child")
            parent = j.find("parent")
            if child is None or parent is None:
                raise ValueError(f"joint {name!r} in {where} lacks a parent or child element")
            self.parent_joint[child.get("link")] = name

    def parent(self, joint: str) -> str:
        return self.joints[joint].find("parent").get("link")  # type: ignore[union-attr]

    def child(self, joint: str) -> str:
        return self.joints[joint].find("child").get("link")  # type: ignore[union-attr]

    def jtype(self, joint: str) -> str:
        return self.joints[joint].get("type", "")

    def roots(self) -> list[str]:
        return [n for n in self.links if n not in self.parent_joint]

    def path_up(self, link: str, stop: str) -> list[str] | None:
        """Joints from ``stop`` down to ``link`` (chain order), None if ``link`` is not below ``stop``."""
        joints: list[str] = []
        while link != stop:
            j = self.parent_joint.get(link)
            if j is None:
                return None
            joints.append(j)
            link = self.parent(j)
        return joints[::-1]

    def subtree(self, link: str) -> set[str]:
        out, todo = {link}, [link]
        while todo:
            cur = todo.pop()
            for j in self.joints:
                if self.parent(j) == cur and self.child(j) not in out:
                    out.add(self.child(j))
                    todo.append(self.child(j))
        return out

    def remove_links(self, names: Iterable[str]) -> None:
        names = set(names)
        for n in names:
            self.root.remove(self.links.pop(n))
        for j in [j for j in self.joints if self.child(j) in names or self.parent(j) in names]:
            self.root.remove(self.joints.pop(j))
        self.parent_joint = {c: j for c, j in self.parent_joint.items() if j in self.joints}

    def rename_link(self, old: str, new: str) -> None:
        if old not in self.links:
            raise ValueError(f"link {old!r} to rename not found in {self.where}")
        if new in self.links:
            raise ValueError(f"cannot rename link {old!r} to {new!r}: {new!r} exists in {self.where}")
        where_named = {"link": "name", "parent": "link", "child": "link", "gazebo": "reference"}
        for e in self.root.iter():
            attr = where_named.get(str(e.tag))
            if attr is not None and e.get(attr) == old:
                e.set(attr, new)
        self.__init__(self.root, self.where)  # type: ignore[misc]

    def mass_below(self, link: str) -> float:
        total = 0.0
        for n in self.subtree(link):
            m = self.links[n].find("inertial/mass")
            if m is not None:
                total += float(m.get("value", "0"))
        return total


def _cyl_link(name: str, c: P.Cylinder, rgba: str) -> ET.Element:
    """A link holding a z cylinder from 0 to its length, with mass, visual and collision."""
    link = ET.Element("link", name=name)
    ixx, iyy, izz = c.inertia()
    inertial = ET.SubElement(link, "inertial")
    ET.SubElement(inertial, "origin", xyz=f"0 0 {c.length / 2!r}", rpy="0 0 0")
    ET.SubElement(inertial, "mass", value=repr(c.mass))
    ET.SubElement(inertial, "inertia", ixx=repr(ixx), ixy="0", ixz="0", iyy=repr(iyy), iyz="0",
                  izz=repr(izz))
    for tag in ("visual", "collision"):
        el = ET.SubElement(link, tag)
        ET.SubElement(el, "origin", xyz=f"0 0 {c.length / 2!r}", rpy="0 0 0")
        geom = ET.SubElement(el, "geometry")
        ET.SubElement(geom, "cylinder", radius=repr(c.radius), length=repr(c.length))
        if tag == "visual":
            mat = ET.SubElement(el, "material", name=f"{name}_colour")
            ET.SubElement(mat, "color", rgba=rgba)
    return link


def _fixed_joint(name: str, parent: str, child: str, z: float) -> ET.Element:
    j = ET.Element("joint", name=name, type="fixed")
    ET.SubElement(j, "parent", link=parent)
    ET.SubElement(j, "child", link=child)
    ET.SubElement(j, "origin", xyz=f"0 0 {z!r}", rpy="0 0 0")
    return j


def _append_sensor_and_tool(tree: _Tree, flange: str) -> None:
    """Replace what hangs below ``flange`` by the PUMA's F/T sensor and tool (see the module doc)."""
    new_links = (SENSOR_BODY_LINK, SENSOR_LINK, TOOL_LINK)
    new_joints = (SENSOR_MOUNT_JOINT, SENSOR_JOINT, TOOL_JOINT)
    tree.remove_links(tree.subtree(flange) - {flange})
    for n in new_links:
        if n in tree.links:
            raise ValueError(f"cannot append the sensor and tool: link {n!r} already exists in "
                             f"{tree.where}; name the existing tool_link and sensor_joint instead")
    for n in new_joints:
        if n in tree.joints:
            raise ValueError(f"cannot append the sensor and tool: joint {n!r} already exists in "
                             f"{tree.where}; name the existing tool_link and sensor_joint instead")
    tool0 = ET.Element("link", name=TOOL_LINK)
    inertial = ET.SubElement(tool0, "inertial")
    ET.SubElement(inertial, "origin", xyz="0 0 0", rpy="0 0 0")
    ET.SubElement(inertial, "mass", value="0")
    ET.SubElement(inertial, "inertia", ixx="0", ixy="0", ixz="0", iyy="0", iyz="0", izz="0")
    for el in (
        _fixed_joint(SENSOR_MOUNT_JOINT, flange, SENSOR_BODY_LINK, 0.0),
        _cyl_link(SENSOR_BODY_LINK, P.FT_SENSOR, "0.72 0.74 0.77 1"),
        _fixed_joint(SENSOR_JOINT, SENSOR_BODY_LINK, SENSOR_LINK, P.FT_SENSOR.length),
        _cyl_link(SENSOR_LINK, P.TOOL, "0.95 0.45 0.1 1"),
        _fixed_joint(TOOL_JOINT, SENSOR_LINK, TOOL_LINK, P.TOOL.length),
        tool0,
    ):
        tree.root.append(el)
    tree.__init__(tree.root, tree.where)  # type: ignore[misc]


def _make_base_root(tree: _Tree, base: str) -> bool:
    """Drop everything that is not below ``base`` if the way up from it is fixed joints only."""
    roots = tree.roots()
    if len(roots) != 1:
        raise ValueError(f"URDF {tree.where} must have one root link, found {roots}")
    if roots[0] == base:
        return False
    up = tree.path_up(base, roots[0])
    assert up is not None
    moving = [j for j in up if tree.jtype(j) != "fixed"]
    if moving:
        raise ValueError(f"base_link {base!r} of {tree.where} hangs below the movable joints "
                         f"{moving}: it must be the root or fixed to it")
    tree.remove_links(set(tree.links) - tree.subtree(base))
    return True


def _rewrite_meshes(tree: _Tree, urdf_dir: Path) -> bool:
    changed = False
    for mesh in tree.root.iter("mesh"):
        uri = mesh.get("filename", "")
        resolved = _resolve_uri(uri, urdf_dir)
        if resolved != uri:
            mesh.set("filename", resolved)
            changed = True
    return changed


def default_cache_dir() -> Path:
    return Path(tempfile.gettempdir()) / "puma_uncertainty_arms"


def _write_cached(tree: _Tree, name: str, source: str, cache_dir: Path | None) -> Path:
    header = ET.Comment(f" GENERATED by puma_uncertainty.robot.arms from {source}; do not edit. ")
    tree.root.insert(0, header)
    ET.indent(tree.root)
    text = ET.tostring(tree.root, encoding="unicode")
    digest = hashlib.sha256(text.encode()).hexdigest()[:16]
    directory = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / f"{name}-{digest}.urdf"
    if not (path.is_file() and path.read_text() == text):
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(text)
        os.replace(tmp, path)  # atomic: concurrent nodes never read half a file
    return path


# --- Validation ----------------------------------------------------------------------------------

def _limit(tree: _Tree, joint: str) -> tuple[float, float, float, float]:
    j = tree.joints[joint]
    lim = j.find("limit")
    if tree.jtype(joint) == "continuous":
        lo, hi = -math.inf, math.inf
    else:
        if lim is None or lim.get("lower") is None or lim.get("upper") is None:
            raise ValueError(f"revolute joint {joint!r} of {tree.where} has no lower/upper limit")
        lo, hi = float(lim.get("lower")), float(lim.get("upper"))  # type: ignore[arg-type]
        if not lo < hi:
            raise ValueError(f"joint {joint!r} of {tree.where} has lower limit {lo} >= upper {hi}")
    vel = float(lim.get("velocity", "0")) if lim is not None else 0.0
    eff = float(lim.get("effort", "0")) if lim is not None else 0.0
    if not vel > 0:
        raise ValueError(f"joint {joint!r} of {tree.where} needs a positive velocity limit, got {vel}")
    return lo, hi, vel, eff


def _names(kind: str, names: Iterable[str]) -> str:
    return f"{kind}: {', '.join(sorted(names))}"


def _validate(tree: _Tree, base: str, flange: str, tool: str, sensor_joint: str):
    """Check the frames and the chain; returns (joint names, limits, sensor link, tool mass)."""
    for role, link in (("base_link", base), ("flange_link", flange), ("tool_link", tool)):
        if link not in tree.links:
            raise ValueError(f"{role} {link!r} not found in URDF {tree.where}; "
                             + _names("links", tree.links))
    if sensor_joint not in tree.joints:
        raise ValueError(f"sensor_joint {sensor_joint!r} not found in URDF {tree.where}; "
                         + _names("joints", tree.joints))
    if tree.jtype(sensor_joint) != "fixed":
        raise ValueError(f"sensor_joint {sensor_joint!r} of {tree.where} must be a fixed joint, "
                         f"it is {tree.jtype(sensor_joint)!r}")
    roots = tree.roots()
    if roots != [base]:
        raise ValueError(f"base_link {base!r} must be the root link of {tree.where}, roots are {roots}")
    chain = tree.path_up(tool, base)
    if chain is None:
        raise ValueError(f"tool_link {tool!r} is not below base_link {base!r} in {tree.where}")
    to_flange = tree.path_up(flange, base)
    if to_flange is None or chain[:len(to_flange)] != to_flange:
        raise ValueError(f"flange_link {flange!r} is not on the chain from {base!r} to {tool!r} "
                         f"in {tree.where}")
    beyond = chain[len(to_flange):]
    if sensor_joint not in beyond:
        raise ValueError(f"sensor_joint {sensor_joint!r} is not between flange_link {flange!r} "
                         f"and tool_link {tool!r} in {tree.where}")
    bad = [j for j in beyond if tree.jtype(j) != "fixed"]
    if bad:
        raise ValueError(f"joints between flange_link {flange!r} and tool_link {tool!r} must be "
                         f"fixed, found movable {bad} in {tree.where}")
    moving = [j for j in to_flange if tree.jtype(j) != "fixed"]
    wrong = [f"{j} ({tree.jtype(j)})" for j in moving if tree.jtype(j) not in MOVABLE]
    if wrong:
        raise ValueError(f"the chain {base!r} -> {tool!r} of {tree.where} must have revolute "
                         f"joints only, found {wrong}")
    if not moving:
        raise ValueError(f"the chain {base!r} -> {tool!r} of {tree.where} has no movable joint")
    off_chain = [j for j in tree.joints if tree.jtype(j) != "fixed" and j not in moving]
    if off_chain:
        raise ValueError(f"movable joints off the chain {base!r} -> {tool!r} are not supported, "
                         f"found {off_chain} in {tree.where}")
    limits = [_limit(tree, j) for j in moving]
    sensor_link = tree.child(sensor_joint)
    return tuple(moving), limits, sensor_link, tree.mass_below(sensor_link)


def _load_tree(path: Path) -> _Tree:
    if not path.is_file():
        raise FileNotFoundError(f"URDF {str(path)!r} not found")
    if path.suffix == ".xacro":
        raise ValueError(f"URDF {str(path)!r} is a xacro file: expand it first (xacro file.xacro > file.urdf)")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise ValueError(f"URDF {str(path)!r} is not valid XML: {exc}") from exc
    if root.tag != "robot":
        raise ValueError(f"URDF {str(path)!r} has root element <{root.tag}>, expected <robot>")
    return _Tree(root, str(path))


def _looks_like_path(robot: str) -> bool:
    return os.sep in robot or "/" in robot or robot.endswith((".urdf", ".xacro", ".xml"))


# --- The entry point -----------------------------------------------------------------------------

@dataclass
class _Source:
    """A processed URDF tree and the frames, home and start positions chosen for it."""

    tree: _Tree
    name: str
    source: str
    path: Path | None  # None: to be written to the cache once validated
    base: str
    flange: str
    tool: str
    sensor_joint: str
    home: tuple[float, ...] | None  # None: computed (a tool-down home)
    starts: tuple[tuple[float, float, float], ...] | None  # None: computed
    tool_down: tuple[tuple[float, float, float], ...] = ()


def resolve_arm(
    robot: str,
    base_link: str | None = None,
    flange_link: str | None = None,
    tool_link: str | None = None,
    sensor_joint: str | None = None,
    *,
    home: Sequence[float] | None = None,
    cache_dir: str | Path | None = None,
) -> ArmSpec:
    """The :class:`ArmSpec` for the ``robot`` parameter (see the module docstring).

    ``robot``: ``puma560``, an example-robot-data arm (:func:`known_robots`), or a path to a URDF.
    The link/joint arguments override the defaults (for a named arm they must exist in its
    processed URDF).  ``home`` overrides the home configuration (it must point the tool down);
    for a URDF path without it, a tool-down home is computed.  Processed URDFs go to
    ``cache_dir`` (default :func:`default_cache_dir`), named by content hash.
    """
    if not isinstance(robot, str) or not robot.strip():
        raise ValueError(f"robot must be a robot name or a URDF path, got {robot!r}")
    robot = robot.strip()
    home_q = None if home is None else tuple(float(v) for v in home)
    known = KNOWN_ARMS.get(robot.lower())
    if known is not None:
        src = _named_source(robot.lower(), known, base_link, flange_link, tool_link, sensor_joint, home_q)
    elif _looks_like_path(robot) or Path(robot).exists():
        src = _path_source(Path(robot).expanduser(), base_link, flange_link, tool_link, sensor_joint, home_q)
    else:
        raise ValueError(f"unknown robot {robot!r}: known robots are {', '.join(KNOWN_ARMS)}, "
                         f"or give a path to a URDF file")
    return _spec_of(src, known is not None, cache_dir)


def _named_source(name: str, known: _Known, base_link: str | None, flange_link: str | None,
                  tool_link: str | None, sensor_joint: str | None, home: tuple[float, ...] | None) -> _Source:
    """A catalogued arm: the PUMA's URDF as it is, or an example-robot-data URDF processed."""
    if name == "puma560":
        path: Path | None = urdf_file("puma560.urdf")
        tree = _load_tree(path)
        source = str(path)
    else:
        original = example_robot_data_dir() / "robots" / known.urdf
        tree = _load_tree(original)
        source = f"{ERD_PACKAGE} robots/{known.urdf}"
        _make_base_root(tree, known.base_link)
        for old, new in known.rename:
            tree.rename_link(old, new)
        _rewrite_meshes(tree, original.parent)
        _append_sensor_and_tool(tree, known.flange_link)
        path = None
    # The table's start positions and tool orientation belong to the table's home.
    table = home is None
    return _Source(tree, name, source, path, base_link or known.base_link, flange_link or known.flange_link,
                   tool_link or TOOL_LINK, sensor_joint or SENSOR_JOINT, known.home if table else home,
                   known.starts if table else None, known.tool_down if table else ())


def _path_source(original: Path, base_link: str | None, flange_link: str | None, tool_link: str | None,
                 sensor_joint: str | None, home: tuple[float, ...] | None) -> _Source:
    """A URDF from a path: rooted at its base, meshes resolved, sensor and tool appended if absent."""
    tree = _load_tree(original)
    roots = tree.roots()
    base = base_link or (roots[0] if len(roots) == 1 else "")
    if base not in tree.links:
        raise ValueError(f"base_link {base!r} not found in URDF {original}; " + _names("links", tree.links))
    changed = _make_base_root(tree, base)
    changed |= _rewrite_meshes(tree, original.parent)
    sjoint = sensor_joint or (SENSOR_JOINT if SENSOR_JOINT in tree.joints else "")
    if not sjoint:
        if tool_link is not None:
            raise ValueError(f"sensor_joint not given and URDF {original} has no "
                             f"{SENSOR_JOINT!r}; name it, or leave tool_link unset to append "
                             f"the standard sensor and tool to the flange")
        flange = flange_link or ("flange" if "flange" in tree.links else "")
        if not flange:
            raise ValueError(f"flange_link not given and URDF {original} has no link 'flange'; "
                             + _names("links", tree.links))
        if flange not in tree.links:
            raise ValueError(f"flange_link {flange!r} not found in URDF {original}; " + _names("links", tree.links))
        _append_sensor_and_tool(tree, flange)
        sjoint, tool, changed = SENSOR_JOINT, TOOL_LINK, True
    else:
        if sjoint not in tree.joints:
            raise ValueError(f"sensor_joint {sjoint!r} not found in URDF {original}; " + _names("joints", tree.joints))
        tool = tool_link or (TOOL_LINK if TOOL_LINK in tree.links else "")
        if not tool:
            raise ValueError(f"tool_link not given and URDF {original} has no link {TOOL_LINK!r}; "
                             + _names("links", tree.links))
        flange = flange_link or ("flange" if "flange" in tree.links else tree.parent(sjoint))
    return _Source(tree, tree.root.get("name") or original.stem, str(original),
                   None if changed else original.resolve(), base, flange, tool, sjoint, home, None)


def _spec_of(src: _Source, catalogued: bool, cache_dir: str | Path | None) -> ArmSpec:
    """The validated spec of ``src``; a home and start positions computed where it has none."""
    joints, limits, sensor_link, tool_mass = _validate(src.tree, src.base, src.flange, src.tool, src.sensor_joint)
    path = src.path if src.path is not None else _write_cached(src.tree, src.name, src.source, cache_dir)
    lower = tuple(l[0] for l in limits)
    upper = tuple(l[1] for l in limits)
    spec = ArmSpec(
        name=src.name, urdf=Path(path), base_link=src.base, flange_link=src.flange, sensor_link=sensor_link,
        tool_link=src.tool, sensor_joint=src.sensor_joint, joint_names=joints, lower=lower, upper=upper,
        velocity_limit=tuple(l[2] for l in limits), effort_limit=tuple(l[3] for l in limits),
        home=src.home if src.home is not None else tuple(np.clip(0.0, lower, upper)),
        start_positions=src.starts or ((math.nan,) * 3,) * 3, tool_mass=tool_mass, source=src.source,
        links=tuple(src.tree.links), tool_down=src.tool_down, catalogued=catalogued,
    )
    if len(spec.home) != spec.n_joints:
        raise ValueError(f"home must have {spec.n_joints} values for {joints}, got {spec.home}")
    if not spec.within_limits(spec.home):
        raise ValueError(f"home {spec.home} is outside the joint limits of {src.name}")
    if src.home is None or src.starts is None:
        # Computed from the arm itself: a tool-down home, then the three start positions.
        spec = complete_spec(spec, compute_home=src.home is None)
    return spec
