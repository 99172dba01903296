"""The ``robot_description`` text of an arm: the URDF ``puma_sim`` loads, for robot_state_publisher,
RViz and Foxglove.

It is ``ArmSpec.urdf`` as pybullet reads it (the sensor and tool links appended, meshes resolved by
``robot.arms``), with one change: a mesh given as an absolute file path becomes a ``file://`` URI,
the form RViz's resource retriever and Foxglove fetch (a bare path is neither a URI nor, for
them, a package path).

``python -m puma_uncertainty.ros.robot_description [ROBOT]`` prints it for the ``robot`` parameter
``ROBOT`` (default ``puma560``), e.g. for robot_state_publisher's ``robot_description`` parameter.
"""
from __future__ import annotations

import os
import sys
import xml.etree.ElementTree as ET

from puma_uncertainty.robot.arms import ArmSpec, resolve_arm

__all__ = ["robot_description"]


def robot_description(spec: ArmSpec, base_frame: str = "base_link") -> str:
    """The URDF text of ``spec`` (module docstring).  When the arm's root link is not ``base_frame``
    (the panda's is ``panda_link0``), a link ``base_frame`` is put above it by a fixed identity
    joint: the frame of ``tool_pose`` and of the markers is then in the arm's transform tree."""
    root = ET.fromstring(spec.urdf.read_text())
    for mesh in root.iter("mesh"):
        name = mesh.get("filename", "")
        if os.path.isabs(name):
            mesh.set("filename", "file://" + name)
    if base_frame and base_frame not in spec.links:
        joint = ET.Element("joint", name=f"{base_frame}_joint", type="fixed")
        ET.SubElement(joint, "parent", link=base_frame)
        ET.SubElement(joint, "child", link=spec.base_link)
        ET.SubElement(joint, "origin", xyz="0 0 0", rpy="0 0 0")
        root[0:0] = [ET.Element("link", name=base_frame), joint]
    return ET.tostring(root, encoding="unicode")


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) > 1:
        print("usage: python -m puma_uncertainty.ros.robot_description [ROBOT]", file=sys.stderr)
        return 2
    try:
        print(robot_description(resolve_arm(args[0] if args else "puma560")))
    except (ValueError, FileNotFoundError) as error:
        print(error, file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
