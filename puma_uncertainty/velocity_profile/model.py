"""The 1-D approach of the velocity-profile task: where contact happens, and the profile itself.

Geometry.  The tool moves along a straight line from its start; ``s`` [m] is the *commanded*
path length from the start.  The nominal obstacle surface lies at ``s = distance`` (the goal of
the planning request, the nominal contact point).  Two uncertainties move the real contact:

* environment (eq. 5): the surface's real position along the approach is the nominal one plus an
  offset ``e_w ~ N(0, sigma_w0^2 + sigma_w^2 * sensed_distance)``: it was sensed at a point
  ``sensed_distance`` [m] away from the nominal contact point and the environment variance grows
  like ``integral sigma_w^2 ds`` from there (sigma_w constant, as in the paper's experiments);
* control (eq. 1, 4): the tool's real position after commanded length ``s`` is
  ``s + e_c + sigma_m W(s)``, ``e_c ~ N(0, sigma_c^2)`` (the start pose as sensed), so its
  variance is ``sigma_c^2 + sigma_m^2 s``.

Contact happens at the commanded length ``s_c`` where the tool's real position meets the
surface.  To first order in the (small) control noise the robot's error is the one accumulated
on the way to the nominal contact point, so

    s_c = distance + e_w - e_c - sigma_m W(distance) ~ N(distance, sigma^2),
    sigma^2 = sigma_w0^2 + sigma_w^2 sensed_distance + sigma_c^2 + sigma_m^2 distance.

(The first-passage time of ``s + sigma_m W(s)`` has an inverse-Gaussian law whose variance is
``sigma_m^2 x`` at level ``x``: evaluating it at ``x = distance`` instead of the drawn surface
position changes the variance by the relative amount ``|s_c - distance| / distance``, below
1e-3 in every setting this package plans for; :mod:`puma_uncertainty.protocols.velocity_profile`
simulates the full first passage and the tests check the agreement.)

Units: SI; ``sigma_c``, ``sigma_w0`` std devs [m], ``sigma_m``, ``sigma_w`` [m^(1/2)]
(docs/ARCHITECTURE.md, the sigma convention).

The profile.  A :class:`VelocityProfile` gives the commanded speed at the nodes ``s_i = i h`` of
a uniform grid, with constant acceleration between nodes (``v^2`` linear in ``s``), so that the
time of a cell is ``2 h / (v_i + v_{i+1})`` and the position and speed at any time are exact.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import special

from puma_uncertainty.uncertainty.control_noise import ControlModel
from puma_uncertainty.uncertainty.environment import EnvironmentModel

__all__ = ["ApproachModel", "ContactDistribution", "VelocityProfile", "cell_times"]

# A standard deviation below this [m] is "no uncertainty": the contact law is a point mass.
MIN_SIGMA = 1e-12


def _check_nonneg(value: float, name: str) -> float:
    x = float(value)
    if not math.isfinite(x) or x < 0.0:
        raise ValueError(f"{name}={value!r}: must be finite and >= 0")
    return x


@dataclass(frozen=True)
class ContactDistribution:
    """Law of the commanded path length ``s_c`` [m] at which contact happens: N(mean, std^2).

    ``std`` may be 0 (a point mass at ``mean``); the cdf is then the right-continuous step.
    """

    mean: float
    std: float

    def __post_init__(self) -> None:
        if not math.isfinite(self.mean):
            raise ValueError(f"mean={self.mean!r}: must be finite")
        _check_nonneg(self.std, "std")

    @property
    def degenerate(self) -> bool:
        return self.std < MIN_SIGMA

    def _z(self, s: np.ndarray) -> np.ndarray:
        if self.degenerate:
            return np.where(s >= self.mean, np.inf, -np.inf)
        return (s - self.mean) / self.std

    def cdf(self, s: np.ndarray | float) -> np.ndarray:
        return special.ndtr(self._z(np.asarray(s, dtype=float)))

    def sf(self, s: np.ndarray | float) -> np.ndarray:
        return special.ndtr(-self._z(np.asarray(s, dtype=float)))

    def pdf(self, s: np.ndarray | float) -> np.ndarray:
        x = np.asarray(s, dtype=float)
        if self.degenerate:
            return np.where(x == self.mean, np.inf, 0.0)
        z = (x - self.mean) / self.std
        return np.exp(-0.5 * z * z) / (math.sqrt(2.0 * math.pi) * self.std)

    def ppf(self, q: np.ndarray | float) -> np.ndarray:
        return self.mean + self.std * special.ndtri(np.asarray(q, dtype=float))

    def mass(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """P(a < s_c <= b), accurate in both tails (differences of cdf or of sf)."""
        a = np.asarray(a, dtype=float)
        b = np.asarray(b, dtype=float)
        # sf(a) - sf(b) above the mean, cdf(b) - cdf(a) below it, with one ndtr per bound:
        # sf(x) = ndtr(-z(x)), so flip the sign of z above the mean (negation is exact, and
        # x - y = -(y - x) exactly, so this is bit for bit the two-branch formula).
        flip = np.where(a >= self.mean, -1.0, 1.0)
        pa = special.ndtr(flip * self._z(a))
        pb = special.ndtr(flip * self._z(b))
        return (flip * (pb - pa)).clip(0.0, 1.0)

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        return self.mean + self.std * rng.standard_normal(int(n))


@dataclass(frozen=True)
class ApproachModel:
    """The approach towards an uncertain obstacle (see the module docstring for the model).

    ``distance`` [m] > 0: commanded path length from the start to the nominal contact point.
    ``sigma_w0`` [m], ``sigma_w`` [m^(1/2)], ``sensed_distance`` [m]: environment uncertainty of
    the obstacle position along the approach, ``var = sigma_w0^2 + sigma_w^2 sensed_distance``.
    ``sigma_c`` [m], ``sigma_m`` [m^(1/2)]: the robot's start-pose and control uncertainty.
    """

    distance: float
    sigma_w0: float = 0.0
    sigma_w: float = 0.0
    sensed_distance: float = 0.0
    sigma_c: float = 0.0
    sigma_m: float = 0.0

    def __post_init__(self) -> None:
        d = float(self.distance)
        if not math.isfinite(d) or d <= 0.0:
            raise ValueError(f"distance={self.distance!r}: must be finite and > 0")
        for name in ("sigma_w0", "sigma_w", "sensed_distance", "sigma_c", "sigma_m"):
            _check_nonneg(getattr(self, name), name)

    def environment(self) -> EnvironmentModel:
        """The 1-D environment model along the approach: sensed at 0, the obstacle at sensed_distance."""
        return EnvironmentModel(self.sigma_w0, self.sigma_w, sensed_point=np.zeros(1))

    def environment_variance(self) -> float:
        """Variance [m^2] of the obstacle's position along the approach (eq. 5 integrated):
        sigma_w0^2 + sigma_w^2 sensed_distance."""
        return float(self.environment().offset_variance(np.array([self.sensed_distance])))

    def robot_variance(self) -> float:
        """Variance [m^2] of the tool's position at the nominal contact point (eq. 4)."""
        control = float(ControlModel(self.sigma_m).variance(self.distance)) if self.sigma_m > 0 else 0.0
        return self.sigma_c**2 + control

    def contact(self) -> ContactDistribution:
        """The law of the commanded contact length s_c (module docstring)."""
        return ContactDistribution(self.distance, math.sqrt(self.environment_variance() + self.robot_variance()))


def cell_times(v: np.ndarray, h: float) -> np.ndarray:
    """Time [s] of each grid cell at constant acceleration: 2 h / (v_i + v_{i+1}) (inf at rest)."""
    v = np.asarray(v, dtype=float)
    den = v[..., :-1] + v[..., 1:]
    out = np.abs(den)
    with np.errstate(divide="ignore", invalid="ignore"):
        np.divide(2.0 * h, out, out=out)     # +-0: inf (a masked divide is several times slower)
    rest = ~(den >= 0.0)
    if rest.any():
        out[rest] = np.inf
    return out


class VelocityProfile:
    """Commanded speed ``v`` [m/s] (>= 0, along the approach) at the nodes ``s_i = i h`` [m].

    Between nodes the acceleration is constant, ``v(s)^2`` linear in ``s``.  ``t`` [s] holds
    the node times from the start (inf past a node where the profile comes to rest).
    """

    def __init__(self, resolution: float, velocity: np.ndarray) -> None:
        h = float(resolution)
        if not math.isfinite(h) or h <= 0.0:
            raise ValueError(f"resolution={resolution!r}: must be finite and > 0")
        v = np.asarray(velocity, dtype=float)
        if v.ndim != 1 or v.size < 2:
            raise ValueError(f"velocity must be a 1-D array of >= 2 nodes, got shape {v.shape}")
        if not np.all(np.isfinite(v)) or np.any(v < 0.0):
            raise ValueError("velocity must be finite and >= 0")
        self.h = h
        self.v = v
        self.s = h * np.arange(v.size)
        self.t = np.concatenate([[0.0], np.cumsum(cell_times(v, h))])

    @property
    def length(self) -> float:
        return float(self.s[-1])

    @property
    def duration(self) -> float:
        return float(self.t[-1])

    def max_acceleration(self) -> float:
        """Largest |dv/dt| = |v_{i+1}^2 - v_i^2| / (2 h) over the cells [m/s^2]."""
        return float(np.max(np.abs(np.diff(self.v**2)))) / (2.0 * self.h)

    def _cell(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        i = np.clip(np.floor(s / self.h).astype(int), 0, self.v.size - 2)
        u = np.clip(s / self.h - i, 0.0, 1.0)
        return i, u

    def velocity_at(self, s: np.ndarray | float) -> np.ndarray:
        """Speed [m/s] at commanded length s (clipped to the profile)."""
        x = np.clip(np.asarray(s, dtype=float), 0.0, self.length)
        i, u = self._cell(x)
        v2 = self.v[i] ** 2 + (self.v[i + 1] ** 2 - self.v[i] ** 2) * u
        return np.sqrt(np.maximum(v2, 0.0))

    def time_at(self, s: np.ndarray | float) -> np.ndarray:
        """Time [s] at which commanded length s is reached (0 for s <= 0)."""
        x = np.clip(np.asarray(s, dtype=float), 0.0, self.length)
        i, u = self._cell(x)
        vs = self.velocity_at(x)
        den = self.v[i] + vs
        with np.errstate(divide="ignore", invalid="ignore"):
            dt = np.where(u > 0.0, 2.0 * self.h * u / np.where(den > 0, den, 1.0), 0.0)
            dt = np.where((u > 0.0) & (den <= 0.0), np.inf, dt)
        return self.t[i] + dt

    def position_at_time(self, time: np.ndarray | float) -> np.ndarray:
        """Commanded length [m] reached at ``time`` [s] (the profile's end after its duration)."""
        tt = np.asarray(time, dtype=float)
        i = np.clip(np.searchsorted(self.t, tt, side="right") - 1, 0, self.v.size - 2)
        dt = np.clip(tt - self.t[i], 0.0, None)
        v0 = self.v[i]
        acc = (self.v[i + 1] ** 2 - v0**2) / (2.0 * self.h)
        x = np.minimum(v0 * dt + 0.5 * acc * dt * dt, self.h)
        # Decelerating cells: past the cell's own time the formula turns back; the cell end holds.
        cell_t = np.where(np.isfinite(self.t[i + 1]), self.t[i + 1] - self.t[i], np.inf)
        x = np.where(dt >= cell_t, self.h, x)
        return np.clip(self.s[i] + np.maximum(x, 0.0), 0.0, self.length)

    def velocity_at_time(self, time: np.ndarray | float) -> np.ndarray:
        return self.velocity_at(self.position_at_time(time))
