"""Model, impact model, events: exact probabilities against sampling, the paper's identities."""
import math

import numpy as np
import pytest
from scipy import stats

from puma_uncertainty.uncertainty.environment import EnvironmentModel
from puma_uncertainty.velocity_profile.events import event_probabilities, success_cells
from puma_uncertainty.velocity_profile.impact import ImpactModel, calibrate
from puma_uncertainty.velocity_profile.model import ApproachModel, ContactDistribution, VelocityProfile


def test_contact_variance_sums_environment_sensor_and_control():
    m = ApproachModel(0.8, sigma_w0=0.01, sigma_w=0.02, sensed_distance=0.3, sigma_c=1e-3, sigma_m=2e-3)
    env = EnvironmentModel(0.01, 0.02, sensed_point=np.zeros(1)).offset_variance(np.array([0.3]))
    assert m.contact().std**2 == pytest.approx(env + 1e-6 + 4e-6 * 0.8, rel=1e-12)
    assert m.contact().mean == 0.8


@pytest.mark.parametrize("bad", [dict(distance=0.0), dict(distance=float("nan")), dict(distance=1.0, sigma_w=-1.0)])
def test_approach_model_rejects_bad_values(bad):
    with pytest.raises(ValueError):
        ApproachModel(**bad)


def test_profile_time_and_position_are_consistent():
    v = np.array([0.0, 0.1, 0.2, 0.2, 0.05, 0.0])
    prof = VelocityProfile(0.01, v)
    s = np.linspace(0.0, prof.length, 37)
    t = prof.time_at(s)
    assert np.all(np.diff(t) > 0)
    np.testing.assert_allclose(prof.position_at_time(t), s, atol=1e-12)
    # constant acceleration cell: t = 2h / (v0 + v1)
    assert prof.t[1] == pytest.approx(2 * 0.01 / 0.1)


def test_impact_calibration_recovers_a_linear_law():
    rng = np.random.default_rng(1)
    true = ImpactModel(300.0, 4.0, 0.5)
    v = np.repeat(np.linspace(0.01, 0.2, 8), 10)
    fit = calibrate(v, true.sample(v, rng))
    # Least-squares standard errors: 4 sigma bands.
    x = np.column_stack([v, np.ones_like(v)])
    cov = 0.5**2 * np.linalg.inv(x.T @ x)
    assert abs(fit.gain - 300.0) < 4 * math.sqrt(cov[0, 0])
    assert abs(fit.offset - 4.0) < 4 * math.sqrt(cov[1, 1])
    dof = v.size - 2
    lo, hi = stats.chi2.ppf([0.001, 0.999], dof)
    assert lo / dof < (fit.noise / 0.5) ** 2 < hi / dof
    with pytest.raises(ValueError):
        calibrate([0.1, 0.1, 0.1], [1, 2, 3])


def _profile():
    h = 1e-3
    s = h * np.arange(1201)
    # Fast, brake to 4 cm/s by 0.95 m, hold, brake to rest at the end (a = 1 m/s^2).
    brake = np.sqrt(0.04**2 + 2.0 * np.clip(0.95 - s, 0.0, None))
    v = np.minimum.reduce([np.sqrt(2.0 * s), np.full_like(s, 0.25), brake, np.sqrt(2.0 * (s[-1] - s))])
    return VelocityProfile(h, v)


@pytest.mark.parametrize("noise", [0.0, 1.5])
def test_success_equals_sampled_frequency(noise):
    prof = _profile()
    contact = ContactDistribution(1.0, 0.05)
    impact = ImpactModel(300.0, 2.0, noise)
    tau, fmax = 6.0, 16.0
    ev = event_probabilities(prof.v, prof.h, contact, impact, tau, fmax)
    rng = np.random.default_rng(3)
    n = 200_000
    sc = contact.sample(rng, n)
    inside = (sc > 0) & (sc <= prof.length)     # a start in contact is no impact
    t = prof.time_at(sc)
    f = impact.sample(prof.velocity_at(sc), rng)
    ok = inside & (t <= tau) & (f <= fmax)
    se = math.sqrt(ev.success * (1 - ev.success) / n)
    assert abs(ok.mean() - ev.success) < 3 * se + 1e-12
    f_given_im = (f[inside] <= fmax).mean()
    se_f = math.sqrt(ev.force_given_impact * (1 - ev.force_given_impact) / inside.sum())
    assert abs(f_given_im - ev.force_given_impact) < 3 * se_f
    assert ev.force == pytest.approx(1 - ev.impact * (1 - ev.force_given_impact))
    assert ev.in_time == pytest.approx(contact.cdf(ev.position_at_tau))
    assert success_cells(prof.v, prof.h, contact, impact, tau, fmax).sum() == pytest.approx(ev.success, abs=1e-12)


def test_tt_and_f_are_not_independent():
    # Slow late, fast early: late contacts are safe but late; TT and F anti-correlated.
    prof = _profile()
    ev = event_probabilities(prof.v, prof.h, ContactDistribution(1.0, 0.05), ImpactModel(300.0, 2.0), 6.0, 16.0)
    assert 0.2 < ev.success < 0.8
    assert abs(ev.success - ev.independent) > 0.02


def test_point_mass_contact():
    prof = _profile()
    contact = ContactDistribution(0.9, 0.0)
    v_at = float(prof.velocity_at(0.9))
    impact = ImpactModel(100.0, 0.0)
    ev = event_probabilities(prof.v, prof.h, contact, impact, 100.0, 100.0 * v_at + 1e-6)
    assert ev.success == pytest.approx(1.0)
    ev = event_probabilities(prof.v, prof.h, contact, impact, 100.0, 100.0 * v_at * 0.99)
    assert ev.success == pytest.approx(0.0, abs=1e-12)


# --------------------------------------------------------------------------- exact to 1e-6

CALIBRATED = ImpactModel(758.9, -0.23, 0.0, 40.5)


def _reference(prof, contact, impact, tau, f_max):
    """Psi{S}, Psi{TT}, Psi{IM}, Psi{F and IM} by scipy's adaptive quad on each cell (the nodes,
    the safe-speed crossings and s_tau as break points), independent of events.py."""
    from scipy import integrate
    s_tau = float(prof.position_at_time(tau))
    g = lambda s: float(impact.probability_within(prof.velocity_at(s), f_max))   # noqa: E731
    f = lambda s: float(contact.pdf(s)) * g(s)                                   # noqa: E731
    breaks = np.unique(np.concatenate([prof.s, [s_tau]]))
    total_s, total_f = 0.0, 0.0
    for a, b in zip(breaks[:-1], breaks[1:]):
        val = integrate.quad(f, a, b, epsabs=1e-14, epsrel=1e-13, limit=500)[0]
        total_f += val
        if b <= s_tau:
            total_s += val
    return total_s, float(contact.cdf(s_tau) - contact.cdf(0.0)), float(contact.cdf(prof.length) - contact.cdf(0.0)), total_f


@pytest.mark.parametrize("h", [1e-3, 5e-3])
@pytest.mark.parametrize("tau", [0.8, 1.5, 6.0])
def test_events_within_1e6_of_a_quadrature_reference_when_braking_through_the_safe_speed(h, tau):
    # Brake at a_max from 0.25 m/s to 0.012 m/s: the last cells cross the safe speeds (0.018 -
    # 0.04 m/s, where P(F <= f_max) goes from 1 to 0) inside one cell; then re-accelerate.
    s = h * np.arange(int(round(0.3 / h)) + 1)
    brake = np.sqrt(0.012**2 + 2.0 * np.clip(0.08 - s, 0.0, None))
    up = np.sqrt(0.012**2 + 2.0 * np.clip(s - 0.14, 0.0, None))
    v = np.minimum.reduce([np.sqrt(2.0 * s), np.full_like(s, 0.25), np.maximum(brake, np.minimum(up, 0.25)),
                           np.sqrt(2.0 * (s[-1] - s))])
    prof = VelocityProfile(h, v)
    assert np.any((np.minimum(v[:-1], v[1:]) < 0.018) & (np.maximum(v[:-1], v[1:]) > 0.04))   # one cell spans them
    contact = ContactDistribution(0.1, 0.04)
    for f_max in (15.0, 20.0, 30.0):
        ev = event_probabilities(v, h, contact, CALIBRATED, tau, f_max)
        psi, tt, im, f_and_im = _reference(prof, contact, CALIBRATED, tau, f_max)
        assert abs(ev.success - psi) < 1e-6, (f_max, ev.success, psi)
        assert abs(ev.in_time - tt) < 1e-6
        assert abs(ev.impact - im) < 1e-6
        assert abs(ev.force_given_impact * ev.impact - f_and_im) < 1e-6
        assert abs(ev.force - (1.0 - im + f_and_im)) < 1e-6


def _reference_narrow(prof, contact, impact, tau, f_max):
    """Psi{S} as the mean of G over the contact law by composite 20-point Gauss-Legendre in its
    standard score (4000 parts over +-12), independent of events.py; tau_max beyond the whole
    support (no jump in the integrand)."""
    x, w = np.polynomial.legendre.leggauss(20)
    edges = np.linspace(-12.0, 12.0, 4001)
    a, b = edges[:-1, None], edges[1:, None]
    z = 0.5 * (a + b) + 0.5 * (b - a) * x
    sc = contact.mean + contact.std * z
    assert np.all(prof.time_at(sc) <= tau) and np.all((sc > 0) & (sc <= prof.length))
    g = impact.probability_within(prof.velocity_at(sc), f_max)
    return float(np.sum(0.5 * (b - a) * w * np.exp(-0.5 * z * z) / math.sqrt(2.0 * math.pi) * g))


@pytest.mark.parametrize("std", [1e-6, 1e-5, 1e-4])
@pytest.mark.parametrize("mean", [0.0785, 0.079, 0.0795, 0.0797])
def test_events_within_1e6_for_contact_laws_narrower_than_a_cell(mean, std):
    # The contact law a small part of a cell (h = 1 mm) at the cells that brake through the safe
    # speeds: quadrature on the whole cell would miss where G changes (it did: 1.6e-4 off).
    h = 1e-3
    s = h * np.arange(301)
    brake = np.sqrt(0.012**2 + 2.0 * np.clip(0.08 - s, 0.0, None))
    v = np.minimum.reduce([np.sqrt(2.0 * s), np.full_like(s, 0.25), brake, np.sqrt(2.0 * (s[-1] - s))])
    prof = VelocityProfile(h, v)
    contact = ContactDistribution(mean, std)
    for f_max in (15.0, 20.0, 30.0):
        psi = event_probabilities(v, h, contact, CALIBRATED, 60.0, f_max).success
        assert abs(psi - _reference_narrow(prof, contact, CALIBRATED, 60.0, f_max)) < 1e-6, f_max


def test_a_start_in_contact_is_neither_success_nor_impact():
    # A slow safe profile, no time limit in effect: every contact in (0, L] is a success.
    h = 1e-3
    s = h * np.arange(301)
    v = np.minimum.reduce([np.sqrt(2.0 * s), np.full_like(s, 0.01), np.sqrt(2.0 * (s[-1] - s))])
    contact = ContactDistribution(0.05, 0.04)
    ev = event_probabilities(v, h, contact, ImpactModel(300.0, 2.0), 1e3, 16.0)
    assert ev.start_in_contact == pytest.approx(float(contact.cdf(0.0)), abs=1e-15)
    assert ev.start_in_contact > 0.1
    assert ev.success == pytest.approx(float(contact.cdf(0.3) - contact.cdf(0.0)), abs=1e-9)
    assert ev.impact == pytest.approx(ev.success, abs=1e-12)
    assert ev.in_time == pytest.approx(ev.success, abs=1e-12)


@pytest.mark.parametrize("tails", ["gaussian", "student5"])
def test_heteroscedastic_calibration_scatter_ratio_is_one_and_holds_on_held_out_speeds(tails):
    from puma_uncertainty.velocity_profile.impact import scatter_ratio
    rng = np.random.default_rng(5)
    true = ImpactModel(760.0, -0.2, 0.3, 40.0)
    kurtosis = 3.0 if tails == "gaussian" else 9.0     # t(5): 3 + 6 / (5 - 4)

    def peaks(v):
        xi = rng.standard_normal(v.size) if tails == "gaussian" else rng.standard_t(5, v.size) / math.sqrt(5 / 3)
        return true.peak_force(v) + true.scatter(v) * xi

    train_v = np.repeat(np.linspace(0.02, 0.12, 7), 40)
    test_v = np.repeat(np.linspace(0.028, 0.112, 6), 200)
    train_f = peaks(train_v)
    fit = calibrate(train_v, train_f, heteroscedastic=True)
    assert scatter_ratio(fit, train_v, train_f) == pytest.approx(1.0, abs=1e-3)
    # Held out: the rms of n standardized peaks has a sampling sd ~ sqrt((kurtosis - 1) / n) / 2.
    band = 3.0 * math.sqrt((kurtosis - 1.0) / test_v.size) / 2.0
    assert band < 0.15
    assert abs(scatter_ratio(fit, test_v, peaks(test_v)) - 1.0) < 0.15
    assert fit.gain == pytest.approx(760.0, rel=0.05)


def test_core_trials_count_a_start_in_contact_as_no_success():
    from puma_uncertainty.protocols.velocity_profile import simulate_trials
    h = 1e-3
    s = h * np.arange(301)
    v = np.minimum.reduce([np.sqrt(2.0 * s), np.full_like(s, 0.01), np.sqrt(2.0 * (s[-1] - s))])
    model = ApproachModel(0.05, sigma_w0=0.04, sensed_distance=0.05)
    impact = ImpactModel(300.0, 2.0)
    ev = event_probabilities(v, h, model.contact(), impact, 1e3, 16.0)
    records = simulate_trials(model, VelocityProfile(h, v), impact, 1e3, 16.0, 20_000, np.random.default_rng(2))
    rate = np.mean([r.success for r in records])
    se = math.sqrt(ev.success * (1.0 - ev.success) / len(records))
    assert abs(rate - ev.success) < 3.0 * se
    assert ev.start_in_contact > 10.0 * se      # counting those as successes would be seen
