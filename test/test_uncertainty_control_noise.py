"""Control uncertainty: eq. 1 increments, eq. 3 density, eq. 4 variance, the classical cone."""
import math

import numpy as np
import pytest
from scipy import integrate, stats

from puma_uncertainty.uncertainty.control_noise import (
    ControlModel,
    UniformConeModel,
    ball_projection_cdf,
    ball_projection_pdf,
    control_density,
    control_variance,
    measured_variance,
)
from puma_uncertainty.uncertainty.sensor import SensorModel

ALPHA = 1e-3  # two-sided: each bound at ALPHA and 1 - ALPHA


def chi2_ok(samples: np.ndarray, var: float, known_mean: float | None = 0.0) -> bool:
    """Sample variance of ``samples`` consistent with ``var`` (normal theory, two-sided)."""
    x = np.asarray(samples, dtype=float)
    if known_mean is None:
        dof, ss = x.size - 1, np.sum((x - x.mean()) ** 2)
    else:
        dof, ss = x.size, np.sum((x - known_mean) ** 2)
    stat = ss / var
    return stats.chi2.ppf(ALPHA, dof) <= stat <= stats.chi2.ppf(1.0 - ALPHA, dof)


def accumulate(model, n_paths: int, step: float, n_steps: int, direction, rng, record):
    """Sum of model.perturb over straight commanded increments; deviations at the recorded steps."""
    d = np.asarray(direction, dtype=float) / np.linalg.norm(direction)
    inc = np.tile(step * d, (n_paths, 1))
    total = np.zeros_like(inc)
    out = {}
    for k in range(1, n_steps + 1):
        total += model.perturb(inc, rng)
        if k in record:
            out[k] = total - k * inc
    return out


SIGMA_M = 0.02  # m^(1/2)
STEP = 0.005    # m of commanded path per increment


@pytest.fixture(scope="module")
def deviations():
    rng = np.random.default_rng(20240501)
    return accumulate(ControlModel(SIGMA_M), 20000, STEP, 100, [1.0, 2.0, -0.5], rng, {10, 40, 100})


@pytest.mark.parametrize("k", [10, 40, 100])
def test_accumulated_variance_is_sigma_m_squared_times_path_length(deviations, k):
    s = k * STEP
    dev = deviations[k]
    for axis in range(3):
        assert chi2_ok(dev[:, axis], SIGMA_M**2 * s), (k, axis, dev[:, axis].var(), SIGMA_M**2 * s)
    # The bound has power: 10 % too much variance is rejected.
    assert not chi2_ok(dev[:, 0], 1.1 * SIGMA_M**2 * s)
    assert not chi2_ok(dev[:, 0], 0.9 * SIGMA_M**2 * s)


def test_accumulated_deviation_is_normal_and_axes_independent(deviations):
    dev = deviations[100]
    z = dev / math.sqrt(SIGMA_M**2 * 100 * STEP)
    for axis in range(3):
        assert stats.kstest(z[:, axis], "norm").pvalue > ALPHA
    # Uncorrelated axes: Fisher z of the sample correlation within 3.3 standard errors.
    r = np.corrcoef(dev.T)
    n = dev.shape[0]
    for i, j in [(0, 1), (0, 2), (1, 2)]:
        assert abs(np.arctanh(r[i, j])) * math.sqrt(n - 3) < stats.norm.ppf(1 - ALPHA / 2)


def test_per_axis_sigma_m_and_variance():
    sig = [0.01, 0.03]
    model = ControlModel(sig)
    rng = np.random.default_rng(7)
    dev = accumulate(model, 20000, 0.01, 30, [0.0, 1.0], rng, {30})[30]
    for axis in range(2):
        assert chi2_ok(dev[:, axis], sig[axis] ** 2 * 0.3)
    np.testing.assert_allclose(model.variance(0.3), np.square(sig) * 0.3)
    np.testing.assert_allclose(ControlModel(0.02).variance([1.0, 2.0], dim=3), [[4e-4] * 3, [8e-4] * 3])
    np.testing.assert_allclose(control_variance(2.0, 0.02), 8e-4)


def test_single_increment_is_exact_for_a_long_step():
    # One increment of length 0.5 m has the same law as 100 of 5 mm: eq. 1 has constant coefficients.
    rng = np.random.default_rng(3)
    inc = np.tile([0.3, 0.4, 0.0], (20000, 1))
    dev = ControlModel(SIGMA_M).perturb(inc, rng) - inc
    for axis in range(3):
        assert chi2_ok(dev[:, axis], SIGMA_M**2 * 0.5)


def test_eq3_density_is_the_normal_density():
    q_c, s = 0.4, 0.25
    x = np.linspace(0.3, 0.5, 7)
    np.testing.assert_allclose(control_density(x, q_c, s, SIGMA_M),
                               stats.norm.pdf(x, q_c, SIGMA_M * math.sqrt(s)), rtol=1e-12)
    total, _ = integrate.quad(lambda q: float(control_density(q, q_c, s, SIGMA_M)), -np.inf, np.inf)
    assert total == pytest.approx(1.0, abs=1e-9)
    # Vector case with diagonal sigma_m: the product over axes.
    q = np.array([[0.1, 0.2], [0.0, 0.0]])
    expect = stats.norm.pdf(q[:, 0], 0.1, 0.01 * math.sqrt(s)) * stats.norm.pdf(q[:, 1], 0.15, 0.02 * math.sqrt(s))
    np.testing.assert_allclose(control_density(q, [0.1, 0.15], s, [0.01, 0.02]), expect, rtol=1e-12)


def test_eq4_measured_variance_against_simulated_sensing():
    sigma_c = 1e-3
    rng = np.random.default_rng(11)
    inc = np.tile([0.2, 0.0], (20000, 1))
    qm = ControlModel(SIGMA_M).perturb(inc, rng)
    measured = SensorModel(sigma_c).sample(qm, rng)
    var = measured_variance(0.2, sigma_c, SIGMA_M)
    assert var == pytest.approx(sigma_c**2 + SIGMA_M**2 * 0.2)
    for axis in range(2):
        assert chi2_ok(measured[:, axis] - inc[:, axis], var)
    np.testing.assert_allclose(measured_variance([0.0, 1.0], [1e-3, 2e-3], 0.01),
                               [[1e-6, 4e-6], [1e-4 + 1e-6, 1e-4 + 4e-6]])


# --------------------------------------------------------------------------- the cone


REF = 0.2  # m


@pytest.fixture(scope="module")
def cone_run():
    """20000 straight moves along x, 40 increments of 5 mm: positions at L/2 and L."""
    cone = UniformConeModel.matched(SIGMA_M, REF, dim=3)
    rng = np.random.default_rng(99)
    return cone, accumulate(cone, 20000, REF / 40, 40, [1.0, 0.0, 0.0], rng, {20, 40})


def test_matched_cone_epsilon():
    assert UniformConeModel.matched(SIGMA_M, REF, dim=3).epsilon == pytest.approx(SIGMA_M * math.sqrt(5 / REF))
    assert UniformConeModel.matched(SIGMA_M, REF, dim=2).epsilon == pytest.approx(SIGMA_M * math.sqrt(4 / REF))


def test_cone_has_the_matched_second_moment_at_the_reference_length(cone_run):
    _cone, dev = cone_run
    # Normal-theory chi-square bounds are conservative here: the ball projection has kurtosis < 3.
    for axis in range(3):
        assert chi2_ok(dev[40][:, axis], SIGMA_M**2 * REF)
    # ... but it grows like L^2, not like L: at L/2 a quarter, not a half.
    assert chi2_ok(dev[20][:, 1], SIGMA_M**2 * REF / 4)
    assert not chi2_ok(dev[20][:, 1], SIGMA_M**2 * REF / 2)


def test_cone_lateral_distribution_is_a_ball_projection_not_normal(cone_run):
    cone, dev = cone_run
    lateral = dev[40][:, 1]
    scale = REF * cone.epsilon
    assert np.max(np.abs(lateral)) <= scale * (1 + 1e-12)
    assert stats.kstest(lateral / scale, lambda x: ball_projection_cdf(x, 3)).pvalue > ALPHA
    sd = math.sqrt(SIGMA_M**2 * REF)
    assert stats.kstest(lateral / sd, "norm").pvalue < 1e-6
    # Every move stays on one ray of the cone: the deviation is proportional to the path length.
    np.testing.assert_allclose(dev[40], 2.0 * dev[20], rtol=1e-9, atol=1e-15)


def test_ball_projection_density():
    for dim in (1, 2, 3, 5):
        total, _ = integrate.quad(lambda x: float(ball_projection_pdf(x, dim)), -1, 1)
        var, _ = integrate.quad(lambda x: x * x * float(ball_projection_pdf(x, dim)), -1, 1)
        assert total == pytest.approx(1.0, abs=1e-9)
        assert var == pytest.approx(1.0 / (dim + 2), abs=1e-9)
    x = np.linspace(-1, 1, 9)
    np.testing.assert_allclose(ball_projection_cdf(x, 3), 0.5 + 0.75 * x - 0.25 * x**3, atol=1e-12)


def test_cone_redraws_on_turn_and_on_begin_move():
    cone = UniformConeModel(0.1)
    rng = np.random.default_rng(5)
    a = cone.perturb(np.array([0.01, 0.0, 0.0]), rng)
    b = cone.perturb(np.array([0.02, 0.0, 0.0]), rng)  # same direction, longer: same u
    np.testing.assert_allclose(b - [0.02, 0, 0], 2 * (a - [0.01, 0, 0]), rtol=1e-12)
    c = cone.perturb(np.array([0.0, 0.01, 0.0]), rng)  # turned by 90 degrees: a new u
    assert not np.allclose(c - [0, 0.01, 0], a - [0.01, 0, 0])
    d = cone.perturb(np.array([0.0, 0.01, 0.0]), rng)
    np.testing.assert_allclose(d, c, rtol=1e-12)
    cone.begin_move(rng)
    e = cone.perturb(np.array([0.0, 0.01, 0.0]), rng)
    assert not np.allclose(e, c)
    assert np.linalg.norm(e - [0, 0.01, 0]) <= 0.1 * 0.01 + 1e-15
    np.testing.assert_array_equal(cone.perturb(np.zeros(3), rng), np.zeros(3))


# --------------------------------------------------------------------------- bad input


@pytest.mark.parametrize("bad", [-0.1, float("nan"), float("inf"), "x", [0.1, -0.2], [[0.1]], True])
def test_bad_sigma_m(bad):
    with pytest.raises(ValueError, match="sigma_m"):
        ControlModel(bad)


def test_bad_control_inputs():
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="dq_c"):
        ControlModel([0.1, 0.2]).perturb(np.zeros(3), rng)
    with pytest.raises(ValueError, match="dq_c"):
        ControlModel(0.1).perturb(np.array([np.nan, 0.0]), rng)
    with pytest.raises(ValueError, match="rng"):
        ControlModel(0.1).perturb(np.zeros(2), 42)
    with pytest.raises(ValueError, match="path_length"):
        ControlModel(0.1).variance(-1.0)
    with pytest.raises(ValueError, match="path_length"):
        control_density(0.0, 0.0, 0.0, 0.1)
    with pytest.raises(ValueError, match="sigma_c"):
        measured_variance(1.0, -1e-3, 0.1)
    with pytest.raises(ValueError, match="epsilon"):
        UniformConeModel(1.5)
    with pytest.raises(ValueError, match="epsilon"):
        UniformConeModel(-0.1)
    with pytest.raises(ValueError, match="reference_length"):
        UniformConeModel.matched(0.1, 0.0)
    with pytest.raises(ValueError, match="dim"):
        UniformConeModel.matched(0.1, 1.0, dim=0)
