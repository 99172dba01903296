"""A round tool's configuration space: the fixture an obstacle asks for, and the C-space it gives.

The tool is a disc of radius ``r`` (a vertical cylinder cut by the task's plane) and the
configuration is its centre (the tool axis).  A solid ``F`` stops the centre at distance ``r``, so
the C-obstacle of ``F`` is its Minkowski sum with the disc, ``F (+) D_r`` (the points within ``r``
of ``F``).  The fixture built for a planned obstacle ``O`` is ``O`` shrunk by ``r`` with mitred
corners, ``F = O (-) r`` (:func:`fixture`).  Then ``F (+) D_r`` is ``O`` along the edges and at the
concave corners, but every convex corner of ``O`` is rounded with radius ``r``
(:func:`configuration_space`): the C-space the tool really moves in.  A part of ``O`` thinner than
``2 r`` (a lip, a wall) vanishes from ``F`` and is missing from ``F (+) D_r``: :func:`fixture`
refuses it.

Lengths are in the scene's units (a plan's units: ``r`` is the tool radius over the plane's scale).
"""
from __future__ import annotations

import math

import numpy as np
from shapely.geometry import Polygon as ShapelyPolygon

from puma_uncertainty.peg_in_hole.geometry import Polygon, Scene

ARC_SEGMENTS = 16
"""Chords per quarter circle of a rounded corner: the chord's sagitta ``r (1 - cos(pi / 64))`` is
1.2e-3 r, far below any sigma of the task."""


def _shapely(vertices: np.ndarray):
    return ShapelyPolygon(vertices)


def _check_radius(radius: float) -> float:
    if not (isinstance(radius, (int, float)) and math.isfinite(radius) and radius >= 0):
        raise ValueError(f"radius={radius!r}: the tool radius must be finite and >= 0")
    return float(radius)


def fixture(obstacle: Polygon, radius: float, name: str = "obstacle") -> np.ndarray:
    """The solid (its vertices (n, 2), in shapely's order) whose C-obstacle for the round tool of
    ``radius`` is ``obstacle`` up to rounded convex corners: ``obstacle`` shrunk by ``radius``,
    mitred.  ValueError when the shrink loses a part of ``obstacle`` (thinner than ``2 radius``):
    growing the fixture back by ``radius``, mitred, must give ``obstacle`` again."""
    radius = _check_radius(radius)
    if radius == 0:
        return obstacle.vertices.copy()
    shape = _shapely(obstacle.vertices)
    shrunk = shape.buffer(-radius, join_style="mitre")
    if shrunk.is_empty or shrunk.geom_type != "Polygon":
        raise ValueError(f"{name}: vanishes or splits when shrunk by the tool radius {radius:g}")
    # no mitre limit: a sharp convex corner grown back must not be bevelled (that is no lost part)
    lost = shrunk.buffer(radius, join_style="mitre", mitre_limit=1e9).symmetric_difference(shape).area
    if lost > 1e-9 * shape.area:
        raise ValueError(f"{name}: a part thinner than the tool's diameter {2 * radius:g} vanishes when shrunk by "
                         f"its radius (area {lost:.4g} of {shape.area:.4g} lost): the fixture would not have it")
    return np.asarray(shrunk.exterior.coords)[:-1]


def configuration_space(scene: Scene, radius: float, arc_segments: int = ARC_SEGMENTS) -> Scene:
    """``scene`` as the round tool of ``radius`` meets it when each obstacle is built as its
    :func:`fixture`: every obstacle the fixture's Minkowski sum with the disc (convex corners
    rounded with ``radius``, as ``arc_segments`` chords per quarter circle); goal, start, bounds
    and name unchanged (the goal lies on an edge between concave corners, or on a straight part:
    it is kept exactly)."""
    radius = _check_radius(radius)
    if not (isinstance(arc_segments, int) and arc_segments >= 1):
        raise ValueError(f"arc_segments={arc_segments!r}: must be an integer >= 1")
    if radius == 0:
        return scene
    obstacles = []
    for k, polygon in enumerate(scene.obstacles):
        grown = _shapely(fixture(polygon, radius, f"obstacles[{k}]")).buffer(
            radius, quad_segs=arc_segments, join_style="round")
        obstacles.append(np.asarray(grown.exterior.coords)[:-1].tolist())
    return Scene.from_config({**scene.to_config(), "obstacles": obstacles})
