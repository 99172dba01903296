"""The simulated world's fixtures: a table, a block, a peg-in-hole fixture (ROS-free).

Every fixture is static (pybullet mass 0) and described by its *nominal* model; where it really
is differs from that by an environment-uncertainty offset (eq. 5, drawn by the simulation on every
reset, see ``simulation.PumaSimulation``).

Conventions (SI, base frame = pybullet world, z up):

* ``position`` is the fixture's **reference point**: the centre of the top face for boxes, the
  polygon frame's origin on the top face for prisms.  The environment offset moves the whole
  fixture rigidly by a 3-vector.
* :class:`BoxFixture`: an axis-aligned box (turned by ``yaw`` about z), ``size`` = full extents.
* :class:`PrismFixture`: a simple polygon in the horizontal plane (the peg-in-hole obstacle of the
  paper's Fig. 8) extruded downward from the top face by ``height``.  A non-convex polygon is
  split into triangles (ear clipping), each built as a convex prism; adjacent pieces share only
  interior diagonals, so every boundary edge of the polygon belongs to exactly one piece.

The C-obstacle of the tool tip (``tool0``) is the polygon grown by the tool radius
(``puma560.TOOL.radius``): the tool is a cylinder, not a point.

Other arms (``robot.arms``): :func:`world_layout` places the PUMA's world relative to an arm's
home tool tip: every fixture moved by (tool tip - :data:`PUMA_HOME_TOOL`), so the table top is
0.1 m below the tip, the block 0.254 m beyond it in x, the hole fixture 0.4 m aside in y; the
table's edge toward the base is cut back to :data:`BASE_CLEARANCE` from the base z axis (the
arms reach along +x at home, and their columns rise through the table's plane there).
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

__all__ = [
    "BASE_CLEARANCE",
    "BoxFixture",
    "Fixture",
    "DEFAULT_TABLE_HEIGHT",
    "PUMA_HOME_TOOL",
    "TABLE_BELOW_HOME",
    "PrismFixture",
    "arm_fixtures",
    "default_fixtures",
    "fixtures_from_layout",
    "world_layout",
    "notch_polygon",
    "polygon_area",
    "triangulate",
]


def _vec(values: Sequence[float], n: int, name: str) -> tuple[float, ...]:
    arr = np.asarray(values, dtype=float).reshape(-1)
    if arr.shape != (n,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be {n} finite numbers, got {values!r}")
    return tuple(float(x) for x in arr)


@dataclass(frozen=True)
class BoxFixture:
    """A box: ``size`` (sx, sy, sz) [m] full extents, top-face centre at ``position`` [m], ``yaw`` [rad]."""

    name: str
    size: tuple[float, float, float]
    position: tuple[float, float, float]
    yaw: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "size", _vec(self.size, 3, f"{self.name}.size"))
        object.__setattr__(self, "position", _vec(self.position, 3, f"{self.name}.position"))
        if min(self.size) <= 0.0:
            raise ValueError(f"{self.name}.size must be positive, got {self.size!r}")
        if not math.isfinite(self.yaw):
            raise ValueError(f"{self.name}.yaw must be finite, got {self.yaw!r}")

    def moved(self, offset: np.ndarray) -> BoxFixture:
        return replace(self, position=tuple(np.asarray(self.position) + np.asarray(offset, dtype=float)))

    def pieces(self) -> list[tuple[str, object, np.ndarray]]:
        """(kind, geometry, centre in the fixture frame): one box, centred half its height below the top."""
        half = np.asarray(self.size) / 2.0
        return [("box", half, np.array([0.0, 0.0, -half[2]]))]


@dataclass(frozen=True)
class PrismFixture:
    """A polygon (k, 2) [m] in the fixture frame, extruded down by ``height`` [m] from its top face.

    The fixture frame: origin at ``position`` (on the top face), turned by ``yaw`` [rad] about z.
    """

    name: str
    polygon: tuple[tuple[float, float], ...]
    height: float
    position: tuple[float, float, float]
    yaw: float = 0.0
    _triangles: tuple = field(default=(), repr=False, compare=False)

    def __post_init__(self) -> None:
        poly = np.asarray(self.polygon, dtype=float)
        if poly.ndim != 2 or poly.shape[1] != 2 or poly.shape[0] < 3 or not np.all(np.isfinite(poly)):
            raise ValueError(f"{self.name}.polygon must be at least 3 finite (x, y) vertices, got {self.polygon!r}")
        if not (math.isfinite(self.height) and self.height > 0.0):
            raise ValueError(f"{self.name}.height must be positive, got {self.height!r}")
        if not math.isfinite(self.yaw):
            raise ValueError(f"{self.name}.yaw must be finite, got {self.yaw!r}")
        if polygon_area(poly) < 0.0:
            poly = poly[::-1]  # keep counter-clockwise
        object.__setattr__(self, "polygon", tuple((float(x), float(y)) for x, y in poly))
        object.__setattr__(self, "position", _vec(self.position, 3, f"{self.name}.position"))
        object.__setattr__(self, "_triangles", tuple(triangulate(poly, self.name)))

    def moved(self, offset: np.ndarray) -> PrismFixture:
        return replace(self, position=tuple(np.asarray(self.position) + np.asarray(offset, dtype=float)))

    def pieces(self) -> list[tuple[str, object, np.ndarray]]:
        """(kind, vertices (6, 3) of one convex triangular prism, centre) per triangle."""
        out = []
        for tri in self._triangles:
            pts = np.asarray(tri)
            centre2 = pts.mean(axis=0)
            local = pts - centre2
            top = np.column_stack([local, np.full(3, self.height / 2.0)])
            bottom = np.column_stack([local, np.full(3, -self.height / 2.0)])
            out.append(("mesh", np.vstack([top, bottom]),
                        np.array([centre2[0], centre2[1], -self.height / 2.0])))
        return out


Fixture = BoxFixture | PrismFixture


def polygon_area(poly: np.ndarray) -> float:
    """Signed area [m^2] (positive for counter-clockwise vertices)."""
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _segments_cross(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray) -> bool:
    def orient(p, q, r):
        return (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0])
    return (orient(a, b, c) * orient(a, b, d) < 0.0) and (orient(c, d, a) * orient(c, d, b) < 0.0)


def triangulate(poly: np.ndarray, name: str = "polygon") -> list[np.ndarray]:
    """Ear-clipping triangulation of a simple counter-clockwise polygon (k, 2) -> triangles (3, 2).

    Raises ``ValueError`` for a self-intersecting or degenerate polygon.
    """
    pts = np.asarray(poly, dtype=float)
    k = len(pts)
    for i in range(k):
        for j in range(i + 1, k):
            if abs(i - j) in (1, k - 1):
                continue
            if _segments_cross(pts[i], pts[(i + 1) % k], pts[j], pts[(j + 1) % k]):
                raise ValueError(f"{name}: the polygon's edges {i} and {j} cross (not a simple polygon)")
    if abs(polygon_area(pts)) < 1e-12:
        raise ValueError(f"{name}: the polygon has zero area")
    idx = list(range(k))
    tris: list[np.ndarray] = []
    guard = 0
    while len(idx) > 3:
        guard += 1
        if guard > 10 * k * k:
            raise ValueError(f"{name}: cannot triangulate the polygon (degenerate vertices?)")
        found = False
        for m in range(len(idx)):
            i0, i1, i2 = idx[m - 1], idx[m], idx[(m + 1) % len(idx)]
            a, b, c = pts[i0], pts[i1], pts[i2]
            cross = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
            if cross <= 1e-15:
                continue  # reflex or collinear corner: not an ear
            inside = False
            for other in idx:
                if other in (i0, i1, i2):
                    continue
                p = pts[other]
                d1 = (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0])
                d2 = (c[0] - b[0]) * (p[1] - b[1]) - (c[1] - b[1]) * (p[0] - b[0])
                d3 = (a[0] - c[0]) * (p[1] - c[1]) - (a[1] - c[1]) * (p[0] - c[0])
                if d1 >= 0.0 and d2 >= 0.0 and d3 >= 0.0:
                    inside = True
                    break
            if inside:
                continue
            tris.append(np.array([a, b, c]))
            del idx[m]
            found = True
            break
        if not found:
            raise ValueError(f"{name}: cannot triangulate the polygon (is it simple?)")
    tris.append(pts[idx])
    return tris


def notch_polygon(width: float = 0.2, depth: float = 0.1, notch_width: float = 0.03,
                  notch_depth: float = 0.05) -> np.ndarray:
    """A block ``width`` x ``depth`` [m] centred on the origin with a notch (the hole) opening to -y.

    The notch is ``notch_width`` wide and ``notch_depth`` deep, centred on x = 0; its bottom edge
    (the goal edge of a peg-in-hole task) lies at y = -depth/2 + notch_depth.
    """
    w, d, nw = width / 2.0, depth / 2.0, notch_width / 2.0
    bottom = -d + notch_depth
    return np.array([(-w, -d), (-nw, -d), (-nw, bottom), (nw, bottom), (nw, -d), (w, -d), (w, d), (-w, d)])


PUMA_HOME_TOOL: tuple[float, float, float] = (0.5963, -0.15005, 0.4679)
"""The PUMA-560's tool tip at its home [m] (rounded): the reference point of the default world."""
TABLE_BELOW_HOME = 0.1
"""[m]: the default table top lies this far below the home tool tip (the velocity-profile approach)."""
DEFAULT_TABLE_HEIGHT = round(PUMA_HOME_TOOL[2] - TABLE_BELOW_HOME, 6)
"""[m]: the default table top (config/puma_sim.yaml's ``table_height``)."""


def default_fixtures(table_height: float = DEFAULT_TABLE_HEIGHT) -> tuple[Fixture, ...]:
    """The default world (see config/puma_sim.yaml): table, block, notch fixture."""
    return (
        BoxFixture("table", (0.7, 1.2, 0.05), (0.65, 0.0, table_height)),
        BoxFixture("block", (0.1, 0.1, 0.05), (0.85, -0.15, table_height + 0.05)),
        PrismFixture("hole", tuple(map(tuple, notch_polygon())), 0.15, (0.6, 0.25, table_height + 0.15)),
    )


BASE_CLEARANCE = 0.2
"""[m]: the table's edge toward the base stays at least this far (in x) from the base z axis."""


def world_layout(tool_home: Sequence[float]) -> dict[str, object]:
    """The default world placed for an arm whose home tool tip is ``tool_home`` [m] (module doc).

    Keys as puma_sim's parameters: ``table_height``, ``table_size``, ``table_position`` (x, y),
    ``block_size``, ``block_position``, ``hole_height``, ``hole_position``.  At the PUMA's home tool
    tip these are exactly :func:`default_fixtures`' (and config/puma_sim.yaml's).
    """
    tx, ty, tz = _vec(tool_home, 3, "tool_home")
    dx, dy, dz = tx - PUMA_HOME_TOOL[0], ty - PUMA_HOME_TOOL[1], tz - PUMA_HOME_TOOL[2]
    size_x, centre_x = 0.7, 0.65 + dx
    near = centre_x - size_x / 2.0
    if near < BASE_CLEARANCE:
        far = centre_x + size_x / 2.0
        size_x, centre_x = far - BASE_CLEARANCE, (far + BASE_CLEARANCE) / 2.0
    return {"table_height": DEFAULT_TABLE_HEIGHT + dz, "table_size": [size_x, 1.2, 0.05], "table_position": [centre_x, 0.0 + dy],
            "block_size": [0.1, 0.1, 0.05], "block_position": [0.85 + dx, -0.15 + dy],
            "hole_height": 0.15, "hole_position": [0.6 + dx, 0.25 + dy]}


def fixtures_from_layout(layout: dict[str, object], polygon: Sequence[Sequence[float]] | None = None,
                         yaw: float = 0.0) -> tuple[Fixture, ...]:
    """Table, block (on the table top) and hole fixture (extruded up from it) of a :func:`world_layout`."""
    top = float(layout["table_height"])  # type: ignore[arg-type]
    tx, ty = layout["table_position"]  # type: ignore[misc]
    bsize = tuple(layout["block_size"])  # type: ignore[arg-type]
    bx, by = layout["block_position"]  # type: ignore[misc]
    hx, hy = layout["hole_position"]  # type: ignore[misc]
    height = float(layout["hole_height"])  # type: ignore[arg-type]
    poly = notch_polygon() if polygon is None else np.asarray(polygon, dtype=float)
    return (
        BoxFixture("table", tuple(layout["table_size"]), (tx, ty, top)),  # type: ignore[arg-type]
        BoxFixture("block", bsize, (bx, by, top + bsize[2])),
        PrismFixture("hole", tuple(map(tuple, poly)), height, (hx, hy, top + height), yaw),
    )


def arm_fixtures(tool_home: Sequence[float]) -> tuple[Fixture, ...]:
    """The default world for an arm whose home tool tip is ``tool_home`` [m] (:func:`world_layout`)."""
    return fixtures_from_layout(world_layout(tool_home))
