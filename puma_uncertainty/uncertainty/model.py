"""The continuous uncertainty model ("Putting It Together") and its numerical solution.

The stochastic system, every Wiener process indexed by the commanded path length s [m]
(ds = ||v^0|| dt), per axis, independent axes:

    dq^c = dq^0 = v^0 dt
    dq^m = dq^c + sigma_m dW^m                      (eq. 1)
    dq^w = dq^m + sigma_w(.) dW^w                   (eq. 5)
    q^c_0 = q^m_0 ~ N(q^0_0, sigma_c^2)
    q^w_0 ~ N(q^0_0, sigma_w0^2)

Units and convention (docs/ARCHITECTURE.md): sigma_c, sigma_w0 std devs [m]; sigma_m, sigma_w
[m^(1/2)], variances sigma^2 * path length.

Choices where the paper leaves room:

* ``initial_w``: Fig. 1 calls q^w "the combination of all three uncertainties" and draws the
  environment sphere around q^m, i.e. q^w_0 = q^m_0 + N(0, sigma_w0^2) ("relative", the
  default: var q^w_0 = sigma_c^2 + sigma_w0^2); the printed initial condition draws q^w_0
  around the nominal q^0_0 independently of q^m_0 ("nominal": var q^w_0 = sigma_w0^2).
* ``sigma_w_of``: eq. 5 evaluates sigma_w at the nominal position q^0 ("nominal", default: q^w
  stays Gaussian, var grows by integral sigma_w(q^0)^2 ds, closed form); "actual" evaluates it
  at the random q^w itself, dq^w = dq^m + sigma_w(q^w) dW^w, the case the paper could not
  solve: Euler-Maruyama or Milstein here, the density by ``fokker_planck`` in 1-D.

Closed form for "nominal" (or a constant sigma_w), per axis:

    E q^c = E q^m = E q^w = q^0(t)
    var q^c = sigma_c^2,   var q^m = sigma_c^2 + sigma_m^2 s               (eq. 4)
    var q^w = [sigma_c^2 if relative] + sigma_w0^2 + sigma_m^2 s + int_0^s sigma_w(q^0)^2 ds'
    cov(q^m, q^w) = [sigma_c^2 if relative] + sigma_m^2 s

("actual" keeps E q^w = q^0(t), the Ito integral having zero mean; its variance has no closed
form in general.)

Milstein and the strong order: per axis i the scheme adds 1/2 sigma_w d_i sigma_w (dW_i^2 - ds)
and, for the cross term with W^m, sigma_m d_i sigma_w * (1/2) dW^m_i dW^w_i.  That is strong
order 1 in 1-D with sigma_m = 0; with sigma_m > 0 and a non-constant sigma_w, or sigma_w
depending on the other axes, the noises do not commute, the exact scheme needs the Levy areas
(not simulated) and the order drops back to 1/2 (the error constant usually still smaller).
"""
from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from . import fokker_planck
from .control_noise import control_density, measured_variance
from .environment import EnvironmentSigma, SigmaWLike, path_integral_sigma_w2
from .checks import check_array, check_positive_int, check_rng, check_sigma, check_sigma_vector
from .sensor import paper_variance_to_sigma_c

__all__ = [
    "ClosedForm",
    "ContinuousUncertaintyModel",
    "SDEPaths",
    "SimulationResult",
    "control_density",
    "integrate_sde",
    "measured_variance",
    "paper_peg_sigma_m_to_sigma_m",
    "paper_variance_to_sigma_c",
    "peg_density_next",
    "peg_density_t",
    "peg_variance_next",
    "sigma_m_to_paper_peg_sigma_m",
]

Scheme = Literal["euler", "milstein"]
Command = Callable[[float], np.ndarray] | np.ndarray | Sequence[float]


# --------------------------------------------------------------------------- paper conversions


def paper_peg_sigma_m_to_sigma_m(paper_sigma_m: float) -> float:
    """The peg-in-hole section's sigma^m -> our sigma_m [m^(1/2)]: sqrt.

    Eq. 7's distribution adds sigma^m ||v|| dt, unsquared, to a variance, so the paper's
    sigma^m = 0.03 is our sigma_m^2: sigma_m = sqrt(0.03) ~ 0.173.
    """
    return math.sqrt(check_sigma(paper_sigma_m, "paper_sigma_m"))


def sigma_m_to_paper_peg_sigma_m(sigma_m: float) -> float:
    """Inverse of :func:`paper_peg_sigma_m_to_sigma_m`: sigma_m^2."""
    return check_sigma(sigma_m, "sigma_m") ** 2


# --------------------------------------------------------------------------- eq. 6 and 7


def _isotropic_gaussian(q: Any, mean: np.ndarray, var: float) -> np.ndarray:
    pts = check_array(q, "q", last_dim=mean.shape[0])
    n = mean.shape[0]
    d2 = np.sum((pts - mean) ** 2, axis=-1)
    return np.exp(-0.5 * d2 / var) / (2.0 * math.pi * var) ** (n / 2.0)


def peg_density_t(q: Any, q0_t: Any, sigma_t: float) -> np.ndarray:
    """Eq. 6: psi(q) = (2 pi sigma_t^2)^(-n/2) exp(-||q^0_t - q||^2 / (2 sigma_t^2)).

    ``q`` (..., n), ``q0_t`` (n,) [m], ``sigma_t`` the std dev [m] (the paper's sigma = 0.1);
    the paper's n = 2 gives its 1 / (2 pi sigma_t^2).
    """
    sig = check_sigma(sigma_t, "sigma_t")
    if sig == 0.0:
        raise ValueError(f"sigma_t must be positive for a density, got {sigma_t!r}")
    return _isotropic_gaussian(q, check_array(q0_t, "q0_t", ndim=(1,)), sig**2)


def peg_variance_next(sigma_t: float, sigma_m: float, speed: float, dt: float) -> float:
    """Eq. 7's variance in our convention: sigma_t^2 + sigma_m^2 ||v^c|| dt [m^2].

    The paper prints sigma_t^2 + sigma^m ||v|| dt for the distribution and sigma_t^2 + ||v|| dt
    in the density (sigma^m dropped); with sigma^m_paper = sigma_m^2 the first is ours
    (:func:`paper_peg_sigma_m_to_sigma_m`), the second a typo.
    """
    return (check_sigma(sigma_t, "sigma_t") ** 2
            + check_sigma(sigma_m, "sigma_m") ** 2 * check_sigma(speed, "speed") * check_sigma(dt, "dt"))


def peg_density_next(q: Any, q0_t: Any, v_c: Any, dt: float, sigma_t: float, sigma_m: float) -> np.ndarray:
    """Eq. 7: density of q^m_{t+dt} ~ N(q^0_t + v^c dt, sigma_t^2 + sigma_m^2 ||v^c|| dt), isotropic.

    ``q`` (..., n), ``q0_t`` and ``v_c`` (n,) [m], [m/s]; ``dt`` [s]; ``sigma_t`` [m];
    ``sigma_m`` [m^(1/2)] (our convention; see :func:`peg_variance_next`).
    """
    mean0 = check_array(q0_t, "q0_t", ndim=(1,))
    vel = check_array(v_c, "v_c", ndim=(1,), last_dim=mean0.shape[0])
    step = check_sigma(dt, "dt")
    var = peg_variance_next(sigma_t, sigma_m, float(np.linalg.norm(vel)), step)
    if var == 0.0:
        raise ValueError(f"eq. 7 needs a positive variance, got sigma_t = {sigma_t!r}, sigma_m = {sigma_m!r}")
    return _isotropic_gaussian(q, mean0 + vel * step, var)


# --------------------------------------------------------------------------- SDE schemes


@dataclass(frozen=True)
class SDEPaths:
    """Sample paths: ``s`` (K,) path lengths [m], ``x`` (n_paths, K, n) positions [m]."""

    s: np.ndarray
    x: np.ndarray

    @property
    def final(self) -> np.ndarray:
        return self.x[:, -1, :]


def _scheme(scheme: str) -> str:
    if scheme not in ("euler", "milstein"):
        raise ValueError(f"scheme must be 'euler' or 'milstein', got {scheme!r}")
    return scheme


def _record_indices(n_steps: int, record_every: int | None) -> np.ndarray:
    if record_every is None:
        return np.array([0, n_steps])
    if isinstance(record_every, bool) or not isinstance(record_every, (int, np.integer)) or record_every < 1:
        raise ValueError(f"record_every must be a positive integer or None, got {record_every!r}")
    idx = np.arange(0, n_steps + 1, int(record_every))
    return idx if idx[-1] == n_steps else np.append(idx, n_steps)



def integrate_sde(
    x0: Any,
    length: float,
    n_steps: int,
    sigma: SigmaWLike,
    *,
    drift: Any = 0.0,
    scheme: Scheme = "euler",
    dW: np.ndarray | None = None,
    rng: np.random.Generator | None = None,
    record_every: int | None = None,
) -> SDEPaths:
    """Solve dX = a ds + sigma(X) dW over s in [0, length] [m], diagonal noise, many paths at once.

    ``x0`` (n_paths, n) [m]; ``sigma`` [m^(1/2)]: a number, a per-point callable or an
    :class:`~.environment.EnvironmentSigma` (vectorized and/or with a derivative: faster,
    more exact); its value multiplies every axis (isotropic, as the paper assumes).
    ``drift`` a (n,) per unit path length, or a callable (X (n_paths, n), s) -> (n_paths, n).
    ``scheme``: "euler" (Euler-Maruyama, strong order 1/2) or "milstein" (+ 1/2 sigma d_i sigma
    (dW_i^2 - ds), strong order 1 in 1-D or when sigma_i depends on x_i only).  ``dW``:
    optional increments (n_steps, n_paths, n) (for strong-error studies), else drawn from
    ``rng``.  ``record_every``: keep every k-th step (None: first and last).
    """
    x = check_array(x0, "x0", ndim=(2,)).copy()
    total = check_sigma(length, "length")
    steps = check_positive_int(n_steps, "n_steps")
    sig = EnvironmentSigma.of(sigma)
    kind = _scheme(scheme)
    ds = total / steps
    if dW is None:
        if rng is None:
            raise ValueError("rng must be given when dW is None")
        check_rng(rng)
        noise = None
    else:
        noise = check_array(dW, "dW", ndim=(3,))
        if noise.shape != (steps,) + x.shape:
            raise ValueError(f"dW must have shape {(steps,) + x.shape}, got {noise.shape}")
    if callable(drift):
        drift_fn = drift
    else:
        a = check_array(drift, "drift", ndim=(0, 1))
        if a.ndim == 1 and a.shape[0] != x.shape[1]:
            raise ValueError(f"drift has {a.shape[0]} axes, x0 has {x.shape[1]}")
        drift_fn = None
    keep = _record_indices(steps, record_every)
    out = np.empty((x.shape[0], len(keep), x.shape[1]))
    out[:, 0] = x
    slot = 1
    for k in range(steps):
        inc = noise[k] if noise is not None else math.sqrt(ds) * rng.standard_normal(x.shape)
        b = sig(x)[:, None]
        if drift_fn is not None:
            a_k = np.asarray(drift_fn(x, k * ds), dtype=float)
            if a_k.shape != x.shape or not np.all(np.isfinite(a_k)):
                raise ValueError(f"drift(x, s) must return finite values of shape {x.shape}, got {a_k.shape}")
        else:
            a_k = a
        x_new = x + a_k * ds + b * inc
        if kind == "milstein" and not sig.is_constant:
            x_new += 0.5 * b * sig.gradient(x) * (inc**2 - ds)
        x = x_new
        if slot < len(keep) and k + 1 == keep[slot]:
            out[:, slot] = x
            slot += 1
    return SDEPaths(s=keep * ds, x=out)


# --------------------------------------------------------------------------- the combined model


@dataclass(frozen=True)
class SimulationResult:
    """Recorded sample paths of the combined model.

    ``t`` (K,) [s], ``s`` (K,) commanded path length [m], ``nominal`` (K, n) q^0 [m];
    ``qc``, ``qm``, ``qw`` (n_paths, K, n) [m].
    """

    t: np.ndarray
    s: np.ndarray
    nominal: np.ndarray
    qc: np.ndarray
    qm: np.ndarray
    qw: np.ndarray


@dataclass(frozen=True)
class ClosedForm:
    """Per-axis mean and variances on the time grid (K,) (None where no closed form exists)."""

    t: np.ndarray
    s: np.ndarray
    mean: np.ndarray          # (K, n): E q^c = E q^m = E q^w = q^0
    var_c: np.ndarray         # (K, n)
    var_m: np.ndarray         # (K, n)  eq. 4
    var_w: np.ndarray | None  # (K, n)
    cov_mw: np.ndarray        # (K, n)


class ContinuousUncertaintyModel:
    """The paper's "continuous uncertainty model": three constants and one function.

    ``sigma_c`` [m] (sensor std dev), ``sigma_m`` [m^(1/2)], ``sigma_w0`` [m]: scalars or one
    per axis; ``sigma_w`` [m^(1/2)]: a number, a callable of position, or an
    :class:`~.environment.EnvironmentSigma`.  ``sigma_w_of``: "nominal" (eq. 5) or "actual";
    ``initial_w``: "relative" (Fig. 1) or "nominal" (printed initial condition); see the
    module docstring.
    """

    def __init__(self, sigma_c: float | Sequence[float], sigma_m: float | Sequence[float],
                 sigma_w0: float | Sequence[float], sigma_w: SigmaWLike = 0.0, *,
                 sigma_w_of: Literal["nominal", "actual"] = "nominal",
                 initial_w: Literal["relative", "nominal"] = "relative") -> None:
        self.sigma_c = check_sigma_vector(sigma_c, "sigma_c")
        self.sigma_m = check_sigma_vector(sigma_m, "sigma_m")
        self.sigma_w0 = check_sigma_vector(sigma_w0, "sigma_w0")
        self.sigma_w = EnvironmentSigma.of(sigma_w)
        if sigma_w_of not in ("nominal", "actual"):
            raise ValueError(f"sigma_w_of must be 'nominal' or 'actual', got {sigma_w_of!r}")
        if initial_w not in ("relative", "nominal"):
            raise ValueError(f"initial_w must be 'relative' or 'nominal', got {initial_w!r}")
        self.sigma_w_of = sigma_w_of
        self.initial_w = initial_w
        dims = {name: int(v.shape[0]) for name, v in
                (("sigma_c", self.sigma_c), ("sigma_m", self.sigma_m), ("sigma_w0", self.sigma_w0)) if v.ndim == 1}
        if len(set(dims.values())) > 1:
            raise ValueError(f"per-axis sigmas disagree on the number of axes: {dims}")
        self._dims = dims

    # ----------------------------------------------------------------- helpers

    def _check_q0(self, q0: Any) -> np.ndarray:
        start = check_array(q0, "q0", ndim=(1,))
        for name, d in self._dims.items():
            if d != start.shape[0]:
                raise ValueError(f"q0 has {start.shape[0]} axes, {name} has {d}")
        return start

    def nominal_increments(self, q0: Any, command: Command, duration: float | None,
                           dt: float) -> tuple[np.ndarray, np.ndarray]:
        """(t (K+1,), dq^0 (K, n)) for a velocity callable v(t) [m/s] (midpoint rule), a constant
        velocity (n,), or a nominal path (K+1, n) sampled at t_k = k dt (path[0] must be q0)."""
        start = self._check_q0(q0)
        step = check_sigma(dt, "dt")
        if step == 0.0:
            raise ValueError(f"dt must be positive, got {dt!r}")
        n = start.shape[0]
        if callable(command):
            steps = self._steps(duration, step)
            t = step * np.arange(steps + 1)
            vel = np.empty((steps, n))
            for k in range(steps):
                v = np.asarray(command(float(t[k] + 0.5 * step)), dtype=float)
                if v.shape != (n,) or not np.all(np.isfinite(v)):
                    raise ValueError(f"velocity_fn(t) must return {n} finite values, got {v!r} at t = {t[k]}")
                vel[k] = v
            return t, vel * step
        arr = check_array(command, "command", ndim=(1, 2), last_dim=n)
        if arr.ndim == 1:
            steps = self._steps(duration, step)
            return step * np.arange(steps + 1), np.broadcast_to(arr * step, (steps, n)).copy()
        if arr.shape[0] < 2:
            raise ValueError(f"a nominal path needs at least 2 points, got shape {arr.shape}")
        if not np.allclose(arr[0], start, rtol=0.0, atol=1e-12 * max(1.0, float(np.max(np.abs(start))))):
            raise ValueError(f"path[0] = {arr[0].tolist()} must equal q0 = {start.tolist()}")
        steps = arr.shape[0] - 1
        span = steps * step
        if duration is not None and abs(check_sigma(duration, "duration") - span) > 1e-9 * max(1.0, span):
            raise ValueError(f"duration = {duration!r} does not match the path's {steps} steps of dt = {dt!r}")
        return step * np.arange(steps + 1), np.diff(arr, axis=0)

    @staticmethod
    def _steps(duration: float | None, dt: float) -> int:
        if duration is None:
            raise ValueError("duration is required with a velocity command")
        total = check_sigma(duration, "duration")
        ratio = total / dt
        steps = int(round(ratio))
        if steps < 1 or abs(ratio - steps) > 1e-6 * max(1.0, ratio):
            raise ValueError(f"duration / dt must be a positive integer, got duration = {duration!r}, dt = {dt!r}")
        return steps

    # ----------------------------------------------------------------- closed form

    def closed_form(self, q0: Any, command: Command, duration: float | None = None,
                    dt: float = 0.01) -> ClosedForm:
        """Means and per-axis variances on the grid of :meth:`simulate` (see the module docstring)."""
        start = self._check_q0(q0)
        t, inc = self.nominal_increments(start, command, duration, dt)
        nominal = start + np.concatenate([np.zeros((1, start.shape[0])), np.cumsum(inc, axis=0)])
        s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(inc, axis=1))])
        n = start.shape[0]
        sc2 = np.broadcast_to(self.sigma_c**2, (n,))
        sm2 = np.broadcast_to(self.sigma_m**2, (n,))
        sw02 = np.broadcast_to(self.sigma_w0**2, (n,))
        var_c = np.broadcast_to(sc2, (len(t), n)).copy()
        var_m = sc2 + s[:, None] * sm2
        shared0 = sc2 if self.initial_w == "relative" else np.zeros(n)
        cov_mw = shared0 + s[:, None] * sm2
        if self.sigma_w.is_constant or self.sigma_w_of == "nominal":
            env = path_integral_sigma_w2(nominal, self.sigma_w)
            var_w = shared0 + sw02 + s[:, None] * sm2 + env[:, None]
        else:
            var_w = None
        return ClosedForm(t=t, s=s, mean=nominal, var_c=var_c, var_m=var_m, var_w=var_w, cov_mw=cov_mw)

    def density_m(self, q: Any, mean: Any, path_length: float) -> np.ndarray:
        """Density of q^m after path length s: N(q^0, sigma_c^2 + sigma_m^2 s) per axis (eq. 3
        convolved with the sensor's initial Gaussian; its variance is eq. 4)."""
        centre = self._check_q0(mean)
        var = measured_variance(check_sigma(path_length, "path_length"),
                                np.broadcast_to(self.sigma_c, centre.shape),
                                np.broadcast_to(self.sigma_m, centre.shape))
        return _diagonal_gaussian(q, centre, var)

    def density_w(self, q: Any, mean: Any, var_w: Any) -> np.ndarray:
        """Gaussian density of q^w with a per-axis variance from :meth:`closed_form` (var_w)."""
        centre = self._check_q0(mean)
        var = check_array(var_w, "var_w", ndim=(0, 1))
        return _diagonal_gaussian(q, centre, np.broadcast_to(var, centre.shape))

    # ----------------------------------------------------------------- simulation

    def simulate(self, q0: Any, command: Command, duration: float | None = None, dt: float = 0.01,
                 n_paths: int = 1000, rng: np.random.Generator | None = None, *,
                 scheme: Scheme = "euler", record_every: int | None = 1) -> SimulationResult:
        """Sample paths of q^c, q^m, q^w (see the module docstring for the system).

        ``command``: velocity callable v(t) [m/s], constant velocity (n,) or nominal path
        (K+1, n) sampled every ``dt`` [s].  q^c and q^m, and q^w for sigma_w of the nominal
        position, are exact in distribution at the grid points (up to the midpoint rule for
        the nominal sigma_w); q^w for sigma_w of the actual position uses ``scheme``.
        Memory: 3 * n_paths * (K / record_every) * n floats.
        """
        if rng is None:
            raise ValueError("rng must be a numpy.random.Generator, got None")
        check_rng(rng)
        paths = check_positive_int(n_paths, "n_paths")
        kind = _scheme(scheme)
        start = self._check_q0(q0)
        t, inc = self.nominal_increments(start, command, duration, dt)
        n = start.shape[0]
        steps = inc.shape[0]
        ds = np.linalg.norm(inc, axis=1)
        nominal = start + np.concatenate([np.zeros((1, n)), np.cumsum(inc, axis=0)])
        sig_c = np.broadcast_to(self.sigma_c, (n,))
        sig_m = np.broadcast_to(self.sigma_m, (n,))
        sig_w0 = np.broadcast_to(self.sigma_w0, (n,))
        qc = start + sig_c * rng.standard_normal((paths, n))
        qm = qc.copy()
        base = qm if self.initial_w == "relative" else start
        qw = base + sig_w0 * rng.standard_normal((paths, n))
        state_dependent = self.sigma_w_of == "actual" and not self.sigma_w.is_constant
        if not state_dependent:
            # sigma_w at the nominal midpoint of each step (midpoint rule for its path integral).
            sig_w_nominal = self.sigma_w(nominal[:-1] + 0.5 * inc)

        keep = _record_indices(steps, record_every)
        rec = {name: np.empty((paths, len(keep), n)) for name in ("qc", "qm", "qw")}
        for name, arr in (("qc", qc), ("qm", qm), ("qw", qw)):
            rec[name][:, 0] = arr
        slot = 1
        for k in range(steps):
            root = math.sqrt(ds[k])
            dWm = root * rng.standard_normal((paths, n))
            dWw = root * rng.standard_normal((paths, n))
            dqm = inc[k] + sig_m * dWm
            if state_dependent:
                b = self.sigma_w(qw)[:, None]
                dqw = dqm + b * dWw
                if kind == "milstein":
                    grad = self.sigma_w.gradient(qw)
                    dqw += grad * (0.5 * b * (dWw**2 - ds[k]) + sig_m * 0.5 * dWm * dWw)
            else:
                dqw = dqm + sig_w_nominal[k] * dWw
            qc = qc + inc[k]
            qm = qm + dqm
            qw = qw + dqw
            if slot < len(keep) and k + 1 == keep[slot]:
                rec["qc"][:, slot] = qc
                rec["qm"][:, slot] = qm
                rec["qw"][:, slot] = qw
                slot += 1
        s = np.concatenate([[0.0], np.cumsum(ds)])
        return SimulationResult(t=t[keep], s=s[keep], nominal=nominal[keep], **rec)

    def solve_w_density_1d(self, q0: float, velocity: float, duration: float, *, x_min: float,
                           x_max: float, n_cells: int = 2000, n_steps: int = 400,
                           boundary_tol: float = 1e-6) -> fokker_planck.FokkerPlanckResult:
        """Density of q^w(s) by the Fokker-Planck equation, 1-D, constant velocity [m/s].

        q^w is then a diffusion in s: drift sign(v), diffusion sigma_m^2 + sigma_w(x)^2 (W^m and
        W^w independent), initial N(q0, sigma_w0^2 [+ sigma_c^2 if relative]).  sigma_w is
        evaluated at x ("actual"); "nominal" needs a constant sigma_w here.
        The grid moves with the nominal motion; [x_min, x_max] is the grid at s = 0.
        """
        for name, d in self._dims.items():
            if d != 1:
                raise ValueError(f"solve_w_density_1d needs a 1-D model, {name} has {d} axes")
        start = _scalar(q0, "q0")
        v = _scalar(velocity, "velocity")
        total = check_sigma(duration, "duration")
        length = abs(v) * total
        direction = math.copysign(1.0, v) if v != 0.0 else 0.0
        var0 = float(np.ravel(self.sigma_w0**2 + (self.sigma_c**2 if self.initial_w == "relative" else 0.0))[0])
        sm2 = float(np.ravel(self.sigma_m**2)[0])
        sig = self.sigma_w
        if sig.is_constant:
            sigma: float | Callable[[np.ndarray], np.ndarray] = math.sqrt(sm2 + float(sig.constant) ** 2)
        elif self.sigma_w_of == "nominal":
            raise ValueError("solve_w_density_1d with sigma_w_of='nominal' needs a constant sigma_w "
                             "(q^w is the Gaussian of closed_form otherwise)")
        else:
            def sigma(x: np.ndarray) -> np.ndarray:
                return np.sqrt(sm2 + sig(x[:, None]) ** 2)
        edges = np.linspace(x_min, x_max, check_positive_int(n_cells, "n_cells") + 1)
        p0 = fokker_planck.gaussian_cell_averages(edges, start, math.sqrt(var0))
        return fokker_planck.solve_fokker_planck(
            p0, x_min, x_max, n_cells, length, n_steps, sigma, drift=direction,
            frame_velocity=direction, boundary_tol=boundary_tol)


def _scalar(value: Any, name: str) -> float:
    arr = check_array(value, name, ndim=(0, 1))
    if arr.size != 1:
        raise ValueError(f"{name} must be a scalar (1-D model), got {value!r}")
    return float(arr.reshape(()))


def _diagonal_gaussian(q: Any, mean: np.ndarray, var: np.ndarray) -> np.ndarray:
    pts = check_array(q, "q", last_dim=mean.shape[0])
    if np.any(var <= 0.0):
        raise ValueError(f"a density needs positive variances, got {var!r}")
    log_pdf = -0.5 * (pts - mean) ** 2 / var - 0.5 * np.log(2.0 * math.pi * var)
    return np.exp(np.sum(log_pdf, axis=-1))
