"""The combined model ("Putting It Together"), the SDE schemes, eq. 6 / 7 and the conversions."""
import math

import numpy as np
import pytest
from scipy import integrate, stats

from puma_uncertainty.uncertainty.control_noise import ControlModel
from puma_uncertainty.uncertainty.environment import EnvironmentSigma
from puma_uncertainty.uncertainty.model import (
    ContinuousUncertaintyModel,
    integrate_sde,
    paper_peg_sigma_m_to_sigma_m,
    paper_variance_to_sigma_c,
    peg_density_next,
    peg_density_t,
    peg_variance_next,
    sigma_m_to_paper_peg_sigma_m,
)

ALPHA = 1e-3
Z = stats.norm.ppf(1 - ALPHA / 2)


def chi2_ok(samples: np.ndarray, var: float) -> bool:
    """Sample variance (about the sample mean) consistent with ``var``: two-sided chi-square."""
    x = np.asarray(samples, dtype=float)
    stat = np.sum((x - x.mean()) ** 2) / var
    return stats.chi2.ppf(ALPHA, x.size - 1) <= stat <= stats.chi2.ppf(1 - ALPHA, x.size - 1)


def mean_ok(samples: np.ndarray, mean: float, var: float) -> bool:
    return abs(np.mean(samples) - mean) < Z * math.sqrt(var / np.size(samples))


SC, SM, SW0, SW = 1e-3, 0.01, 2e-3, 0.005  # m, m^(1/2), m, m^(1/2)
V = np.array([0.06, -0.08, 0.0])           # 0.1 m/s
N = 20000


@pytest.fixture(scope="module")
def constant_run():
    model = ContinuousUncertaintyModel(SC, SM, SW0, SW)
    sim = model.simulate(np.array([0.5, 0.1, 0.3]), V, 2.0, 0.01, N, np.random.default_rng(123), record_every=50)
    return model, sim


def test_constant_coefficient_variances(constant_run):
    model, sim = constant_run
    assert np.allclose(sim.t, [0.0, 0.5, 1.0, 1.5, 2.0])
    np.testing.assert_allclose(sim.s, 0.1 * sim.t, atol=1e-12)
    for j, s in enumerate(sim.s):
        for axis in range(3):
            mean = sim.nominal[j, axis]
            var_w = SC**2 + SW0**2 + (SM**2 + SW**2) * s
            assert chi2_ok(sim.qc[:, j, axis], SC**2)
            assert chi2_ok(sim.qm[:, j, axis], SC**2 + SM**2 * s)
            assert chi2_ok(sim.qw[:, j, axis], var_w)
            assert chi2_ok(sim.qw[:, j, axis] - sim.qm[:, j, axis], SW0**2 + SW**2 * s)
            assert mean_ok(sim.qw[:, j, axis], mean, var_w)
            assert mean_ok(sim.qm[:, j, axis], mean, SC**2 + SM**2 * s)
    # The bound has power: forgetting sigma_c^2 (6 % of var q^w at the end) is rejected.
    assert not chi2_ok(sim.qw[:, -1, 0], SW0**2 + (SM**2 + SW**2) * 0.2)
    # q^c is the sensed start moved rigidly: q^c - q^0 is the same at every time.
    np.testing.assert_allclose(sim.qc[:, -1] - sim.nominal[-1], sim.qc[:, 0] - sim.nominal[0], atol=1e-12)


def test_closed_form_matches(constant_run):
    model, sim = constant_run
    cf = model.closed_form(np.array([0.5, 0.1, 0.3]), V, 2.0, 0.01)
    assert cf.mean.shape == (201, 3)
    np.testing.assert_allclose(cf.mean[::50], sim.nominal, atol=1e-12)
    s = cf.s[:, None]
    np.testing.assert_allclose(cf.var_m, SC**2 + SM**2 * s + 0 * cf.var_m)
    np.testing.assert_allclose(cf.var_w, SC**2 + SW0**2 + (SM**2 + SW**2) * s + 0 * cf.var_w)
    np.testing.assert_allclose(cf.cov_mw, SC**2 + SM**2 * s + 0 * cf.cov_mw)
    # Sample covariance of q^m and q^w at the end against cov_mw.
    c = np.cov(sim.qm[:, -1, 1], sim.qw[:, -1, 1])[0, 1]
    se = math.sqrt((cf.var_m[-1, 1] * cf.var_w[-1, 1] + cf.cov_mw[-1, 1] ** 2) / N)
    assert abs(c - cf.cov_mw[-1, 1]) < Z * se


def test_initial_w_around_the_nominal_point():
    model = ContinuousUncertaintyModel(SC, SM, SW0, SW, initial_w="nominal")
    sim = model.simulate(np.zeros(2), np.array([0.1, 0.0]), 1.0, 0.02, N, np.random.default_rng(5), record_every=None)
    s = 0.1
    for axis in range(2):
        assert chi2_ok(sim.qw[:, -1, axis], SW0**2 + (SM**2 + SW**2) * s)
        assert chi2_ok(sim.qw[:, -1, axis] - sim.qm[:, -1, axis], SC**2 + SW0**2 + SW**2 * s)
    cf = model.closed_form(np.zeros(2), np.array([0.1, 0.0]), 1.0, 0.02)
    assert cf.var_w[-1, 0] == pytest.approx(SW0**2 + (SM**2 + SW**2) * s)
    assert cf.cov_mw[-1, 0] == pytest.approx(SM**2 * s)


def test_sigma_w_of_the_nominal_position_against_its_path_integral():
    a, b = 0.004, 0.05
    q0 = np.array([0.2, 0.0, 0.4])

    def sigma_w(q):
        return a + b * np.linalg.norm(q - q0)

    model = ContinuousUncertaintyModel(SC, SM, SW0, sigma_w)
    vel = np.array([0.0, 0.3, -0.4])  # 0.5 m/s for 1 s: L = 0.5 m
    L = 0.5
    env = a * a * L + a * b * L**2 + b * b * L**3 / 3
    cf = model.closed_form(q0, vel, 1.0, 0.01)
    assert cf.var_w[-1, 0] == pytest.approx(SC**2 + SW0**2 + SM**2 * L + env, rel=1e-9)
    sim = model.simulate(q0, vel, 1.0, 0.01, N, np.random.default_rng(8), record_every=None)
    for axis in range(3):
        assert chi2_ok(sim.qw[:, -1, axis], SC**2 + SW0**2 + SM**2 * L + env)
        assert chi2_ok(sim.qw[:, -1, axis] - sim.qm[:, -1, axis], SW0**2 + env)
    # A constant sigma_w = a would be rejected (the distance term is 40 % of env).
    assert not chi2_ok(sim.qw[:, -1, 0] - sim.qm[:, -1, 0], SW0**2 + a * a * L)


def test_commands_velocity_fn_constant_and_path_agree():
    model = ContinuousUncertaintyModel(SC, SM, SW0, SW)
    q0 = np.array([0.1, 0.2])
    t, inc_c = model.nominal_increments(q0, np.array([0.2, 0.0]), 1.0, 0.1)
    _, inc_f = model.nominal_increments(q0, lambda t: np.array([0.2, 0.0]), 1.0, 0.1)
    path = q0 + np.outer(np.arange(11) * 0.1, [0.2, 0.0])
    _, inc_p = model.nominal_increments(q0, path, None, 0.1)
    np.testing.assert_allclose(inc_c, inc_f)
    np.testing.assert_allclose(inc_c, inc_p, atol=1e-15)
    assert len(t) == 11
    # A curved path: s is the arc length, not the chord.
    theta = np.linspace(0, math.pi, 201)
    arc = np.stack([np.cos(theta), np.sin(theta)], axis=1) * 0.1
    cf = model.closed_form(arc[0], arc, None, 0.01)
    assert cf.s[-1] == pytest.approx(0.1 * math.pi, rel=1e-4)


def test_state_dependent_mean_and_no_closed_form_variance():
    sig = EnvironmentSigma(lambda q: 0.003 + 0.04 / (1 + np.exp(-(q[:, 0] - 0.05) / 0.01)), vectorized=True)
    model = ContinuousUncertaintyModel(SC, SM, SW0, sig, sigma_w_of="actual")
    cf = model.closed_form(np.zeros(1), np.array([0.1]), 1.0, 0.01)
    assert cf.var_w is None
    sim = model.simulate(np.zeros(1), np.array([0.1]), 1.0, 0.01, N, np.random.default_rng(4), record_every=None)
    x = sim.qw[:, -1, 0]
    assert abs(x.mean() - cf.mean[-1, 0]) < Z * x.std() / math.sqrt(N)  # the Ito integral has mean zero
    assert chi2_ok(sim.qm[:, -1, 0], cf.var_m[-1, 0])


# --------------------------------------------------------------------------- the schemes


K, X0 = 0.5, 1.0  # dX = K X dW, X_0 = 1


def gbm_sigma(with_derivative: bool) -> EnvironmentSigma:
    return EnvironmentSigma(lambda x: K * np.abs(x[:, 0]), vectorized=True,
                            derivative=(lambda x: K * np.sign(x)) if with_derivative else None)


@pytest.fixture(scope="module")
def strong_errors():
    """Strong errors E|X_N - X(1)| at 8 ... 64 steps against the exact solution on the same W."""
    n, fine = 4000, 256
    rng = np.random.default_rng(2024)
    dWf = math.sqrt(1.0 / fine) * rng.standard_normal((fine, n, 1))
    exact = X0 * np.exp(K * dWf.sum(axis=0)[:, 0] - K * K / 2)
    out = {}
    for steps in (8, 16, 32, 64):
        dW = dWf.reshape(steps, fine // steps, n, 1).sum(axis=1)
        for scheme in ("euler", "milstein"):
            paths = integrate_sde(np.full((n, 1), X0), 1.0, steps, gbm_sigma(True), scheme=scheme, dW=dW)
            out[scheme, steps] = np.abs(paths.final[:, 0] - exact)
        fd = integrate_sde(np.full((n, 1), X0), 1.0, steps, gbm_sigma(False), scheme="milstein", dW=dW)
        out["fd", steps] = np.abs(fd.final[:, 0] - exact)
    return out


def fitted_order(errors, scheme):
    """Least-squares slope of log2(error) against log2(steps), with a delta-method standard error."""
    steps = np.array([8, 16, 32, 64])
    means = np.array([errors[scheme, k].mean() for k in steps])
    rel_se = np.array([errors[scheme, k].std() / math.sqrt(errors[scheme, k].size) for k in steps]) / means
    x = np.log2(steps) - np.log2(steps).mean()
    w = x / np.sum(x * x)
    slope = -np.sum(w * np.log2(means))
    se = math.sqrt(np.sum((w * rel_se / math.log(2)) ** 2))  # independent-errors bound (conservative)
    return slope, se


def test_milstein_beats_euler_at_equal_step(strong_errors):
    for steps in (8, 16, 32, 64):
        diff = strong_errors["euler", steps] - strong_errors["milstein", steps]
        assert diff.mean() > Z * diff.std() / math.sqrt(diff.size)


def test_strong_orders(strong_errors):
    # The +-0.1 allowance covers the pre-asymptotic range of 8 ... 64 steps.
    em, em_se = fitted_order(strong_errors, "euler")
    mil, mil_se = fitted_order(strong_errors, "milstein")
    assert abs(em - 0.5) < Z * em_se + 0.1, em
    assert abs(mil - 1.0) < Z * mil_se + 0.1, mil


def test_finite_difference_milstein_equals_analytic(strong_errors):
    for steps in (8, 64):
        np.testing.assert_allclose(strong_errors["fd", steps], strong_errors["milstein", steps], atol=1e-8)


def test_milstein_final_law_is_the_log_normal():
    paths = integrate_sde(np.full((20000, 1), X0), 1.0, 64, gbm_sigma(True), scheme="milstein",
                          rng=np.random.default_rng(31), record_every=16)
    assert paths.x.shape == (20000, 5, 1)
    np.testing.assert_allclose(paths.s, [0, 0.25, 0.5, 0.75, 1.0])
    law = stats.lognorm(s=K, scale=math.exp(-K * K / 2))
    assert stats.kstest(paths.final[:, 0], law.cdf).pvalue > ALPHA
    assert stats.kstest(paths.final[:, 0], stats.norm(1.0, law.std()).cdf).pvalue < 1e-6


@pytest.mark.parametrize("scheme", ["euler", "milstein"])
def test_affine_sigma_known_moments(scheme):
    a, b, mu0, v0, L = 0.1, 0.5, 0.3, 0.01, 1.0
    c = a * a + 2 * a * b * mu0
    var = (mu0**2 + v0 + c / b**2) * math.exp(b * b * L) - c / b**2 - mu0**2
    rng = np.random.default_rng(77)
    x0 = rng.normal(mu0, math.sqrt(v0), size=(40000, 1))
    sig = EnvironmentSigma(lambda x: np.abs(a + b * x[:, 0]), vectorized=True)
    x = integrate_sde(x0, L, 200, sig, scheme=scheme, rng=rng).final[:, 0]
    dev = x - x.mean()
    se_var = math.sqrt((np.mean(dev**4) - np.mean(dev**2) ** 2) / x.size)
    assert abs(x.mean() - mu0) < Z * x.std() / math.sqrt(x.size)
    assert abs(x.var() - var) < Z * se_var


def test_integrate_sde_with_drift():
    x = integrate_sde(np.zeros((20000, 2)), 2.0, 20, 0.1, drift=[1.0, -0.5], rng=np.random.default_rng(3)).final
    assert chi2_ok(x[:, 0], 0.02) and chi2_ok(x[:, 1], 0.02)
    assert mean_ok(x[:, 0], 2.0, 0.02) and mean_ok(x[:, 1], -1.0, 0.02)
    y = integrate_sde(np.ones((20000, 1)), 1.0, 50, 0.0, drift=lambda x, s: -x, rng=np.random.default_rng(3)).final
    np.testing.assert_allclose(y, (1 - 0.02) ** 50)


# --------------------------------------------------------------------------- eq. 6, 7, conversions


def test_paper_conversions():
    # Peg-in-hole: the paper's sigma^m = 0.03 is added to a variance: ours is its square root.
    assert paper_peg_sigma_m_to_sigma_m(0.03) == pytest.approx(math.sqrt(0.03))
    assert sigma_m_to_paper_peg_sigma_m(paper_peg_sigma_m_to_sigma_m(0.03)) == pytest.approx(0.03)
    assert paper_variance_to_sigma_c(1e-4) == pytest.approx(1e-2)
    sm = paper_peg_sigma_m_to_sigma_m(0.03)
    assert peg_variance_next(0.1, sm, 1.0, 1.0) == pytest.approx(0.1**2 + 0.03)


def test_eq6_density():
    q0 = np.array([0.3, -0.2])
    g = np.linspace(-1, 1, 401)
    X, Y = np.meshgrid(g + q0[0], g + q0[1], indexing="ij")
    p = peg_density_t(np.stack([X, Y], -1), q0, 0.1)
    assert np.sum(p) * (g[1] - g[0]) ** 2 == pytest.approx(1.0, abs=1e-9)
    assert peg_density_t(q0, q0, 0.1) == pytest.approx(1 / (2 * math.pi * 0.01))


def test_eq7_against_a_simulated_step():
    # q_t ~ N(q0, sigma_t^2) then one control step of eq. 1: q_{t+dt} ~ eq. 7.
    sigma_t, sm, v, dt = 0.1, paper_peg_sigma_m_to_sigma_m(0.03), np.array([0.6, 0.8]), 1.0
    rng = np.random.default_rng(9)
    qt = np.array([1.0, 2.0]) + sigma_t * rng.standard_normal((N, 2))
    q_next = qt + ControlModel(sm).perturb(np.tile(v * dt, (N, 1)), rng) - v * dt + v * dt
    var = peg_variance_next(sigma_t, sm, 1.0, dt)
    for axis in range(2):
        assert chi2_ok(q_next[:, axis], var)
    val, _ = integrate.dblquad(lambda y, x: float(peg_density_next(np.array([x, y]), [1.0, 2.0], v, dt, sigma_t, sm)),
                               1.6 - 2, 1.6 + 2, 2.8 - 2, 2.8 + 2, epsabs=1e-10)
    assert val == pytest.approx(1.0, abs=1e-7)
    assert peg_density_next(np.array([1.6, 2.8]), [1.0, 2.0], v, dt, sigma_t, sm) == pytest.approx(
        1 / (2 * math.pi * var))


def test_density_m_is_eq4_gaussian():
    model = ContinuousUncertaintyModel([1e-3, 2e-3], 0.01, 0.0)
    q = np.array([[0.1, 0.2], [0.11, 0.19]])
    s = 0.3
    expect = (stats.norm.pdf(q[:, 0], 0.1, math.sqrt(1e-6 + 1e-4 * s))
              * stats.norm.pdf(q[:, 1], 0.2, math.sqrt(4e-6 + 1e-4 * s)))
    np.testing.assert_allclose(model.density_m(q, [0.1, 0.2], s), expect, rtol=1e-12)
    np.testing.assert_allclose(model.density_w(q, [0.1, 0.2], [1e-4, 2e-4]),
                               stats.norm.pdf(q[:, 0], 0.1, 1e-2) * stats.norm.pdf(q[:, 1], 0.2, math.sqrt(2e-4)))


# --------------------------------------------------------------------------- bad input


@pytest.mark.parametrize("args, name", [
    ((-1e-3, SM, SW0, SW), "sigma_c"),
    ((SC, float("nan"), SW0, SW), "sigma_m"),
    ((SC, SM, float("inf"), SW), "sigma_w0"),
    ((SC, SM, SW0, -0.1), "sigma_w"),
    ((SC, SM, SW0, "wide"), "sigma_w"),
    (([SC, SC], [SM, SM, SM], SW0, SW), "axes"),
])
def test_bad_model_parameters(args, name):
    with pytest.raises(ValueError, match=name):
        ContinuousUncertaintyModel(*args)


def test_bad_simulation_calls():
    rng = np.random.default_rng(0)
    model = ContinuousUncertaintyModel([SC, SC], SM, SW0, SW)
    with pytest.raises(ValueError, match="q0"):
        model.simulate(np.zeros(3), np.zeros(3), 1.0, 0.1, 10, rng)
    with pytest.raises(ValueError, match="command"):
        model.simulate(np.zeros(2), np.zeros(3), 1.0, 0.1, 10, rng)
    with pytest.raises(ValueError, match="duration"):
        model.simulate(np.zeros(2), np.zeros(2), 1.05, 0.1, 10, rng)
    with pytest.raises(ValueError, match="duration"):
        model.simulate(np.zeros(2), np.zeros(2), None, 0.1, 10, rng)
    with pytest.raises(ValueError, match="dt"):
        model.simulate(np.zeros(2), np.zeros(2), 1.0, -0.1, 10, rng)
    with pytest.raises(ValueError, match="n_paths"):
        model.simulate(np.zeros(2), np.zeros(2), 1.0, 0.1, 0, rng)
    with pytest.raises(ValueError, match="rng"):
        model.simulate(np.zeros(2), np.zeros(2), 1.0, 0.1, 10, None)
    with pytest.raises(ValueError, match="scheme"):
        model.simulate(np.zeros(2), np.zeros(2), 1.0, 0.1, 10, rng, scheme="rk4")
    with pytest.raises(ValueError, match="path"):
        model.simulate(np.zeros(2), np.ones((5, 2)), None, 0.1, 10, rng)
    with pytest.raises(ValueError, match="velocity_fn"):
        model.simulate(np.zeros(2), lambda t: np.array([np.nan, 0.0]), 1.0, 0.1, 10, rng)
    with pytest.raises(ValueError, match="sigma_w_of"):
        ContinuousUncertaintyModel(SC, SM, SW0, SW, sigma_w_of="true")
    with pytest.raises(ValueError, match="initial_w"):
        ContinuousUncertaintyModel(SC, SM, SW0, SW, initial_w="random")


def test_negative_sigma_w_found_during_simulation():
    # Positive at the start, negative once q^w passes x = 0.05: the error names sigma_w and the value.
    model = ContinuousUncertaintyModel(SC, SM, SW0, EnvironmentSigma(lambda q: 0.05 - q[:, 0], vectorized=True),
                                       sigma_w_of="actual")
    with pytest.raises(ValueError, match=r"sigma_w\(q\) must be finite and >= 0, got -"):
        model.simulate(np.zeros(1), np.array([0.1]), 1.0, 0.01, 100, np.random.default_rng(1))
    with pytest.raises(ValueError, match="sigma_w"):
        integrate_sde(np.zeros((3, 1)), 1.0, 10, lambda q: -1.0, rng=np.random.default_rng(1))
    with pytest.raises(ValueError, match="dW"):
        integrate_sde(np.zeros((3, 1)), 1.0, 10, 0.1, dW=np.zeros((10, 3, 2)))
