"""visualization_msgs/MarkerArray messages of the simulated world and of the plans (RViz, Foxglove).

Every array starts with a DELETEALL marker, so that a latched array replaces what the previous
one drew.  Namespaces:

* :func:`fixture_markers`: ``fixtures`` (each pybullet body where the physics has it after the
  last reset: a CUBE per box, a TRIANGLE_LIST per triangular prism) and ``fixtures_nominal``
  (the same bodies at their nominal place, translucent): the environment's uncertainty is the
  difference between the two.
* :func:`peg_in_hole_markers`: ``peg_in_hole/path`` (LINE_STRIP through the waypoints),
  ``peg_in_hole/waypoints`` (SPHERE_LIST), ``peg_in_hole/uncertainty`` (one LINE_STRIP circle of
  radius sigma_k, the position std, around waypoint k), ``peg_in_hole/goal_edge`` (LINE_LIST).
  The plan lives in its 2-D C-space: z = 0 in the plan's frame.
* :func:`velocity_profile_markers`: ``velocity_profile/approach`` (LINE_STRIP through the grid
  nodes, each coloured by its speed: blue at rest, red at ``v_max``) and
  ``velocity_profile/contact_band`` (a CUBE along the approach over the expected contact
  positions, mean +- ``band_sigmas`` std of the commanded contact length).

Units SI (m, m/s); quaternions (x, y, z, w).
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING, Iterable, Sequence

import numpy as np
from geometry_msgs.msg import Point
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

from puma_uncertainty.ros.conversions import array_to_point, array_to_quaternion
from puma_uncertainty.sim.fixture_poses import fixture_bodies, prism_triangles
from puma_uncertainty.sim.fixtures import Fixture

if TYPE_CHECKING:  # not at run time: the planner draws plans without loading pybullet
    from puma_uncertainty.sim.simulation import FixtureState

__all__ = ["BAND_SIGMAS", "CIRCLE_SEGMENTS", "FIXTURES_NS", "NOMINAL_NS", "fixture_markers",
           "peg_in_hole_markers", "speed_colour", "velocity_profile_markers"]

FIXTURES_NS = "fixtures"
NOMINAL_NS = "fixtures_nominal"
CIRCLE_SEGMENTS = 64
BAND_SIGMAS = 3.0
"""half-width of the drawn contact band, in contact standard deviations (99.7 % of contacts)"""
LINE_WIDTH = 0.004  # [m]
BAND_THICKNESS = 0.02  # [m]: the band's extent across the approach


def _colour(r: float, g: float, b: float, a: float = 1.0) -> ColorRGBA:
    return ColorRGBA(r=float(r), g=float(g), b=float(b), a=float(a))


FIXTURE_COLOUR = _colour(0.6, 0.45, 0.3)
NOMINAL_COLOUR = _colour(0.3, 0.7, 0.3, 0.35)
PATH_COLOUR = _colour(1.0, 1.0, 1.0)
UNCERTAINTY_COLOUR = _colour(1.0, 0.8, 0.1, 0.8)
GOAL_COLOUR = _colour(0.1, 0.9, 0.2)
BAND_COLOUR = _colour(1.0, 0.3, 0.1, 0.35)


def _marker(header: Header, ns: str, ident: int, kind: int) -> Marker:
    m = Marker(header=header, ns=ns, id=ident, type=kind, action=Marker.ADD)
    m.pose.orientation.w = 1.0
    return m


def _start(header: Header) -> MarkerArray:
    return MarkerArray(markers=[Marker(header=header, action=Marker.DELETEALL)])


def _points(xyz: Iterable[Sequence[float]]) -> list[Point]:
    return [array_to_point(np.asarray(p, dtype=float)) for p in xyz]


def _lifted(xy: np.ndarray) -> np.ndarray:
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    return np.column_stack([xy, np.zeros(len(xy))])


def _body_markers(fixtures: Sequence[Fixture], header: Header, ns: str, colour: ColorRGBA) -> list[Marker]:
    out = []
    for fixture in fixtures:
        for body in fixture_bodies(fixture):
            if body.kind == "box":
                m = _marker(header, ns, len(out), Marker.CUBE)
                m.scale.x, m.scale.y, m.scale.z = (2.0 * float(h) for h in body.geometry)
            else:
                m = _marker(header, ns, len(out), Marker.TRIANGLE_LIST)
                m.scale.x = m.scale.y = m.scale.z = 1.0
                m.points = _points(prism_triangles(body.geometry).reshape(-1, 3))
            m.pose.position = array_to_point(body.position)
            m.pose.orientation = array_to_quaternion(body.orientation)
            m.color = colour
            m.text = body.fixture  # which fixture the piece belongs to
            out.append(m)
    return out


def fixture_markers(states: Sequence[FixtureState], header: Header) -> MarkerArray:
    """The fixtures of ``PumaSimulation.fixtures()``: as simulated and as nominally modelled (module docstring)."""
    array = _start(header)
    array.markers += _body_markers([s.true for s in states], header, FIXTURES_NS, FIXTURE_COLOUR)
    array.markers += _body_markers([s.nominal for s in states], header, NOMINAL_NS, NOMINAL_COLOUR)
    return array


def peg_in_hole_markers(waypoints: np.ndarray, sigmas: Sequence[float], goal: np.ndarray,
                        header: Header) -> MarkerArray:
    """A peg-in-hole plan: waypoints (k, 2), the position std at each (k,) [plan units], the goal edge (2, 2)."""
    pts = _lifted(waypoints)
    sig = np.asarray(sigmas, dtype=float).reshape(-1)
    if len(sig) != len(pts):
        raise ValueError(f"sigmas: expected one per waypoint ({len(pts)}), got {len(sig)}")
    array = _start(header)
    path = _marker(header, "peg_in_hole/path", 0, Marker.LINE_STRIP)
    path.scale.x, path.color, path.points = LINE_WIDTH, PATH_COLOUR, _points(pts)
    dots = _marker(header, "peg_in_hole/waypoints", 0, Marker.SPHERE_LIST)
    dots.scale.x = dots.scale.y = dots.scale.z = 4 * LINE_WIDTH
    dots.color, dots.points = PATH_COLOUR, _points(pts)
    array.markers += [path, dots]
    angles = np.linspace(0.0, 2.0 * math.pi, CIRCLE_SEGMENTS + 1)
    ring = np.column_stack([np.cos(angles), np.sin(angles), np.zeros_like(angles)])
    for k, (centre, sigma) in enumerate(zip(pts, sig)):
        circle = _marker(header, "peg_in_hole/uncertainty", k, Marker.LINE_STRIP)
        circle.scale.x, circle.color = LINE_WIDTH / 2, UNCERTAINTY_COLOUR
        circle.points = _points(centre + sigma * ring)
        array.markers.append(circle)
    edge = _marker(header, "peg_in_hole/goal_edge", 0, Marker.LINE_LIST)
    edge.scale.x, edge.color, edge.points = 2 * LINE_WIDTH, GOAL_COLOUR, _points(_lifted(goal))
    array.markers.append(edge)
    return array


def speed_colour(v: float, v_max: float) -> ColorRGBA:
    """Blue at rest to red at ``v_max`` (clipped), linear."""
    f = min(max(float(v) / v_max, 0.0), 1.0) if v_max > 0 else 0.0
    return _colour(f, 0.2, 1.0 - f)


def _x_to(direction: np.ndarray) -> np.ndarray:
    """The quaternion turning the x axis onto the unit vector ``direction`` (shortest arc)."""
    x = np.array([1.0, 0.0, 0.0])
    w = 1.0 + float(x @ direction)
    if w < 1e-12:  # opposite: half a turn about z
        return np.array([0.0, 0.0, 1.0, 0.0])
    q = np.concatenate([np.cross(x, direction), [w]])
    return q / np.linalg.norm(q)


def velocity_profile_markers(start: np.ndarray, direction: np.ndarray, s: np.ndarray, v: np.ndarray,
                             contact_mean: float, contact_std: float, v_max: float, header: Header,
                             band_sigmas: float = BAND_SIGMAS) -> MarkerArray:
    """The approach from ``start`` along the unit ``direction``: nodes at path lengths ``s`` [m] with
    speeds ``v`` [m/s], and the band of the contact length N(``contact_mean``, ``contact_std``^2) [m]."""
    p0, d = np.asarray(start, dtype=float), np.asarray(direction, dtype=float)
    s, v = np.asarray(s, dtype=float).reshape(-1), np.asarray(v, dtype=float).reshape(-1)
    if len(s) != len(v):
        raise ValueError(f"s and v: expected the same length, got {len(s)} and {len(v)}")
    array = _start(header)
    line = _marker(header, "velocity_profile/approach", 0, Marker.LINE_STRIP)
    line.scale.x = LINE_WIDTH
    line.points = _points(p0 + s[:, None] * d)
    line.colors = [speed_colour(x, v_max) for x in v]
    band = _marker(header, "velocity_profile/contact_band", 0, Marker.CUBE)
    band.pose.position = array_to_point(p0 + contact_mean * d)
    band.pose.orientation = array_to_quaternion(_x_to(d))
    band.scale.x = max(2.0 * band_sigmas * contact_std, LINE_WIDTH / 2)  # a point mass still shows
    band.scale.y = band.scale.z = BAND_THICKNESS
    band.color = BAND_COLOUR
    array.markers += [line, band]
    return array
