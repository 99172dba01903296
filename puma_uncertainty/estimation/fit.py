"""sigma_c and sigma_m from circle-crossing displacements: least squares (eq. 4, Fig. 4) and maximum likelihood.

Sigma convention (docs/ARCHITECTURE.md): ``sigma_c`` is the sensor noise standard deviation per
axis [m] (quantization included, see :mod:`.crossings`), ``sigma_m`` the control noise [m^(1/2)]
with variance ``sigma_m^2 s`` after a commanded path length ``s``.  The fits work on the variance
components ``a = sigma_c^2`` and ``b = sigma_m^2``, constrained to ``>= 0``; a displacement of a run
whose start point averaged ``N`` samples has variance ``a (1 + 1/N) + b s`` and two of the same run
covariance ``a / N + b min(s_j, s_l)``.

* :func:`least_squares` fits eq. 4 to the per-distance sample variances (the paper's Fig. 4):
  plainly (``weighted=False``, the paper's reference) or weighted by the inverse variance of each
  sample variance, ``2 var^2 / (n - 1)`` under normality, iterated at the fitted variances.  Its
  intervals are Wald intervals from the sandwich covariance with the *full* model covariance of the
  sample variances (they are correlated across distances: the same runs give all of them).
* :func:`maximum_likelihood` maximises the exact Gaussian likelihood of every run's vector of
  displacements (zero mean, the covariance above) by Fisher scoring; intervals by profile likelihood
  (default) or from the Fisher information, both on the variance scale and clipped at 0.

Intervals for ``sigma`` are the square roots of those for the variances, so their coverage is the
variance intervals' coverage.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import optimize, stats

from puma_uncertainty.estimation.crossings import CrossingData


@dataclass(frozen=True)
class DistanceStats:
    """Sample statistics of the displacements at one circle."""

    radius: float
    count: int
    mean: float
    variance: float
    """sample variance (ddof = 1) [m^2]"""
    mean_path_length: float
    mean_sensor_factor: float
    """mean of 1 + 1/N over the runs that crossed this circle"""


@dataclass(frozen=True)
class FitResult:
    """One fit of eq. 4: estimates, intervals at ``level`` and the covariance of (sigma_c^2, sigma_m^2)."""

    method: str
    """'ols' (the paper's least squares), 'wls' (weighted least squares) or 'ml'"""
    sigma_c: float
    sigma_m: float
    sigma_c_interval: tuple[float, float]
    sigma_m_interval: tuple[float, float]
    level: float
    interval_method: str
    covariance: np.ndarray = field(repr=False)
    """covariance of the estimates of (sigma_c^2, sigma_m^2)"""
    log_likelihood: float | None = None
    iterations: int = 0

    def predicted_variance(self, path_length: np.ndarray | float, sensor_factor: np.ndarray | float = 1.0
                           ) -> np.ndarray:
        """eq. 4 at the fitted values: sigma_c^2 * sensor_factor + sigma_m^2 * s."""
        return self.sigma_c ** 2 * np.asarray(sensor_factor) + self.sigma_m ** 2 * np.asarray(path_length)

    def covers(self, sigma_c: float, sigma_m: float) -> tuple[bool, bool]:
        lo_c, hi_c = self.sigma_c_interval
        lo_m, hi_m = self.sigma_m_interval
        return lo_c <= sigma_c <= hi_c, lo_m <= sigma_m <= hi_m

    def to_dict(self) -> dict:
        return {"method": self.method, "sigma_c": self.sigma_c, "sigma_m": self.sigma_m,
                "sigma_c_interval": list(self.sigma_c_interval), "sigma_m_interval": list(self.sigma_m_interval),
                "level": self.level, "interval_method": self.interval_method,
                "covariance": np.asarray(self.covariance).tolist(), "log_likelihood": self.log_likelihood,
                "iterations": self.iterations}


def _check_crossings(data: CrossingData, level: float) -> None:
    if not (0.0 < level < 1.0):
        raise ValueError(f"interval level={level!r}: must lie in (0, 1)")
    counts = data.counts
    if int((counts >= 2).sum()) < 2:
        raise ValueError(f"too few samples: need at least 2 circles crossed by 2 or more runs each, "
                         f"have counts {counts.tolist()} at radii {np.round(data.radii, 4).tolist()} m")


def distance_stats(data: CrossingData) -> list[DistanceStats]:
    out = []
    factor = data.sensor_factor
    for j, r in enumerate(data.radii):
        m = data.present[:, j]
        y = data.displacement[m, j]
        n = int(m.sum())
        out.append(DistanceStats(radius=float(r), count=n, mean=float(y.mean()) if n else math.nan,
                                 variance=float(y.var(ddof=1)) if n >= 2 else math.nan,
                                 mean_path_length=float(data.path_length[m, j].mean()) if n else math.nan,
                                 mean_sensor_factor=float(factor[m].mean()) if n else math.nan))
    return out


def _variance_interval(theta: float, se: float, z: float) -> tuple[float, float]:
    return max(0.0, theta - z * se), max(0.0, theta + z * se)


def _sigma_interval(var_interval: tuple[float, float]) -> tuple[float, float]:
    return math.sqrt(var_interval[0]), math.sqrt(var_interval[1])


# ----------------------------------------------------------------------------- least squares

def _sample_variance_covariance(theta: np.ndarray, s: np.ndarray, counts: np.ndarray, overlap: np.ndarray,
                                inv_n: float) -> np.ndarray:
    """Model covariance of the per-distance sample variances (normal data, module docstring)."""
    a, b = theta
    sigma = a * (np.eye(s.size) + inv_n) + b * np.minimum.outer(s, s)
    n = counts.astype(float)
    scale = overlap / np.outer(n, n) * np.sqrt(np.outer(n, n) / np.outer(n - 1.0, n - 1.0))
    return 2.0 * sigma ** 2 * scale


def _nnls(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    theta, *_ = np.linalg.lstsq(x, y, rcond=None)
    if np.all(theta >= 0):
        return theta
    return optimize.nnls(x, y)[0]


def least_squares(data: CrossingData, weighted: bool = True, level: float = 0.95,
                  iterations: int = 20) -> FitResult:
    """Fit ``var_j = sigma_c^2 k_j + sigma_m^2 s_j`` to the per-distance sample variances.

    ``k_j`` is the mean sensor factor 1 + 1/N at circle j, ``s_j`` the mean commanded path length.
    Circles with fewer than 2 displacements are left out.
    """
    _check_crossings(data, level)
    stats_ = [d for d in distance_stats(data) if d.count >= 2]
    keep = data.counts >= 2
    present = data.present[:, keep]
    v = np.array([d.variance for d in stats_])
    s = np.array([d.mean_path_length for d in stats_])
    k = np.array([d.mean_sensor_factor for d in stats_])
    x = np.column_stack([k, s])
    counts = np.array([d.count for d in stats_])
    overlap = present.T.astype(float) @ present.astype(float)
    rows = present.any(axis=1)
    inv_n = float(np.mean(1.0 / data.n_stationary[rows]))
    theta = _nnls(x, v)
    done = 0
    if weighted:
        for done in range(1, iterations + 1):
            c = _sample_variance_covariance(np.maximum(theta, 0.0), s, counts, overlap, inv_n)
            w = 1.0 / np.sqrt(np.maximum(np.diag(c), 1e-300))
            new = _nnls(x * w[:, None], v * w)
            if np.allclose(new, theta, rtol=1e-10, atol=1e-300):
                theta = new
                break
            theta = new
        c = _sample_variance_covariance(theta, s, counts, overlap, inv_n)
        wm = np.diag(1.0 / np.maximum(np.diag(c), 1e-300))
    else:
        c = _sample_variance_covariance(theta, s, counts, overlap, inv_n)
        wm = np.eye(s.size)
    bread = np.linalg.pinv(x.T @ wm @ x)
    cov = bread @ x.T @ wm @ c @ wm @ x @ bread
    z = stats.norm.ppf(0.5 + level / 2.0)
    se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    return FitResult(method="wls" if weighted else "ols", sigma_c=math.sqrt(theta[0]), sigma_m=math.sqrt(theta[1]),
                     sigma_c_interval=_sigma_interval(_variance_interval(theta[0], se[0], z)),
                     sigma_m_interval=_sigma_interval(_variance_interval(theta[1], se[1], z)),
                     level=level, interval_method="wald-sandwich", covariance=cov, iterations=done)


# ----------------------------------------------------------------------------- maximum likelihood

@dataclass(frozen=True)
class _Group:
    """Runs sharing a covariance structure: sufficient statistics of their displacement vectors."""

    n: int
    scatter: np.ndarray
    """sum of y y^T (J_g, J_g)"""
    d_a: np.ndarray
    """d Sigma / d sigma_c^2 = I + 1/N"""
    d_b: np.ndarray
    """d Sigma / d sigma_m^2 = min(s_j, s_l)"""


def _groups(data: CrossingData, exact: bool) -> list[_Group]:
    """Group runs by (circles crossed, N); ``exact`` keeps every run alone with its own path lengths.

    Grouped runs use the group's mean path length per circle: the path length at a measured point
    differs from the radius by less than half a sample spacing, which changes a variance by a
    fraction of a percent and leaves the likelihood practically unchanged.
    """
    present = data.present
    keys: dict[tuple, list[int]] = {}
    for i in range(data.n_runs):
        key = (i,) if exact else (present[i].tobytes(), float(data.n_stationary[i]))
        keys.setdefault(key, []).append(i)
    groups = []
    for rows in keys.values():
        cols = present[rows[0]]
        y = data.displacement[np.ix_(rows, np.flatnonzero(cols))]
        s = data.path_length[np.ix_(rows, np.flatnonzero(cols))].mean(axis=0)
        inv_n = 1.0 / float(data.n_stationary[rows[0]])
        groups.append(_Group(n=len(rows), scatter=y.T @ y, d_a=np.eye(s.size) + inv_n,
                             d_b=np.minimum.outer(s, s)))
    return groups


class _Likelihood:
    """Negative log-likelihood, its gradient and expected information in (sigma_c^2, sigma_m^2)."""

    def __init__(self, groups: list[_Group]) -> None:
        self.groups = groups
        self.n_obs = sum(g.n * g.d_a.shape[0] for g in groups)

    def evaluate(self, theta: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        a, b = float(theta[0]), float(theta[1])
        value = 0.5 * self.n_obs * math.log(2.0 * math.pi)
        grad = np.zeros(2)
        info = np.zeros((2, 2))
        for g in self.groups:
            sigma = a * g.d_a + b * g.d_b
            sign, logdet = np.linalg.slogdet(sigma)
            if sign <= 0:
                return math.inf, grad, info
            inv = np.linalg.inv(sigma)
            value += 0.5 * (g.n * logdet + float(np.sum(inv * g.scatter)))
            p = (inv @ g.d_a, inv @ g.d_b)
            q = inv @ g.scatter @ inv
            for i in range(2):
                d = g.d_a if i == 0 else g.d_b
                grad[i] += 0.5 * (g.n * np.trace(p[i]) - float(np.sum(q * d)))
                for j in range(i, 2):
                    info[i, j] += 0.5 * g.n * float(np.sum(p[i] * p[j].T))
        info[1, 0] = info[0, 1]
        return value, grad, info

    def value(self, theta: np.ndarray) -> float:
        return self.evaluate(theta)[0]


def _score(lik: _Likelihood, theta: np.ndarray, free: np.ndarray, tol: float = 1e-10,
           max_iter: int = 200) -> tuple[np.ndarray, float, int]:
    """Fisher scoring on the ``free`` components, projected onto >= 0, with step halving."""
    theta = theta.astype(float).copy()
    value, grad, info = lik.evaluate(theta)
    for it in range(1, max_iter + 1):
        active = free & ~((theta <= 0.0) & (grad > 0.0))
        if not active.any():
            return theta, value, it
        idx = np.flatnonzero(active)
        step = np.zeros(2)
        step[idx] = np.linalg.solve(info[np.ix_(idx, idx)], grad[idx])
        t = 1.0
        while True:
            trial = np.maximum(theta - t * step, 0.0)
            trial_value, trial_grad, trial_info = lik.evaluate(trial)
            if trial_value <= value + 1e-12 * abs(value) or t < 1e-8:
                break
            t *= 0.5
        if not math.isfinite(trial_value):
            # every step left the parameter space (a singular covariance on the boundary): stay
            return theta, value, it
        change = np.abs(trial - theta)
        theta, value, grad, info = trial, trial_value, trial_grad, trial_info
        if np.all(change <= tol * np.maximum(np.abs(theta), 1e-300)):
            return theta, value, it
    return theta, value, max_iter


def _floor(data: CrossingData) -> np.ndarray:
    """Small but well-scaled positive values of (sigma_c^2, sigma_m^2): where scoring may start."""
    scale = float(np.nanvar(data.displacement)) or 1e-12
    s_max = float(np.nanmax(data.path_length))
    return np.array([0.05 * scale, 0.05 * scale / s_max])


def _ml_start(data: CrossingData) -> np.ndarray:
    try:
        ls = least_squares(data, weighted=True)
        theta = np.array([ls.sigma_c ** 2, ls.sigma_m ** 2])
    except (ValueError, np.linalg.LinAlgError):
        theta = np.zeros(2)
    # Start inside the positive quadrant: scoring from a boundary can stall there.
    return np.maximum(theta, _floor(data))


def maximum_likelihood(data: CrossingData, level: float = 0.95, interval: str = "profile",
                       exact: bool = False) -> FitResult:
    """Exact-likelihood fit of (sigma_c, sigma_m) over all runs' displacement vectors (module docstring).

    ``interval``: 'profile' (profile likelihood, chi-square(1) calibrated) or 'fisher' (Wald from the
    expected information).  ``exact``: one covariance per run with its own path lengths (slower).
    """
    _check_crossings(data, level)
    if interval not in ("profile", "fisher"):
        raise ValueError(f"interval={interval!r}: expected 'profile' or 'fisher'")
    lik = _Likelihood(_groups(data, exact))
    theta, best, iterations = _score(lik, _ml_start(data), np.array([True, True]))
    _, _, info = lik.evaluate(theta)
    cov = np.linalg.pinv(info)
    se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    z = stats.norm.ppf(0.5 + level / 2.0)
    method = interval
    if interval == "fisher":
        var_intervals = [_variance_interval(theta[i], se[i], z) for i in range(2)]
    else:
        floor = _floor(data)
        var_intervals = []
        for i in range(2):
            try:
                var_intervals.append(_profile_interval(lik, theta, best, i, se[i], level, floor))
            except ValueError:  # no sign change of the deviance found: the Wald interval, and say so
                var_intervals.append(_variance_interval(theta[i], se[i], z))
                method = "profile (fisher where the profile did not bracket)"
    return FitResult(method="ml", sigma_c=math.sqrt(theta[0]), sigma_m=math.sqrt(theta[1]),
                     sigma_c_interval=_sigma_interval(var_intervals[0]),
                     sigma_m_interval=_sigma_interval(var_intervals[1]), level=level,
                     interval_method=method, covariance=cov, log_likelihood=-best, iterations=iterations)


def _profile_interval(lik: _Likelihood, theta: np.ndarray, best: float, i: int, se: float,
                      level: float, floor: np.ndarray) -> tuple[float, float]:
    """Where the profile deviance 2 (l_max - l_p(x)) reaches the chi-square(1) quantile.

    At the boundary (the estimate of component ``i`` is 0) the interval is one-sided, ``[0, upper]``:
    the deviance of a parameter on the edge of its space is then distributed as the 50:50 mixture
    of chi-square(0) and chi-square(1) (Self & Liang 1987), so ``upper`` is where it reaches the
    chi-square(1) quantile at ``2 level - 1`` (1.645^2 for 95 %), a one-sided ``level`` bound.
    The free component restarts from ``floor`` when it sits at 0: scoring from a (near-)singular
    covariance there gives NaN.
    """
    centre = float(theta[i])
    boundary = centre <= 0.0
    threshold = stats.chi2.ppf(2.0 * level - 1.0 if boundary else level, 1)
    other = 1 - i
    free = np.zeros(2, dtype=bool)
    free[other] = True
    state = {"theta": theta.copy()}
    too_far = 1e6  # a deviance for points the likelihood cannot reach (singular covariance)

    def deviance(x: float) -> float:
        start = state["theta"].copy()
        start[i] = x
        start[other] = max(start[other], float(floor[other]))
        fitted, value, _ = _score(lik, start, free, tol=1e-9)
        d = 2.0 * (value - best) - threshold
        if not math.isfinite(d):
            return too_far
        state["theta"] = fitted
        return min(d, too_far)

    step = se if se > 0 and math.isfinite(se) else max(centre, float(floor[i]), 1e-12)
    # Upper end: expand until the deviance crosses.
    hi = centre + step
    for _ in range(60):
        state["theta"] = theta.copy()
        if deviance(hi) > 0:
            break
        hi = centre + 2.0 * (hi - centre)
    state["theta"] = theta.copy()
    upper = optimize.brentq(deviance, centre, hi, xtol=1e-7 * max(centre, se, 1e-300), rtol=1e-7)
    if boundary:
        return 0.0, upper
    state["theta"] = theta.copy()
    if deviance(0.0) <= 0:
        return 0.0, upper
    state["theta"] = theta.copy()
    lower = optimize.brentq(deviance, 0.0, centre, xtol=1e-7 * max(centre, se), rtol=1e-7)
    return lower, upper
