"""Stick / slide / corner rules of the generalized damper with friction."""
import math

import numpy as np
import pytest

from puma_uncertainty.peg_in_hole import compliance as cp
from puma_uncertainty.peg_in_hole import paper_setting as ps
from puma_uncertainty.peg_in_hole.geometry import Scene

# a block y <= 0, the goal its top between x = -1 and 1
BLOCK = Scene.from_config({"bounds": [-4, 4, -3, 3], "obstacles": [[[-2, -2], [2, -2], [2, 0], [-2, 0]]],
                           "goal": [[-1, 0], [1, 0]]})


def rest(scene, mu, p0, phi):
    st = cp.MotionState.free(np.array([p0], dtype=float))
    u = np.array([[math.cos(phi), math.sin(phi)]])
    cp.advance(scene, mu, st, u, np.ones(1), np.full(1, np.inf))
    return st.pos[0], int(st.mode[0])


@pytest.mark.parametrize("mu", [0.0, 0.3, 1.0])
def test_stick_iff_inside_friction_cone(mu):
    cone = math.atan(mu)
    for off in (-0.99 * cone, 0.99 * cone, 1.01 * cone + 1e-3, -1.01 * cone - 1e-3):
        pos, mode = rest(BLOCK, mu, (0.0, 1.0), -math.pi / 2 + off)
        inside = abs(off) < cone
        if inside:
            assert mode == cp.STUCK and pos[1] == pytest.approx(0.0, abs=1e-12)
        else:  # slides off the block's end and leaves at the convex corner
            assert mode == cp.ESCAPED


def test_slide_speed_and_time_budget():
    mu, phi = 0.5, -math.pi / 4
    st = cp.MotionState.free(np.array([[0.0, 0.5]]))
    u = np.array([[math.cos(phi), math.sin(phi)]])
    # 0.5 m to the surface at speed 1 takes 0.5*sqrt(2) s, then slide at (|ut| - mu|un|) = 0.3536
    cp.advance(BLOCK, mu, st, u, np.ones(1), np.array([0.5 * math.sqrt(2) + 1.0]))
    assert st.mode[0] == cp.TIME_CONTACT
    np.testing.assert_allclose(st.pos[0], [0.5 + (1 - mu) / math.sqrt(2), 0.0], atol=1e-12)


def test_corners_convex_leave_concave_stick_and_continue():
    s = ps.scene("notch")
    # slide right along the top (mu small), fall into the hole at the convex corner, end in the
    # concave corner at the bottom right: on the goal
    pos, mode = rest(s, 0.1, (-2.0, 0.5), math.radians(-30))
    assert mode == cp.STUCK and s.on_goal(pos[None])[0]
    np.testing.assert_allclose(pos, [0.4, -1.0], atol=1e-9)
    # push down-left into the left wall of the hole: slide down it into the concave corner
    pos, mode = rest(s, 0.1, (0.3, -0.2), math.radians(-150))
    np.testing.assert_allclose(pos, [-0.4, -1.0], atol=1e-9)
    # a shallow concave corner is slid across: V-shaped floor, the slide continues on the next edge
    v = Scene.from_config({"bounds": [-4, 4, -3, 3], "obstacles": [[[-3, -2], [3, -2], [3, 0.3], [0, 0], [-3, 0]]],
                           "goal": [[0, 0], [3, 0.3]]})
    st = cp.MotionState.free(np.array([[-1.0, 0.5]]))
    u = np.array([[math.cos(math.radians(-20)), math.sin(math.radians(-20))]])
    cp.advance(v, 0.1, st, u, np.ones(1), np.full(1, np.inf))
    assert st.mode[0] == cp.STUCK or st.mode[0] == cp.ESCAPED
    assert st.pos[0][0] > 0  # it went past the corner at x = 0


def test_resolve_vertex_rules():
    s = ps.scene("notch")
    # edges (CCW): 4 the hole's bottom (0.4,-1)->(-0.4,-1), 5 its left wall up to (-0.4, 0)
    np.testing.assert_allclose(s.edge_b[5], [-0.4, 0.0])
    assert s.convex_end[5] and not s.convex_end[4]
    a, *_ = cp.resolve_vertex(s, np.array([5]), np.array([[math.cos(-0.5), math.sin(-0.5)]]), 0.2)
    assert a[0] == cp.LEAVE                    # convex corner, command into free space
    a, *_ = cp.resolve_vertex(s, np.array([4]), np.array([[math.cos(-2.0), math.sin(-2.0)]]), 0.2)
    assert a[0] == cp.STICK                    # concave corner pushed into
    a, e, sg, *_ = cp.resolve_vertex(s, np.array([4]), np.array([[math.cos(2.8), math.sin(2.8)]]), 0.2)
    assert a[0] == cp.SLIDE_ON and e[0] == 5 and sg[0] == 1   # up the left wall
    a, e, sg, *_ = cp.resolve_vertex(s, np.array([4]), np.array([[math.cos(2.8), math.sin(2.8)]]), 1.0)
    assert a[0] == cp.STICK                    # ... unless friction holds it


def test_classify_four_outcomes():
    s = ps.scene("notch")
    mu = 0.6
    p0 = np.array([[0.0, 0.5], [-2.0, 1.0], [-1.0, 0.5], [2.0, 0.3], [0.0, 0.5]])
    p1 = np.array([[0.0, -1.5], [-2.0, -1.0], [0.286, -1.032], [3.5, -0.5], [0.0, 0.2]])
    out = cp.classify(s, mu, p0, p1)
    assert out.tolist() == [cp.STICK_GOAL, cp.STICK_ELSEWHERE, cp.SLIDE_TO_GOAL, cp.SLIDE_AWAY, cp.NO_CONTACT]
    assert cp.is_success(out).tolist() == [True, False, True, False, False]


def test_bad_mu():
    with pytest.raises(ValueError, match="mu"):
        cp.check_mu(-0.1)
