"""The simulation's control: damped least squares and joint limits (sim.resolved_rate), the generalized damper
(sim.damper), the set-point's inlined SDE step (sim.setpoint)."""
import math

import numpy as np
import pytest
from scipy import stats

from puma_uncertainty.sim.damper import ContactPatch, damper_velocity
from puma_uncertainty.sim.quaternions import quaternion_error
from puma_uncertainty.sim.resolved_rate import ResolvedRateController, dls_pinv
from puma_uncertainty.sim.setpoint import NormalStream, ToolSetpoint
from puma_uncertainty.uncertainty.control_noise import ControlModel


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


def test_the_setpoints_sde_step_is_control_model_perturb_bit_for_bit():
    """The simulation's inlined eq. 1 step (sim.setpoint, normals drawn in blocks) is
    ControlModel.perturb of the same displacement on the same generator, step after step."""
    sigma, period = 3e-3, 0.004
    v = (0.025, -0.05, 0.0125)
    sp = ToolSetpoint()
    sp.start_at(np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]))
    normals = NormalStream(np.random.default_rng(5), block=7)   # blocks that split the draws of three
    reference, rng = np.zeros(3), np.random.default_rng(5)
    for _ in range(20):
        sp.advance(v, v, period, False, sigma, None, normals)
        reference = reference + ControlModel(sigma).perturb(np.array(v) * period, rng)
    assert np.array_equal(np.array(sp.position), reference)
    assert sp.path_length == pytest.approx(20 * period * math.sqrt(sum(x * x for x in v)), rel=1e-12)


def test_an_aimed_command_ends_where_eq7_puts_it():
    """``aimed``: a command's error is drawn when it takes effect and scaled so that after its
    path length L it is sigma_m^2 L per axis away from the commanded end (chi-square over 400
    commands), moving in a straight line meanwhile."""
    sigma, period, duration = 0.05, 0.004, 0.4
    v = np.array([0.08, 0.0, 0.0])
    rng, ends = np.random.default_rng(11), []
    for _ in range(400):
        sp = ToolSetpoint()
        sp.start_at(np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]))
        sp.command(v, np.zeros(3), 10**6)
        sp.v_eff = tuple(v)
        sp.aim_command(sigma, duration, rng.standard_normal(3).tolist())
        path = []
        for _ in range(int(round(duration / period))):
            sp.advance(sp.motion(), sp.v_eff, period, False, None, None, None)
            path.append(list(sp.position))
        path = np.array(path)
        assert np.allclose(np.cross(path[1:], path[-1]), 0.0, atol=1e-15)   # a straight line
        ends.append(path[-1] - v * duration)
    length = 0.08 * duration
    chi2 = float(np.sum(np.array(ends) ** 2) / (sigma**2 * length))
    dof = 3 * 400
    assert stats.chi2.ppf(0.001, dof) < chi2 < stats.chi2.ppf(0.999, dof)
