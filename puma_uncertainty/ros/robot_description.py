"""The ``robot_description`` text of an arm: the URDF ``puma_sim`` loads, for robot_state_publisher,
RViz and Foxglove.

It is ``ArmSpec.urdf`` as pybullet reads it (the sensor and tool links appended, meshes resolved by
``robot.arms``), with one change: a mesh given as an absolute file path becomes a ``file://`` URI,
the form RViz's resource retriever and Foxglove fetch (a bare path is neither a URI nor, for
them, a package path).
"""
from __future__ import annotations

import os
import xml.etree.ElementTree as ET

from puma_uncertainty.robot.arms import ArmSpec

__all__ = ["robot_description"]


def robot_description(spec: ArmSpec) -> str:
    """The URDF text of ``spec`` (module docstring)."""
    root = ET.fromstring(spec.urdf.read_text())
    for mesh in root.iter("mesh"):
        name = mesh.get("filename", "")
        if os.path.isabs(name):
            mesh.set("filename", "file://" + name)
    return ET.tostring(root, encoding="unicode")
