"""sim.control: damped least squares, joint limits, the generalized damper; the inlined SDE step."""
import math

import numpy as np
import pytest

from puma_uncertainty.sim.control import (ContactPatch, ResolvedRateController, damper_velocity, dls_pinv,
                                          quaternion_error)
from puma_uncertainty.uncertainty.control import ControlModel


def test_dls_is_the_inverse_away_from_singularities():
    rng = np.random.default_rng(1)
    j = rng.standard_normal((6, 6)) + 3 * np.eye(6)
    assert np.allclose(dls_pinv(j, 0.05, 0.05) @ j, np.eye(6), atol=1e-12)


def test_dls_shortcut_equals_the_svd_formula():
    # Square Jacobians take the LU shortcut where the Frobenius bound allows it; the SVD formula
    # of the docstring must give the same matrix on both sides of the threshold.
    rng = np.random.default_rng(2)
    for scale in (1.0, 0.2, 0.06, 0.04, 0.01):
        u, _ = np.linalg.qr(rng.standard_normal((6, 6)))
        v, _ = np.linalg.qr(rng.standard_normal((6, 6)))
        s = np.array([2.0, 1.5, 1.0, 0.7, 0.3, scale])
        j = u @ np.diag(s) @ v.T
        lam2 = 0.05**2 * (1 - (scale / 0.05) ** 2) if scale < 0.05 else 0.0
        expected = v @ np.diag(s / (s * s + lam2)) @ u.T
        assert np.allclose(dls_pinv(j, 0.05, 0.05), expected, rtol=0, atol=1e-9 * np.abs(expected).max())


def test_dls_bounds_the_inverse_near_a_singularity():
    j = np.diag([1.0, 1.0, 1.0, 1.0, 1.0, 1e-9])
    inv = dls_pinv(j, damping=0.05, threshold=0.05)
    # s / (s^2 + lambda^2) <= 1 / (2 lambda)
    assert np.max(np.abs(inv)) <= 1.0 / (2 * 0.05 * math.sqrt(1 - (1e-9 / 0.05) ** 2)) + 1e-9
    assert inv[0, 0] == pytest.approx(1.0 / (1.0 + 0.05**2 * (1 - (1e-9 / 0.05) ** 2)))


def test_quaternion_error_recovers_a_rotation():
    angle = 0.3
    target = (0.0, 0.0, math.sin(angle / 2), math.cos(angle / 2))
    assert np.allclose(quaternion_error(target, (0.0, 0.0, 0.0, 1.0)), (0.0, 0.0, angle))
    assert np.allclose(quaternion_error(target, target), 0.0)


def test_limits_keep_direction_and_joint_range():
    ctl = ResolvedRateController([-1.0] * 6, [1.0] * 6, [1.0] * 6, limit_margin=0.0)
    out = ctl.limit([0.0] * 6, [4.0, 2.0, 0.0, 0.0, 0.0, 0.0], 0.01)
    assert out[:2] == pytest.approx([1.0, 0.5]) and ctl.saturated
    out = ctl.limit([0.999] + [0.0] * 5, [1.0] + [0.0] * 5, 0.01)
    assert 0.999 + out[0] * 0.01 <= 1.0 + 1e-15
    out = ctl.limit([1.01] + [0.0] * 5, [0.0] * 6, 0.01)   # outside: brought back in
    assert out[0] < 0.0


def patch(normal, force=0.0):
    n = np.asarray(normal, dtype=float)
    return ContactPatch(n / np.linalg.norm(n), force)


def test_damper_free_and_leave():
    v = np.array([0.01, 0.0, 0.0])
    assert damper_velocity(v, [], 0.3, 1e-3)[1] == "free"
    out, state = damper_velocity(v, [patch([1, 0, 0], 0.0)], 0.3, 1e-3)
    assert state == "leave" and np.allclose(out, v)


@pytest.mark.parametrize("deg", [0.0, 10.0, 16.0])
def test_damper_sticks_inside_the_friction_cone(deg):
    mu = 0.3  # atan(0.3) = 16.7 deg
    th = math.radians(deg)
    v = 0.02 * np.array([math.cos(th), math.sin(th), 0.0])
    out, state = damper_velocity(v, [patch([-1, 0, 0], 0.0)], mu, 1e-3)
    assert state == "stick"
    assert out[1] == 0.0 and out[2] == 0.0      # no tangential motion
    assert out[0] == pytest.approx(v[0])        # the normal push regulates the force
    # at the steady-state force v_in / A the normal motion stops
    out, _ = damper_velocity(v, [patch([-1, 0, 0], v[0] / 1e-3)], mu, 1e-3)
    assert np.allclose(out, 0.0, atol=1e-15)


@pytest.mark.parametrize("deg", [20.0, 45.0, 80.0])
def test_damper_slides_outside_the_friction_cone(deg):
    mu = 0.3
    th = math.radians(deg)
    v = 0.02 * np.array([math.cos(th), math.sin(th), 0.0])
    out, state = damper_velocity(v, [patch([-1, 0, 0], v[0] / 1e-3)], mu, 1e-3)
    assert state == "slide"
    assert out[0] == pytest.approx(0.0, abs=1e-15)
    assert out[1] == pytest.approx(0.02 * (math.sin(th) - mu * math.cos(th)))


def test_damper_corner_sticks():
    v = np.array([0.02, 0.02, 0.0])
    out, state = damper_velocity(v, [patch([-1, 0, 0], 0.0), patch([0, -1, 0], 0.0)], 0.3, 1e-3)
    assert state == "stick"


def test_inlined_sde_step_is_control_model_perturb_bit_for_bit():
    sigma = 3e-3
    dq = np.array([1e-4, -2e-4, 0.5e-4])
    a = ControlModel(sigma).perturb(dq, np.random.default_rng(5))
    # the simulation's float version (simulation.PumaSimulation._control)
    dx, dy, dz = dq.tolist()
    ds = math.sqrt(dx * dx + dy * dy + dz * dz)
    k = sigma * math.sqrt(ds)
    xi = np.random.default_rng(5).standard_normal(3).tolist()
    b = np.array([dx + k * xi[0], dy + k * xi[1], dz + k * xi[2]])
    assert np.array_equal(a, b)
