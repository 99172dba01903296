"""The round tool's fixture and configuration space (peg_in_hole.round_tool)."""
import math

import numpy as np
import pytest
from shapely.geometry import Point
from shapely.geometry import Polygon as ShapelyPolygon

from puma_uncertainty.peg_in_hole import paper_setting as ps
from puma_uncertainty.peg_in_hole import round_tool
from puma_uncertainty.peg_in_hole.trials import PegModel, open_loop_trials

R = 0.2  # puma_sim's tool (10 mm) at PlaneMap's default 0.05 m per plan unit


def test_the_notch_fixture_is_the_obstacle_shrunk_by_the_tool_radius():
    v = round_tool.fixture(ps.scene("notch").obstacles[0], R)
    expected = {(-2.8, -1.8), (-2.8, -0.2), (-0.6, -0.2), (-0.6, -1.2), (0.6, -1.2), (0.6, -0.2), (2.8, -0.2),
                (2.8, -1.8)}
    assert {tuple(np.round(p, 9) + 0.0) for p in v} == expected


def test_a_part_thinner_than_the_tool_is_refused():
    scene = ps.scene("pocket")
    pocket = scene.obstacles[0]  # its lip is 0.4 thick: at r = 0.2 the shrink removes it
    with pytest.raises(ValueError, match="thinner than the tool's diameter 0.4"):
        round_tool.fixture(pocket, R)
    d = 0.125  # puma_sim's tool at 0.08 m per plan unit: the lip stays, 0.15 thick
    lip = round_tool.fixture(pocket, d)
    # a right-angled polygon offset inwards by d: A - P d + (convex - reflex corners) d^2
    n_convex = int(np.sum(scene.convex_end))
    expected = pocket.area - float(np.sum(scene.edge_len)) * d + (2 * n_convex - len(lip)) * d ** 2
    assert len(lip) == 8 and ShapelyPolygon(lip).area == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize("radius", [-0.1, float("nan"), "0.2"])
def test_bad_radius_refused(radius):
    with pytest.raises(ValueError, match="radius"):
        round_tool.configuration_space(ps.scene("notch"), radius)


def test_zero_radius_is_the_scene_itself():
    scene = ps.scene("pocket")
    assert round_tool.configuration_space(scene, 0.0) is scene


@pytest.mark.parametrize("name, radius", [("notch", R), ("pocket", 0.125)])
def test_the_configuration_space_is_the_points_within_the_radius_of_the_fixture(name, radius):
    """Independent reference: the Minkowski sum's definition, distance to the fixture < r (shapely's
    distance), on a grid over the scene; points within the chords' sagitta of the arc are left out."""
    scene = ps.scene(name)
    c = round_tool.configuration_space(scene, radius)
    fix = ShapelyPolygon(round_tool.fixture(scene.obstacles[0], radius))
    xmin, xmax, ymin, ymax = scene.bounds
    g = np.stack(np.meshgrid(np.linspace(xmin, xmax, 241), np.linspace(ymin, ymax, 181)), -1).reshape(-1, 2)
    dist = np.array([fix.distance(Point(p)) for p in g])
    sure = np.abs(dist - radius) > 2e-3 * radius
    np.testing.assert_array_equal(c.inside(g)[sure], dist[sure] < radius)
    # the C-obstacle is the planned one but for the convex corners: never larger, and the same
    # along the edges (the goal, between concave corners, is kept exactly)
    assert not np.any(c.inside(g) & ~scene.inside(g))
    lost = ShapelyPolygon(scene.obstacles[0].vertices).area - c.obstacles[0].area
    n_convex = int(np.sum(scene.convex_end))
    # each right-angled convex corner loses (1 - pi/4) r^2 to the arc, and the chords' segments
    theta = math.pi / 2 / round_tool.ARC_SEGMENTS
    per_corner = (1 - math.pi / 4) * radius ** 2 + round_tool.ARC_SEGMENTS * radius ** 2 / 2 * (theta - math.sin(theta))
    assert lost == pytest.approx(n_convex * per_corner, rel=1e-9)
    np.testing.assert_array_equal(c.goal, scene.goal)
    np.testing.assert_array_equal(c.start, scene.start)
    assert c.bounds == scene.bounds and c.name == scene.name


def test_the_rounded_rim_lets_a_peg_slide_in_where_the_sharp_one_sticks():
    """Noise free, straight at the goal (64 deg down, 26 deg off the top face's normal: inside the
    friction cone of mu = 0.6, 31 deg): the peg meets the top face 0.1 left of the rim.  On the
    sharp notch it sticks there; on the tool's C-space that point lies on the rim's arc, whose
    normal is turned 30 deg more, so it slides off into the hole and sticks on the goal."""
    scene = ps.scene("notch")
    model = PegModel(sigma_0=0.0, sigma_m=0.0, mu=ps.PAPER_MU)
    phi = math.atan2(-2.5, 1.2)
    start = np.array([-0.5 - 1.5 / math.tan(-phi), 1.5])  # reaches y = 0 at x = -0.5
    sharp = open_loop_trials(scene, model, start, np.array([phi]), 1, 0)
    rounded = open_loop_trials(round_tool.configuration_space(scene, R), model, start, np.array([phi]), 1, 0)
    np.testing.assert_allclose(sharp.final[0], [-0.5, 0.0], atol=1e-9)
    assert not sharp.success[0] and rounded.success[0]


def test_a_sharp_convex_corner_is_kept_not_refused():
    """A 16-degree spike (mitre ratio 7.2, past shapely's default limit of 5, which would bevel it back
    and lose 1.7e-3 of area) is no lost part."""
    from puma_uncertainty.peg_in_hole.geometry import Polygon

    tip = (4 * math.cos(math.radians(5)), 4 * math.sin(math.radians(5)))
    spike = Polygon.from_points([[0, -1], [1, -1], [1, 0], tip, [0, 1]])[0]
    shrunk = ShapelyPolygon(round_tool.fixture(spike, 0.05))
    assert shrunk.buffer(0.05, join_style="mitre", mitre_limit=1e9).symmetric_difference(
        ShapelyPolygon(spike.vertices)).area < 1e-9
