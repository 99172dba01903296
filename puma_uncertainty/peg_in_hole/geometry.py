"""The 2-D configuration space of the peg-in-hole task: polygonal obstacles and a goal edge.

Conventions
-----------
* Obstacles are simple polygons (non-convex allowed), stored counter-clockwise, so the
  outward normal of the edge ``a -> b`` is the tangent turned clockwise: ``n = (t_y, -t_x)``.
  A clockwise input is reversed (``Scene.reoriented`` lists which); a self-intersecting or
  degenerate polygon is refused.
* Every edge of every obstacle lives in flat arrays (``edge_a``, ``edge_b``, ``edge_t``,
  ``edge_n``, ``edge_len``, ``next_edge``, ``prev_edge``) so that segment casts are one
  numpy expression over (segments x edges).
* ``convex_end[e]``: the vertex at the end of edge ``e`` (shared with ``next_edge[e]``) is a
  convex corner of the obstacle (a left turn of the CCW boundary).
* The goal is a segment lying on one obstacle edge (``goal_edge``); a configuration is on the
  goal when its distance to that segment is below ``tol``.
* ``bounds`` (xmin, xmax, ymin, ymax) is the configuration space C of the paper's eq. 13 (the
  box the uniform Monte-Carlo points are drawn from) and the frame of the figures.

Config (dict or YAML)::

    name: notch
    bounds: [-3, 3, -2.5, 2.5]
    obstacles:            # list of polygons, each a list of [x, y]
      - [[-3, 0], [-0.4, 0], [-0.4, -1], [0.4, -1], [0.4, 0], [3, 0], [3, -2], [-3, -2]]
    goal: [[-0.4, -1], [0.4, -1]]
    start: [-1.5, 1.0]    # optional, used by the protocols
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
import yaml


def _as_points(value: Any, name: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as error:
        raise ValueError(f"{name}={value!r}: expected a list of [x, y] points") from error
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"{name}={value!r}: expected a list of [x, y] points")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}={value!r}: coordinates must be finite")
    return arr


def signed_area(vertices: np.ndarray) -> float:
    """Shoelace area, positive for a counter-clockwise polygon."""
    x, y = vertices[:, 0], vertices[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def segments_intersect(a0: np.ndarray, a1: np.ndarray, b0: np.ndarray, b1: np.ndarray,
                       tol: float = 1e-12) -> np.ndarray:
    """Whether closed segments a0a1 and b0b1 intersect (broadcast over leading axes)."""
    da, db = a1 - a0, b1 - b0
    d1 = _cross(db, a0 - b0)
    d2 = _cross(db, a1 - b0)
    d3 = _cross(da, b0 - a0)
    d4 = _cross(da, b1 - a0)
    proper = ((d1 > tol) & (d2 < -tol) | (d1 < -tol) & (d2 > tol)) & \
             ((d3 > tol) & (d4 < -tol) | (d3 < -tol) & (d4 > tol))

    def on_seg(p0, p1, q, d):
        lo = np.minimum(p0, p1) - tol
        hi = np.maximum(p0, p1) + tol
        inside = np.all((q >= lo) & (q <= hi), axis=-1)
        return (np.abs(d) <= tol) & inside

    touch = on_seg(b0, b1, a0, d1) | on_seg(b0, b1, a1, d2) | on_seg(a0, a1, b0, d3) | on_seg(a0, a1, b1, d4)
    return proper | touch


def point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from points ``p`` (..., 2) to the segment ab."""
    ab = b - a
    denom = float(ab @ ab)
    s = np.clip(((p - a) @ ab) / denom, 0.0, 1.0) if denom > 0 else np.zeros(p.shape[:-1])
    return np.linalg.norm(p - (a + s[..., None] * ab), axis=-1)


@dataclass(frozen=True)
class _CrossingTable:
    """A polygon's edges laid out for the even-odd test of many points at once.

    The test counts the edges crossed by the ray from a point towards +x: an edge ``a -> b``
    counts when ``(a_y > p_y) != (b_y > p_y)`` and ``p_x < a_x + (p_y - a_y) (b_x - a_x) /
    (b_y - a_y)``.  Horizontal edges never satisfy the first condition, so they are left out
    (which also removes the 0/0 of their intercept).  Points outside the bounding box (padded
    by ``margin``, far more than the intercept's rounding) cross an even number of edges, so
    only the points inside it are tested: same answer, a fraction of the work when most
    samples are far from the obstacle.
    """

    ax: np.ndarray   # (E, 1) edge start x, non-horizontal edges only
    ay: np.ndarray   # (E, 1)
    by: np.ndarray   # (E, 1) edge end y
    dx: np.ndarray   # (E, 1) b_x - a_x
    dy: np.ndarray   # (E, 1) b_y - a_y, never 0
    lo: np.ndarray   # (2,) bounding box minus margin
    hi: np.ndarray   # (2,) bounding box plus margin

    @staticmethod
    def of(vertices: np.ndarray) -> "_CrossingTable":
        a = vertices
        b = np.roll(a, -1, axis=0)
        d = b - a
        keep = d[:, 1] != 0
        col = lambda v: np.ascontiguousarray(v[keep])[:, None]  # noqa: E731  (E, 1) columns
        margin = 1e-9 * max(1.0, float(np.max(np.abs(a))))
        return _CrossingTable(ax=col(a[:, 0]), ay=col(a[:, 1]), by=col(b[:, 1]), dx=col(d[:, 0]),
                              dy=col(d[:, 1]), lo=a.min(axis=0) - margin, hi=a.max(axis=0) + margin)

    def contains(self, p: np.ndarray) -> np.ndarray:
        flat = p.reshape(-1, 2)
        out = np.zeros(len(flat), dtype=bool)
        x, y = flat[:, 0], flat[:, 1]
        # four column comparisons: np.all(..., axis=1) over the length-2 axis costs 7x more
        near = np.nonzero((x >= self.lo[0]) & (x <= self.hi[0]) & (y >= self.lo[1]) & (y <= self.hi[1]))[0]
        if len(near):
            # (E, M) with the points along the contiguous axis; the intercept is computed in
            # the same order as the textbook formula, so the answer is bit-for-bit the same
            px, py = x[near], y[near]
            cond = (self.ay > py) != (self.by > py)
            xint = py - self.ay
            xint *= self.dx
            xint /= self.dy
            xint += self.ax
            cond &= px < xint
            out[near] = np.logical_xor.reduce(cond, axis=0)
        return out.reshape(p.shape[:-1])


@dataclass(frozen=True)
class Polygon:
    """A simple polygon, vertices counter-clockwise (n, 2)."""

    vertices: np.ndarray

    @staticmethod
    def from_points(points: Any, name: str = "polygon") -> tuple["Polygon", bool]:
        """Validate and orient CCW; returns (polygon, was_reversed)."""
        v = _as_points(points, name)
        if len(v) >= 2 and np.allclose(v[0], v[-1]):
            v = v[:-1]  # a closed ring repeats its first vertex
        if len(v) < 3:
            raise ValueError(f"{name}: a polygon needs at least 3 vertices, got {len(v)}")
        scale = max(1.0, float(np.max(np.abs(v))))
        step = np.linalg.norm(np.roll(v, -1, axis=0) - v, axis=1)
        if np.any(step <= 1e-12 * scale):
            i = int(np.argmin(step))
            raise ValueError(f"{name}: repeated vertex {v[i].tolist()} (zero-length edge {i})")
        n = len(v)
        a0, a1 = v, np.roll(v, -1, axis=0)
        hit = segments_intersect(a0[:, None], a1[:, None], a0[None], a1[None], tol=1e-12 * scale)
        idx = np.arange(n)
        adjacent = (idx[:, None] == idx[None]) | ((idx[:, None] + 1) % n == idx[None]) | \
                   ((idx[None] + 1) % n == idx[:, None])
        bad = hit & ~adjacent
        # adjacent edges may only share their common vertex: overlap (a spike) is bad too
        t = (a1 - a0) / step[:, None]
        nxt = np.roll(t, -1, axis=0)
        spike = (np.abs(_cross(t, nxt)) <= 1e-12) & (np.sum(t * nxt, axis=1) < 0)
        if np.any(bad) or np.any(spike):
            if np.any(bad):
                i, j = (int(k) for k in np.argwhere(bad)[0])
            else:
                i = int(np.argmax(spike))
                j = (i + 1) % n
            raise ValueError(f"{name}: self-intersecting (edges {i} and {j} cross)")
        area = signed_area(v)
        if abs(area) <= 1e-12 * scale * scale:
            raise ValueError(f"{name}: zero area (collinear vertices)")
        reversed_ = area < 0
        if reversed_:
            v = v[::-1].copy()
        return Polygon(vertices=v), reversed_

    @cached_property
    def _crossing_table(self) -> "_CrossingTable":
        return _CrossingTable.of(self.vertices)

    def contains(self, points: np.ndarray) -> np.ndarray:
        """Even-odd crossing test; points (..., 2) -> bool (...). Boundary points are undefined."""
        return self._crossing_table.contains(np.asarray(points, dtype=float))

    @property
    def area(self) -> float:
        return signed_area(self.vertices)


@dataclass(frozen=True)
class Scene:
    """Obstacles, goal segment and C-space bounds, with flat edge arrays for vectorised casts."""

    obstacles: tuple[Polygon, ...]
    goal: np.ndarray  # (2, 2)
    bounds: tuple[float, float, float, float]
    name: str = "scene"
    start: np.ndarray | None = None
    reoriented: tuple[int, ...] = ()
    tol: float = 1e-9
    edge_a: np.ndarray = field(init=False, repr=False)
    edge_b: np.ndarray = field(init=False, repr=False)
    edge_t: np.ndarray = field(init=False, repr=False)
    edge_n: np.ndarray = field(init=False, repr=False)
    edge_len: np.ndarray = field(init=False, repr=False)
    edge_poly: np.ndarray = field(init=False, repr=False)
    next_edge: np.ndarray = field(init=False, repr=False)
    prev_edge: np.ndarray = field(init=False, repr=False)
    convex_end: np.ndarray = field(init=False, repr=False)
    goal_edge: int = field(init=False)
    # cast() works on coordinates one at a time, (E, 1) columns broadcast against (M,) rows:
    # no strided [..., 0] views of (M, E, 2) temporaries
    _cast_ax: np.ndarray = field(init=False, repr=False, compare=False)
    _cast_ay: np.ndarray = field(init=False, repr=False, compare=False)
    _cast_ex: np.ndarray = field(init=False, repr=False, compare=False)
    _cast_ey: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        a, b, poly, nxt, prv = [], [], [], [], []
        offset = 0
        for k, p in enumerate(self.obstacles):
            v = p.vertices
            n = len(v)
            a.append(v)
            b.append(np.roll(v, -1, axis=0))
            poly.append(np.full(n, k))
            idx = np.arange(n)
            nxt.append(offset + (idx + 1) % n)
            prv.append(offset + (idx - 1) % n)
            offset += n
        edge_a = np.concatenate(a)
        edge_b = np.concatenate(b)
        d = edge_b - edge_a
        length = np.linalg.norm(d, axis=1)
        t = d / length[:, None]
        n_out = np.stack([t[:, 1], -t[:, 0]], axis=1)
        nxt_a = np.concatenate(nxt)
        convex = _cross(t, t[nxt_a]) > 0
        for name, value in (("edge_a", edge_a), ("edge_b", edge_b), ("edge_t", t), ("edge_n", n_out),
                            ("edge_len", length), ("edge_poly", np.concatenate(poly)),
                            ("next_edge", nxt_a), ("prev_edge", np.concatenate(prv)),
                            ("convex_end", convex)):
            value.setflags(write=False)
            object.__setattr__(self, name, value)
        for name, value in (("_cast_ax", edge_a[:, 0]), ("_cast_ay", edge_a[:, 1]), ("_cast_ex", d[:, 0]),
                            ("_cast_ey", d[:, 1])):
            value = np.ascontiguousarray(value)[:, None]
            value.setflags(write=False)
            object.__setattr__(self, name, value)
        object.__setattr__(self, "goal_edge", self._find_goal_edge())
        xmin, xmax, ymin, ymax = self.bounds
        if not (xmin < xmax and ymin < ymax):
            raise ValueError(f"bounds={list(self.bounds)}: expected [xmin, xmax, ymin, ymax] with min < max")

    # ----------------------------------------------------------------- construction
    @staticmethod
    def from_config(config: Mapping[str, Any]) -> "Scene":
        """Build and validate a scene from a config mapping (see the module docstring)."""
        if not isinstance(config, Mapping):
            raise ValueError(f"peg-in-hole geometry: expected a mapping, got {type(config).__name__}")
        for key in ("obstacles", "goal"):
            if key not in config:
                raise ValueError(f"peg-in-hole geometry: missing key {key!r}")
        raw = config["obstacles"]
        if not isinstance(raw, Sequence) or isinstance(raw, str) or len(raw) == 0:
            raise ValueError(f"obstacles={raw!r}: expected a non-empty list of polygons")
        polys, reoriented = [], []
        for k, pts in enumerate(raw):
            p, rev = Polygon.from_points(pts, name=f"obstacles[{k}]")
            polys.append(p)
            if rev:
                reoriented.append(k)
        _check_disjoint(polys)
        goal = _as_points(config["goal"], "goal")
        if goal.shape != (2, 2):
            raise ValueError(f"goal={config['goal']!r}: expected two points [[x0, y0], [x1, y1]]")
        allv = np.concatenate([p.vertices for p in polys])
        if "bounds" in config:
            bounds = tuple(float(x) for x in np.asarray(config["bounds"], dtype=float).ravel())
            if len(bounds) != 4 or not all(math.isfinite(x) for x in bounds):
                raise ValueError(f"bounds={config['bounds']!r}: expected [xmin, xmax, ymin, ymax]")
        else:
            lo, hi = allv.min(axis=0), allv.max(axis=0)
            pad = 0.5 * float(np.max(hi - lo))
            bounds = (lo[0] - pad, hi[0] + pad, lo[1] - pad, hi[1] + pad)
        start = None
        if config.get("start") is not None:
            start = _as_points([config["start"]], "start")[0]
        scale = max(1.0, float(np.max(np.abs(allv))))
        scene = Scene(obstacles=tuple(polys), goal=goal, bounds=bounds,  # type: ignore[arg-type]
                      name=str(config.get("name", "scene")), start=start,
                      reoriented=tuple(reoriented), tol=1e-9 * scale)
        if start is not None:
            scene.check_free(start, "start")
        return scene

    @staticmethod
    def from_yaml(text_or_path: str | Path) -> "Scene":
        """From a YAML string, or the path of a YAML file."""
        text = str(text_or_path)
        path = Path(text)
        if "\n" not in text and (text.endswith((".yaml", ".yml")) or path.is_file()):
            if not path.is_file():
                raise FileNotFoundError(f"peg-in-hole geometry file {text!r} not found")
            text = path.read_text()
        try:
            config = yaml.safe_load(text)
        except yaml.YAMLError as error:
            raise ValueError(f"peg-in-hole geometry: invalid YAML ({error})") from error
        return Scene.from_config(config)

    def to_config(self) -> dict[str, Any]:
        out: dict[str, Any] = {"name": self.name, "bounds": list(self.bounds),
                               "obstacles": [p.vertices.tolist() for p in self.obstacles],
                               "goal": self.goal.tolist()}
        if self.start is not None:
            out["start"] = self.start.tolist()
        return out

    def _find_goal_edge(self) -> int:
        g0, g1 = self.goal
        if np.linalg.norm(g1 - g0) <= self.tol:
            raise ValueError(f"goal={self.goal.tolist()}: zero length")
        d0 = _line_dist(g0, self.edge_a, self.edge_b)
        d1 = _line_dist(g1, self.edge_a, self.edge_b)
        ok = np.nonzero((d0 <= 1e3 * self.tol) & (d1 <= 1e3 * self.tol))[0]
        if len(ok) == 0:
            raise ValueError(f"goal={self.goal.tolist()}: does not lie on an edge of an obstacle")
        return int(ok[0])

    # ----------------------------------------------------------------- queries
    @property
    def n_edges(self) -> int:
        return len(self.edge_a)

    @property
    def goal_midpoint(self) -> np.ndarray:
        return 0.5 * (self.goal[0] + self.goal[1])

    @property
    def area(self) -> float:
        xmin, xmax, ymin, ymax = self.bounds
        return (xmax - xmin) * (ymax - ymin)

    def inside(self, points: np.ndarray) -> np.ndarray:
        """Point-in-obstacle (any obstacle); points (..., 2) -> bool (...)."""
        p = np.asarray(points, dtype=float)
        out = np.zeros(p.shape[:-1], dtype=bool)
        for poly in self.obstacles:
            out |= poly.contains(p)
        return out

    def check_free(self, point: Any, name: str = "start") -> np.ndarray:
        """``point`` as an array, or ValueError if it is not finite or lies inside an obstacle."""
        p = np.asarray(point, dtype=float).reshape(-1)
        if p.shape != (2,) or not np.all(np.isfinite(p)):
            raise ValueError(f"{name}={np.asarray(point).tolist()!r}: expected a finite [x, y]")
        if bool(self.inside(p)):
            raise ValueError(f"{name}={p.tolist()}: inside an obstacle")
        return p

    def on_goal(self, points: np.ndarray, tol: float | None = None) -> np.ndarray:
        tol = 1e3 * self.tol if tol is None else tol
        return point_segment_distance(np.asarray(points, dtype=float), self.goal[0], self.goal[1]) <= tol

    def cast(self, origin: np.ndarray, delta: np.ndarray, exclude: np.ndarray | None = None,
             exclude2: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """First boundary crossing of the segments ``origin + tau * delta``, tau in (0, 1].

        Vectorised over M segments (origin, delta: (M, 2)); ``exclude``/``exclude2`` (M,) are edge
        indices (or -1) to ignore, e.g. the edges a contact starts on. Returns (tau (M,), edge (M,)):
        tau = inf and edge = -1 where nothing is hit.
        """
        o = np.asarray(origin, dtype=float)
        d = np.asarray(delta, dtype=float)
        # (E, M) layout: every elementwise operation runs along the M segments (an inner loop
        # over the few edges would cost numpy's per-row overhead several times over)
        ox, oy, dx, dy = o[:, 0], o[:, 1], d[:, 0], d[:, 1]          # (M,)
        ex, ey = self._cast_ex, self._cast_ey                          # (E, 1)
        # the crosses d x e, ao x e, ao x d (ao = a - o) written out component-wise, in place
        # where a temporary can be reused (the (E, M) arrays are what this costs); the same
        # operations in the same order as _cross, so the same numbers
        denom = dx * ey
        denom -= dy * ex
        aox = self._cast_ax - ox
        aoy = self._cast_ay - oy
        tau = aox * ey
        tau -= aoy * ex
        aox *= dy          # aox, aoy are not needed any more: reuse them for ao x d
        aoy *= dx
        aox -= aoy
        with np.errstate(divide="ignore", invalid="ignore"):
            tau /= denom
            s = np.divide(aox, denom, out=aox)
        eps = 1e-12
        valid = np.abs(denom, out=denom) > 1e-300
        valid &= tau > eps
        valid &= tau <= 1.0 + eps
        valid &= s >= -eps
        valid &= s <= 1.0 + eps
        cols = np.arange(len(o))
        for ex_edge in (exclude, exclude2):
            if ex_edge is not None:
                ex_edge = np.asarray(ex_edge)
                some = ex_edge >= 0
                valid[ex_edge[some], cols[some]] = False
        tau = np.where(valid, tau, np.inf)
        edge = np.argmin(tau, axis=0)
        best = tau[edge, cols]
        edge[~np.isfinite(best)] = -1
        return best, edge

    @cached_property
    def diameter(self) -> float:
        xmin, xmax, ymin, ymax = self.bounds
        allv = np.concatenate([p.vertices for p in self.obstacles])
        lo = np.minimum(allv.min(axis=0), [xmin, ymin])
        hi = np.maximum(allv.max(axis=0), [xmax, ymax])
        return float(np.linalg.norm(hi - lo))


def _line_dist(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance of point p to each segment a[i]b[i]."""
    ab = b - a
    s = np.clip(np.sum((p - a) * ab, axis=1) / np.sum(ab * ab, axis=1), 0.0, 1.0)
    return np.linalg.norm(p - (a + s[:, None] * ab), axis=1)


def _check_disjoint(polys: Sequence[Polygon]) -> None:
    for i in range(len(polys)):
        for j in range(i + 1, len(polys)):
            a, b = polys[i].vertices, polys[j].vertices
            hit = segments_intersect(a[:, None], np.roll(a, -1, axis=0)[:, None], b[None],
                                     np.roll(b, -1, axis=0)[None])
            if np.any(hit) or bool(polys[j].contains(a[0])) or bool(polys[i].contains(b[0])):
                raise ValueError(f"obstacles[{i}] and obstacles[{j}] overlap or touch: obstacles must be disjoint")
