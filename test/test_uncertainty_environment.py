"""Environment uncertainty: eq. 5 along the segment sensed point -> nominal point."""
import math

import numpy as np
import pytest
from scipy import stats

from puma_uncertainty.uncertainty.environment import (
    EnvironmentModel,
    EnvironmentSigma,
    path_integral_sigma_w2,
    segment_integral_sigma_w2,
)

ALPHA = 1e-3
SENSED = np.array([0.4, -0.1, 0.3])


def chi2_ok(samples: np.ndarray, var: float) -> bool:
    x = np.asarray(samples, dtype=float)
    stat = np.sum(x**2) / var
    return stats.chi2.ppf(ALPHA, x.size) <= stat <= stats.chi2.ppf(1 - ALPHA, x.size)


def test_constant_sigma_w_closed_form():
    env = EnvironmentModel(2e-3, 0.01, sensed_point=SENSED)
    nominal = SENSED + np.array([0.3, 0.0, -0.4])  # 0.5 m away
    assert env.offset_variance(nominal) == pytest.approx(4e-6 + 1e-4 * 0.5, rel=1e-14)
    assert env.offset_variance(SENSED) == pytest.approx(4e-6)
    assert EnvironmentModel(2e-3).offset_variance(nominal) == pytest.approx(4e-6)


def test_distance_dependent_sigma_w_against_its_path_integral():
    a, b = 0.005, 0.04  # sigma_w = a + b ||q - sensed||, [m^(1/2)], [m^(-1/2)]
    env = EnvironmentModel(1e-3, lambda q: a + b * np.linalg.norm(q - SENSED), sensed_point=SENSED)
    for offset in ([0.3, 0.0, -0.4], [0.0, 0.05, 0.0], [-0.6, 0.2, 0.1]):
        nominal = SENSED + np.array(offset)
        L = float(np.linalg.norm(offset))
        exact = 1e-6 + a * a * L + a * b * L**2 + b * b * L**3 / 3
        assert env.offset_variance(nominal) == pytest.approx(exact, rel=1e-9)
    batch = SENSED + np.array([[0.3, 0.0, -0.4], [0.0, 0.0, 0.0]])
    np.testing.assert_allclose(env.offset_variance(batch),
                               [1e-6 + a * a * 0.5 + a * b * 0.25 + b * b * 0.125 / 3, 1e-6], rtol=1e-9)


def test_height_dependent_sigma_w():
    # sigma_w = c (1 + z / h0): knowledge degrades with height; along a segment z is linear in s.
    c, h0 = 0.01, 0.2
    start, end = np.array([0.0, 0.0, 0.0]), np.array([0.3, 0.0, 0.4])
    value = segment_integral_sigma_w2(start, end, lambda q: c * (1 + q[2] / h0))
    L, dz = 0.5, 0.4
    # integral_0^L c^2 (1 + dz s / (L h0))^2 ds
    k = dz / (L * h0)
    exact = c * c * (L + k * L**2 + k * k * L**3 / 3)
    assert value == pytest.approx(exact, rel=1e-10)


def test_path_integral_is_additive():
    sig = EnvironmentSigma(lambda q: 0.01 + 0.05 * q[:, 0] ** 2, vectorized=True)
    pts = np.array([[0.0, 0.0], [0.2, 0.1], [0.5, 0.1], [0.5, -0.3]])
    cum = path_integral_sigma_w2(pts, sig)
    assert cum[0] == 0.0
    parts = [segment_integral_sigma_w2(pts[j], pts[j + 1], sig) for j in range(3)]
    np.testing.assert_allclose(np.diff(cum), parts, rtol=1e-12)
    mid = np.array([0.35, 0.1])
    split = segment_integral_sigma_w2(pts[1], mid, sig) + segment_integral_sigma_w2(mid, pts[2], sig)
    assert split == pytest.approx(parts[1], rel=1e-10)
    np.testing.assert_allclose(path_integral_sigma_w2(pts, 0.02),
                               0.02**2 * np.concatenate([[0], np.cumsum([math.hypot(0.2, 0.1), 0.3, 0.4])]))


def test_sampled_offsets_have_the_variance_and_are_normal():
    env = EnvironmentModel(1e-3, lambda q: 0.005 + 0.04 * np.linalg.norm(q - SENSED), sensed_point=SENSED)
    nominal = SENSED + np.array([0.3, 0.0, -0.4])
    var = env.offset_variance(nominal)
    rng = np.random.default_rng(8)
    offsets = np.array([env.sample_offset(nominal, rng) for _ in range(3000)])
    for axis in range(3):
        assert chi2_ok(offsets[:, axis], var)
        assert not chi2_ok(offsets[:, axis], 1.15 * var)
        assert stats.kstest(offsets[:, axis] / math.sqrt(var), "norm").pvalue > ALPHA
    batch = env.sample_offset(np.tile(nominal, (3000, 1)), rng)
    assert batch.shape == (3000, 3)
    assert chi2_ok(batch.ravel(), var)


def test_environment_sigma_gradient():
    f = EnvironmentSigma(lambda q: 0.01 + 0.5 * q[0] ** 2 + 0.1 * q[1])
    q = np.array([[0.2, 0.1], [-0.3, 0.4]])
    np.testing.assert_allclose(f.gradient(q), [[0.2, 0.1], [-0.3, 0.1]], rtol=1e-7)
    g = EnvironmentSigma(lambda q: 0.01 + 0.5 * q[:, 0] ** 2, vectorized=True,
                         derivative=lambda q: np.stack([q[:, 0], 0 * q[:, 1]], axis=1))
    np.testing.assert_allclose(g.gradient(q), [[0.2, 0.0], [-0.3, 0.0]])
    np.testing.assert_allclose(g(q), [0.03, 0.055])
    np.testing.assert_array_equal(EnvironmentSigma(0.2).gradient(q), np.zeros((2, 2)))


# --------------------------------------------------------------------------- bad input


@pytest.mark.parametrize("bad", [-1e-3, float("nan"), float("inf"), "small", None])
def test_bad_sigma_w0(bad):
    with pytest.raises(ValueError, match="sigma_w0"):
        EnvironmentModel(bad)


@pytest.mark.parametrize("bad", [-0.01, float("nan"), "wide", [0.1, 0.2], None])
def test_bad_sigma_w(bad):
    with pytest.raises(ValueError, match="sigma_w"):
        EnvironmentModel(1e-3, bad, sensed_point=SENSED)


def test_sigma_w_values_are_checked_at_evaluation():
    env = EnvironmentModel(1e-3, lambda q: 0.01 - 0.1 * np.linalg.norm(q - SENSED), sensed_point=SENSED)
    with pytest.raises(ValueError, match=r"sigma_w\(q\).*-0\.0"):
        env.offset_variance(SENSED + np.array([0.5, 0.0, 0.0]))
    nan_env = EnvironmentModel(1e-3, lambda q: float("nan"), sensed_point=SENSED)
    with pytest.raises(ValueError, match="sigma_w"):
        nan_env.offset_variance(SENSED + 0.1)
    vec = EnvironmentSigma(lambda q: np.linalg.norm(q), vectorized=True)  # not really vectorized
    with pytest.raises(ValueError, match="sigma_w.*shape"):
        vec(np.ones((4, 3)))
    with pytest.raises(ValueError, match="sigma_w"):
        EnvironmentSigma(lambda q: [1.0, 2.0])(np.ones(3))


def test_bad_points():
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="sensed_point"):
        EnvironmentModel(1e-3, 0.01)
    env = EnvironmentModel(1e-3, 0.01, sensed_point=SENSED)
    with pytest.raises(ValueError, match="nominal"):
        env.offset_variance(np.zeros(2))
    with pytest.raises(ValueError, match="nominal"):
        env.offset_variance(np.array([0.0, np.inf, 0.0]))
    with pytest.raises(ValueError, match="rng"):
        env.sample_offset(SENSED, "seed")
    with pytest.raises(ValueError, match="sensed_point"):
        EnvironmentModel(1e-3, 0.01, sensed_point=np.array([np.nan, 0.0, 0.0]))
