"""sim.fixture_poses: the bodies of a fixture and the prisms' triangles; markers' bad input."""
from __future__ import annotations

import math

import numpy as np
import pytest
from std_msgs.msg import Header

from puma_uncertainty.ros.markers import peg_in_hole_markers, velocity_profile_markers
from puma_uncertainty.sim.fixture_poses import fixture_bodies, prism_triangles
from puma_uncertainty.sim.fixtures import BoxFixture, PrismFixture, notch_polygon, polygon_area


def test_a_turned_box_is_one_body_half_its_height_below_its_top():
    (body,) = fixture_bodies(BoxFixture("block", (0.1, 0.2, 0.05), (0.8, -0.1, 0.4), yaw=math.pi / 2))
    assert np.allclose(body.position, [0.8, -0.1, 0.375], atol=1e-15)
    assert np.allclose(body.orientation, [0, 0, math.sqrt(0.5), math.sqrt(0.5)], atol=1e-15)
    assert np.array_equal(body.geometry, [0.05, 0.1, 0.025])


def test_the_prisms_cover_the_polygon_and_face_outwards():
    hole = PrismFixture("hole", tuple(map(tuple, notch_polygon())), 0.15, (0.6, 0.25, 0.5), yaw=0.3)
    bodies = fixture_bodies(hole)
    assert len(bodies) == len(notch_polygon()) - 2  # ear clipping: k - 2 triangles
    area = 0.0
    for body in bodies:
        tris = prism_triangles(body.geometry)
        assert tris.shape == (8, 3, 3)
        centre = body.geometry.mean(axis=0)
        for tri in tris:
            normal = np.cross(tri[1] - tri[0], tri[2] - tri[0])
            assert normal @ (tri.mean(axis=0) - centre) > 0  # outwards
        area += polygon_area(tris[0][:, :2])
        assert np.allclose(body.geometry[:3, 2], 0.075) and np.allclose(body.geometry[3:, 2], -0.075)
    assert math.isclose(area, polygon_area(notch_polygon()), rel_tol=1e-12)
    with pytest.raises(ValueError, match="expected a"):
        prism_triangles(np.zeros((4, 3)))


def test_markers_refuse_mismatched_lengths():
    with pytest.raises(ValueError, match="sigmas: expected one per waypoint"):
        peg_in_hole_markers(np.zeros((3, 2)), [0.1, 0.2], np.zeros((2, 2)), Header())
    with pytest.raises(ValueError, match="s and v"):
        velocity_profile_markers(np.zeros(3), np.array([0, 0, -1.0]), np.arange(3.0), np.arange(2.0), 1.0, 0.1,
                                 0.25, Header())
