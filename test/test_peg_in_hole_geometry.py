"""Polygons, goal edge, casts and point-in-polygon of the peg-in-hole scene."""
import numpy as np
import pytest

from puma_uncertainty.peg_in_hole import paper_setting as ps
from puma_uncertainty.peg_in_hole.geometry import Polygon, Scene, segments_intersect

SQUARE = [[0, 0], [1, 0], [1, 1], [0, 1]]


def cfg(**over):
    c = {"bounds": [-2, 3, -2, 3], "obstacles": [SQUARE], "goal": [[0.2, 0], [0.8, 0]]}
    c.update(over)
    return c


def test_ccw_kept_cw_reversed_and_normals_point_out():
    s = Scene.from_config(cfg(obstacles=[SQUARE[::-1]]))
    assert s.reoriented == (0,)
    assert s.obstacles[0].area > 0
    mid = 0.5 * (s.edge_a + s.edge_b)
    assert not np.any(s.inside(mid + 1e-3 * s.edge_n))
    assert np.all(s.inside(mid - 1e-3 * s.edge_n))


@pytest.mark.parametrize("pts, word", [
    ([[0, 0], [1, 1], [1, 0], [0, 1]], "self-intersecting"),          # bow tie
    ([[0, 0], [2, 0], [2, 2], [1, -1], [0, 2]], "self-intersecting"),  # edge crossing
    ([[0, 0], [1, 0], [2, 0]], "self-intersecting|zero area"),
    ([[0, 0], [1, 0], [1, 0], [0, 1]], "repeated vertex"),
    ([[0, 0], [1, 0]], "at least 3"),
    ([[0, 0], [float("nan"), 0], [0, 1]], "finite"),
])
def test_bad_polygons_refused(pts, word):
    with pytest.raises(ValueError, match=word):
        Polygon.from_points(pts)


def test_non_convex_polygon_and_point_in_polygon():
    s = ps.scene("pocket")
    pts = np.array([[0.0, 0.4], [0.0, -0.5], [2.0, 1.0], [0.0, 1.0], [-1.0, 0.5], [2.0, 0.4]])
    np.testing.assert_array_equal(s.inside(pts), [False, True, True, True, False, True])
    assert s.convex_end.sum() == 6 and (~s.convex_end).sum() == 2  # concave: (1, 0.8), (1, 0)
    assert s.reoriented == ()


def test_goal_must_lie_on_an_obstacle_edge():
    with pytest.raises(ValueError, match="does not lie on an edge"):
        Scene.from_config(cfg(goal=[[0.2, -0.1], [0.8, -0.1]]))
    with pytest.raises(ValueError, match="does not lie on an edge"):
        Scene.from_config(cfg(goal=[[0.2, 0], [1.5, 0]]))   # runs past the edge
    with pytest.raises(ValueError, match="zero length"):
        Scene.from_config(cfg(goal=[[0.2, 0], [0.2, 0]]))
    s = Scene.from_config(cfg())
    assert s.on_goal(np.array([[0.5, 0.0], [0.9, 0.0]])).tolist() == [True, False]


def test_overlapping_obstacles_and_bad_start_refused():
    with pytest.raises(ValueError, match="overlap"):
        Scene.from_config(cfg(obstacles=[SQUARE, [[0.5, 0.5], [2, 0.5], [2, 2], [0.5, 2]]]))
    with pytest.raises(ValueError, match="inside an obstacle"):
        Scene.from_config(cfg(start=[0.5, 0.5]))
    with pytest.raises(ValueError, match="missing key"):
        Scene.from_config({"obstacles": [SQUARE]})


def test_vectorised_cast_matches_pairwise_intersection():
    s = ps.scene("notch")
    rng = np.random.default_rng(3)
    p0 = rng.uniform(-3, 3, (500, 2))
    p1 = rng.uniform(-3, 3, (500, 2))
    tau, edge = s.cast(p0, p1 - p0)
    brute = segments_intersect(p0[:, None], p1[:, None], s.edge_a[None], s.edge_b[None]).any(axis=1)
    np.testing.assert_array_equal(np.isfinite(tau), brute)
    hit = np.isfinite(tau)
    pts = p0[hit] + tau[hit, None] * (p1 - p0)[hit]
    a, b = s.edge_a[edge[hit]], s.edge_b[edge[hit]]
    cross = (b - a)[:, 0] * (pts - a)[:, 1] - (b - a)[:, 1] * (pts - a)[:, 0]
    assert np.max(np.abs(cross)) < 1e-9
    # the first crossing: no edge is crossed earlier along the segment
    short = pts - 1e-7 * (p1 - p0)[hit]
    assert not np.any(np.isfinite(s.cast(p0[hit], short - p0[hit])[0]))


def test_yaml_string_and_file(tmp_path):
    import yaml

    text = yaml.safe_dump(ps.config("notch"))
    a = Scene.from_yaml(text)
    f = tmp_path / "g.yaml"
    f.write_text(text)
    b = Scene.from_yaml(str(f))
    np.testing.assert_array_equal(a.edge_a, b.edge_a)
    assert a.to_config()["goal"] == ps.NOTCH["goal"]
    with pytest.raises(FileNotFoundError):
        Scene.from_yaml(str(tmp_path / "missing.yaml"))
    with pytest.raises(ValueError):
        Scene.from_yaml("obstacles: [")
