"""Where each pybullet body of a fixture sits, and its surface as triangles (ROS-free).

A fixture (``sim.fixtures``) is built as one static pybullet body per convex piece
(``Fixture.pieces()``): a box, or one triangular prism per triangle of a polygon.  Each body's
base frame is the piece's centre turned by the fixture's ``yaw`` about z.  :func:`fixture_bodies`
gives those frames (base frame, SI units), the same numbers ``PumaSimulation`` hands to
``createMultiBody``, so that a drawing of the world (``ros.markers``) puts every piece where the
physics has it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from puma_uncertainty.sim.fixtures import Fixture

__all__ = ["FixtureBody", "fixture_bodies", "prism_triangles"]


@dataclass(frozen=True)
class FixtureBody:
    """One convex piece of a fixture as a rigid body.

    ``kind``: ``"box"`` (``geometry`` = half extents (3,) [m]) or ``"mesh"`` (``geometry`` = the
    6 vertices (6, 3) [m] of a triangular prism in the body frame: 3 on top, then the 3 below
    them).  ``position`` [m] and ``orientation`` (quaternion x, y, z, w): the body frame in the
    base frame.
    """

    fixture: str
    kind: str
    geometry: np.ndarray
    position: np.ndarray
    orientation: np.ndarray


def fixture_bodies(fixture: Fixture) -> list[FixtureBody]:
    """The bodies of ``fixture`` (module docstring), in ``fixture.pieces()`` order."""
    cy, sy = math.cos(fixture.yaw), math.sin(fixture.yaw)
    quat = np.array([0.0, 0.0, math.sin(fixture.yaw / 2.0), math.cos(fixture.yaw / 2.0)])
    origin = np.asarray(fixture.position, dtype=float)
    out = []
    for kind, geometry, centre in fixture.pieces():
        offset = np.array([cy * centre[0] - sy * centre[1], sy * centre[0] + cy * centre[1], centre[2]])
        out.append(FixtureBody(fixture.name, kind, np.asarray(geometry, dtype=float), origin + offset, quat.copy()))
    return out


def prism_triangles(vertices: np.ndarray) -> np.ndarray:
    """The 8 outward-facing triangles (8, 3, 3) of a triangular prism given as in :class:`FixtureBody`.

    The top triangle (vertices 0, 1, 2) is counter-clockwise seen from above, as
    ``fixtures.triangulate`` makes it; the bottom one (3, 4, 5) lies below it.
    """
    v = np.asarray(vertices, dtype=float)
    if v.shape != (6, 3):
        raise ValueError(f"vertices: expected a (6, 3) triangular prism, got shape {v.shape}")
    faces = [(0, 1, 2), (3, 5, 4)]
    for i in range(3):
        j = (i + 1) % 3
        faces += [(i, i + 3, j + 3), (i, j + 3, j)]
    return v[np.array(faces)]
